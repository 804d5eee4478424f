"""Running a scene: physics, robot base, cameras, renderers, depth-sensor models."""

import os

# The one place the GL backend defaults to headless EGL. Importing any sim module runs
# this first, so mujoco, when sim is what first imports it, binds its own GLContext and
# Renderer to EGL. MujocoRenderer makes an EGL context whenever MUJOCO_GL is egl, even if
# mujoco was imported earlier (sim.render._gl_context_class). A value set by the user wins.
os.environ.setdefault("MUJOCO_GL", "egl")
