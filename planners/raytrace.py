"""Grid traversal as Nav2 does it, vectorised over many rays (numpy only).

`bresenham` is the integer Bresenham line of nav2_costmap_2d `Costmap2D::raytraceLine`
(2D) and nav2_voxel_grid `VoxelGrid::raytraceLine` (3D): from the start cell, `end`
steps along the dominant axis (ties: x, then y, then z), the others stepping when the
accumulated error, started at half the dominant length, reaches it; the cell after the
last step is visited too. After i steps the minor axis k has moved
floor((|d_a| // 2 + i |d_k|) / |d_a|) cells, which is what the loop accumulates.
`footprint_cells` is `Costmap2D::convexFillCells` of the footprint polygon.
"""

from __future__ import annotations

import math

import numpy as np


def line_steps(start: np.ndarray, ends: np.ndarray, max_length: float = np.inf,
               dist: np.ndarray | None = None) -> np.ndarray:
    """(U,) int steps along the dominant axis of each line, cut as Nav2 cuts a line longer
    than `max_length` cells: (unsigned int)(min(1, max_length / dist) * |d_a|).

    dist: (U,) line lengths in cells (default: Euclidean of the integer deltas, as
    Costmap2D::raytraceLine; VoxelGrid::raytraceLine uses its float end points' distance).
    """
    delta = np.asarray(ends, dtype=np.int64) - np.asarray(start, dtype=np.int64)[None, :]
    dom = np.max(np.abs(delta), axis=1)
    if dist is None:
        dist = np.sqrt(np.sum(delta.astype(np.float64) ** 2, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(dist > 0, np.minimum(1.0, max_length / dist), 1.0)
    return np.minimum((scale * dom).astype(np.int64), dom)


def bresenham(start: np.ndarray, ends: np.ndarray, max_length: float = np.inf,
              steps: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cells visited by the lines from the `start` cell to each of `ends`.

    Args:
        start: (D,) int cell of the common start (D = 2 or 3, any axis order).
        ends: (U, D) int end cells.
        max_length: cells; longer lines are cut as `line_steps` does.
        steps: (U,) explicit step counts instead (from `line_steps` with other lengths).
    Returns:
        cells (M, D) int64 and ray (M,) the index into `ends` of each visited cell
        (a cell is listed once per line through it).
    """
    start = np.asarray(start, dtype=np.int64)
    ends = np.asarray(ends, dtype=np.int64).reshape(-1, start.size)
    if ends.shape[0] == 0:
        return np.zeros((0, start.size), np.int64), np.zeros(0, np.int64)
    delta = ends - start[None, :]
    absd = np.abs(delta)
    sign = np.where(delta > 0, 1, -1)
    dom = np.max(absd, axis=1)  # |d_a|
    if steps is None:
        steps = line_steps(start, ends, max_length)
    i = np.arange(int(steps.max()) + 1)
    ok = i[None, :] <= steps[:, None]  # (U, L)
    den = np.maximum(dom, 1)[:, None, None]
    moved = (dom[:, None, None] // 2 + i[None, :, None] * absd[:, None, :]) // den  # (U, L, D)
    cells = start[None, None, :] + sign[:, None, :] * moved
    ray = np.broadcast_to(np.arange(ends.shape[0])[:, None], ok.shape)
    return cells[ok], ray[ok]


def footprint_cells(pose: tuple[float, float, float], length: float, width: float, origin: tuple[float, float],
                    resolution: float, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the cells Nav2's setConvexPolygonCost fills for a rectangular
    footprint centred on the base at `pose` (x, y, yaw) on a grid of `shape` (ny, nx)
    with lower-left corner `origin`: the outline through the corner cells (Bresenham)
    filled column by column. Empty if a corner lies outside the grid (Nav2 skips then)."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = length / 2, width / 2
    corners = [(x + c * a - s * b, y + s * a + c * b) for a, b in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]
    ny, nx = shape
    verts = []
    for cx, cy in corners:
        col, row = math.floor((cx - origin[0]) / resolution), math.floor((cy - origin[1]) / resolution)
        if not (0 <= col < nx and 0 <= row < ny):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        verts.append((col, row))
    outline = [bresenham(np.array(a), np.array([b]))[0] for a, b in zip(verts, verts[1:] + verts[:1])]
    cells = np.concatenate(outline)  # (M, 2) as (col, row)
    cols, inverse = np.unique(cells[:, 0], return_inverse=True)
    lo = np.full(cols.size, np.iinfo(np.int64).max)
    hi = np.full(cols.size, np.iinfo(np.int64).min)
    np.minimum.at(lo, inverse, cells[:, 1])
    np.maximum.at(hi, inverse, cells[:, 1])
    counts = hi - lo + 1
    out_cols = np.repeat(cols, counts)
    out_rows = np.repeat(lo, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    return out_rows, out_cols
