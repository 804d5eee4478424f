"""Shortest feasible path length (for SPL): geodesic on the true map, glass included."""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric


def shortest_path_length(occupied: np.ndarray, origin: tuple[float, float], resolution: float,
                         start: tuple[float, float], goal: tuple[float, float], clearance: float) -> float:
    """Length (m) of the shortest 8-connected path keeping `clearance` from occupied cells.

    Returns inf when the goal is unreachable.
    """
    free_dist = ndimage.distance_transform_edt(~occupied) * resolution
    traversable = free_dist > clearance
    cost = np.where(traversable, 1.0, np.inf)

    def cell(p):
        return (int((p[1] - origin[1]) / resolution), int((p[0] - origin[0]) / resolution))

    s, g = cell(start), cell(goal)
    shape = occupied.shape
    if not all(0 <= c[0] < shape[0] and 0 <= c[1] < shape[1] for c in (s, g)):
        return float("inf")
    # start/goal themselves may sit within the clearance band of a wall; let them through
    cost[s] = cost[g] = 1.0
    mcp = MCP_Geometric(cost, fully_connected=True)
    cum, _ = mcp.find_costs([s], [g])
    return float(cum[g] * resolution)
