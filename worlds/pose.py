"""The planar pose shared by worlds (starts, goals) and planners (the robot), with no
imports: planners drives real robots too and may use this module of worlds only."""

from __future__ import annotations

from typing import NamedTuple


class Pose2D(NamedTuple):
    """A planar pose on the floor (z = 0): metres and radians (yaw about +z,
    counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float
