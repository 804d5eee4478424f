"""Running a scene: physics, robot base, cameras, renderers, depth-sensor models."""

import os

# Headless rendering: EGL must be chosen before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
