"""Global planner: cost-aware 8-connected Dijkstra on the combined costmap.

Runs `skimage.graph.MCP_Geometric` (Dijkstra in C). A cell of cost c < 253 costs
`1 + m * c / 252` per metre (m = cost_travel_multiplier); cells >= 253 (inscribed
or lethal) are impassable. MCP_Geometric charges an edge between neighbours a, b
`(w_a + w_b) / 2 * step`, step = 1 or sqrt(2) cells; the path cost below is in the
same units (cells) and the planner returns a minimum of it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from skimage.graph import MCP_Geometric

from planners.costmap import CostGrid
from planners.types import INSCRIBED_INFLATED_OBSTACLE, MAX_NON_OBSTACLE


class PlanResult(NamedTuple):
    """path: (N, 2) world metres from start to goal (None if no path); cost: MCP cost
    in cell units (inf if none); cells: (N, 2) int (row, col); reason: '' or why not."""

    path: np.ndarray | None
    cost: float
    cells: np.ndarray | None
    reason: str


def traversal_weights(costs: np.ndarray, cost_travel_multiplier: float) -> np.ndarray:
    """(ny, nx) float64 per-cell weights: 1 + m * c / 252, inf where c >= 253."""
    c = costs.astype(np.float64)
    w = 1.0 + cost_travel_multiplier * c / MAX_NON_OBSTACLE
    w[costs >= INSCRIBED_INFLATED_OBSTACLE] = np.inf
    return w


def plan(grid: CostGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float],
         cost_travel_multiplier: float = 3.0) -> PlanResult:
    """Minimum-cost path between the cells of start_xy and goal_xy (world metres).

    The returned path runs through cell centres, its ends replaced by the exact
    start and goal. Fails (path None, reason set) if either end is outside the grid
    or impassable, or no path exists.
    """
    w = traversal_weights(grid.costs, cost_travel_multiplier)
    ny, nx = w.shape
    ends = []
    for name, (x, y) in (("start", start_xy), ("goal", goal_xy)):
        r, c = (int(v) for v in grid.world_to_cell(x, y))
        if not (0 <= r < ny and 0 <= c < nx):
            return PlanResult(None, np.inf, None, f"{name} ({x:.2f}, {y:.2f}) is outside the costmap")
        if not np.isfinite(w[r, c]):
            return PlanResult(None, np.inf, None, f"{name} ({x:.2f}, {y:.2f}) is in an occupied cell "
                                                  f"(cost {grid.costs[r, c]})")
        ends.append((r, c))
    mcp = MCP_Geometric(w, fully_connected=True)
    cum, _ = mcp.find_costs([ends[0]], [ends[1]], find_all_ends=True)
    total = float(cum[ends[1]])
    if not np.isfinite(total):
        return PlanResult(None, np.inf, None, "no path between start and goal")
    cells = np.asarray(mcp.traceback(ends[1]), dtype=np.int64).reshape(-1, 2)
    x, y = grid.cell_to_world(cells[:, 0], cells[:, 1])
    path = np.stack([x, y], axis=1)
    path[0] = start_xy
    path[-1] = goal_xy
    return PlanResult(path, total, cells, "")


def path_blocked(grid: CostGrid, path: np.ndarray) -> bool:
    """True if any point of `path` (N, 2) lies on a cell of cost >= 253 (Nav2 IsPathValid)."""
    if path is None or len(path) == 0:
        return False
    return bool(np.any(grid.cost_at(path[:, 0], path[:, 1]) >= INSCRIBED_INFLATED_OBSTACLE))
