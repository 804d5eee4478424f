"""What a scene is: specs, procedural generators, MJCF compilation, optical class
of every geom, and the known (opaque-only) static map."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
