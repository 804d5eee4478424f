"""The closed-loop simulator: a world with the robot, stepped by velocity commands,
observed by the robot's camera and a depth-sensor model."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.camera import CameraSpec
from sim.frame import Frame
from sim.render import MujocoRenderer
from sim.robot import CAMERA, RobotConfig, RobotState, add_robot
from sim.sensors import ActiveStereoConfig, SensorConfig, make_sensor
from worlds.optics import OPTICAL_CLASSES, geom_classes
from worlds.world import Pose2D, World


@dataclass(frozen=True)
class Collision:
    """First contact of the hull with an obstacle."""

    geom: str
    optical_class: str
    time: float


@dataclass
class Observation:
    """What `Simulator.observe` returns: the rendered frame, the sensor model's depth, and
    the robot pose (x, y, yaw) and sim time it was taken at. A depth source sees the camera
    part of it as a `planners.Obs` (experiments.study.episode builds one)."""

    frame: Frame
    sensor_depth: np.ndarray | None  # float32, 0.0 = no return; None = sensor not simulated
    pose: tuple[float, float, float]
    time: float


class Simulator:
    """A world plus robot. Deterministic: the same world, start and seed give the same run.

    Args:
        world: a compiled world (the robot is added to a copy of its MJCF).
        sensor: the depth-sensor model: a parametric SensorConfig (runs on the
            rendered frame) or an ActiveStereoConfig (`d435-pbr`: re-renders the IR
            pair with Mitsuba and matches it, seconds per frame).
        camera: the robot camera (default D435 depth stream, 424x240).
        robot: base geometry and limits.
        seed: seeds the sensor noise stream.
    """

    def __init__(self, world: World, sensor: SensorConfig | ActiveStereoConfig, camera: CameraSpec | None = None,
                 robot: RobotConfig | None = None, seed: int = 0):
        self.world = world
        self.camera = camera or CameraSpec()
        self.robot_cfg = robot or RobotConfig()
        spec = mujoco.MjSpec.from_string(world.xml)
        add_robot(spec, self.robot_cfg, self.camera.fovy_deg)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.robot = RobotState(self.model, self.robot_cfg)
        self._classes = geom_classes(self.model)
        self.renderer = MujocoRenderer(self.model, self.camera, camera_name=CAMERA)
        self.sensor = make_sensor(sensor)
        self.rng = np.random.default_rng([seed, 0xD435])
        self.time = 0.0
        self.collision: Collision | None = None
        self.reset(world.start or Pose2D(0.0, 0.0, 0.0))

    def close(self) -> None:
        self.renderer.close()

    def reset(self, start: Pose2D) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.robot.set_pose(self.data, start.x, start.y, start.yaw)
        mujoco.mj_forward(self.model, self.data)
        self.time = 0.0
        self.collision = self._first_contact()

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.robot.pose(self.data)

    def step(self, vx: float, wz: float, duration: float) -> Collision | None:
        """Hold the command for `duration` seconds of physics; return the first collision, if any."""
        dt = self.model.opt.timestep
        for _ in range(max(1, round(duration / dt))):
            self.robot.command(self.data, vx, wz, dt)
            mujoco.mj_step(self.model, self.data)
            self.time += dt
            if self.collision is None:
                self.collision = self._first_contact()
            if self.collision is not None:
                break
        return self.collision

    def observe(self, sensor: bool = True) -> Observation:
        """Render the robot camera and run the sensor model on it (sensor=False: skip the
        sensor model, sensor_depth None; its noise stream is then not drawn, which changes
        nothing for a run that never reads the sensor)."""
        mujoco.mj_forward(self.model, self.data)
        frame = self.renderer.render(self.data)
        depth = self.sensor.measure_in_scene(frame, self.model, self.data, self.camera, self.rng) if sensor else None
        return Observation(frame, depth, self.pose, self.time)

    def _first_contact(self) -> Collision | None:
        hull = self.robot.hull
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            if hull in (c.geom1, c.geom2) and c.dist <= 0.0:
                other = c.geom2 if c.geom1 == hull else c.geom1
                name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, other) or f"geom{other}"
                return Collision(name, OPTICAL_CLASSES[self._classes[other]], round(self.time, 6))
        return None


def distance(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
