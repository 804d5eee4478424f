"""A Unitree-Go2-sized base: planar joints, velocity actuators, a forward D435.

The hull is one box (0.70 x 0.31 x 0.40 m by default) on slide-x, slide-y and
hinge-yaw joints driven by velocity actuators, so physics resolves contacts
while the commanded (vx, wz) is tracked. The hull sits 1 cm above the floor and
the joints carry no z, so it never touches the floor: any hull contact is a
collision with an obstacle.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from worlds.optics import CLASS_INDEX, GROUP_ROBOT

HULL = "robot/hull"
CAMERA = "robot/camera"


@dataclass(frozen=True)
class RobotConfig:
    """Base geometry, limits and camera mount. Metres, seconds, radians.

    Attributes:
        length, width, height: collision hull (Unitree Go2: ~0.70 x 0.31 x 0.40).
        max_vx, max_wz: velocity limits (m/s, rad/s); reverse is limited to max_vx too.
        max_ax, max_aw: acceleration limits (m/s^2, rad/s^2).
        camera_x, camera_z: camera mount ahead of the hull centre and above the floor.
        camera_pitch: downward pitch of the camera (rad, positive looks down).
        timestep: physics step (s). kv: velocity-actuator gain (N s/m).
    """

    length: float = 0.70
    width: float = 0.31
    height: float = 0.40
    max_vx: float = 0.5
    max_wz: float = 1.0
    max_ax: float = 1.0
    max_aw: float = 2.0
    camera_x: float = 0.30
    camera_z: float = 0.30
    camera_pitch: float = 0.0
    timestep: float = 0.005
    mass: float = 15.0
    kv: float = 3000.0

    def __post_init__(self):
        for name in ("length", "width", "height", "max_vx", "max_wz", "max_ax", "max_aw", "timestep", "mass", "kv"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"robot {name}={value!r} must be > 0")
        if not 0 < self.camera_z < 2.0:
            raise ValueError(f"robot camera_z={self.camera_z!r} out of range (0, 2) m")
        if not -math.pi / 2 < self.camera_pitch < math.pi / 2:
            raise ValueError(f"robot camera_pitch={self.camera_pitch!r} out of range (-pi/2, pi/2)")
        if self.timestep > 0.05:
            raise ValueError(f"robot timestep={self.timestep!r} too large (max 0.05 s)")

    def to_dict(self) -> dict:
        return asdict(self)


def add_robot(spec: mujoco.MjSpec, cfg: RobotConfig, fovy_deg: float) -> None:
    """Add the robot (body `robot`, hull geom `robot/hull`, camera `robot/camera`) to a world spec."""
    spec.option.timestep = cfg.timestep
    # implicit in velocity: the stiff velocity actuators stay stable at 5 ms steps
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    body = spec.worldbody.add_body(name="robot", pos=[0, 0, 0])
    for name, jtype, axis in (("robot/x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
                              ("robot/y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
                              ("robot/yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1])):
        body.add_joint(name=name, type=jtype, axis=axis, damping=0.0, armature=0.05)
        spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[cfg.kv] + [0] * 9,
                          biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0, 0, -cfg.kv] + [0] * 7,
                          ctrllimited=False)
    body.add_geom(name=HULL, type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[cfg.length / 2, cfg.width / 2, cfg.height / 2],
                  pos=[0, 0, 0.01 + cfg.height / 2], mass=cfg.mass, rgba=[0.2, 0.2, 0.2, 1],
                  group=GROUP_ROBOT, userdata=[CLASS_INDEX["opaque"]], friction=[0.0, 0.0, 0.0])
    # MuJoCo cameras look along their -z with +y up: forward (+x body) is -z_cam.
    c, s = math.cos(cfg.camera_pitch), math.sin(cfg.camera_pitch)
    body.add_camera(name=CAMERA, pos=[cfg.camera_x, 0, cfg.camera_z], fovy=fovy_deg,
                    xyaxes=[0, -1, 0, s, 0, c])


class RobotState:
    """Joint addresses and the commanded-velocity ramp of the robot in a compiled model."""

    def __init__(self, model: mujoco.MjModel, cfg: RobotConfig):
        self.cfg = cfg
        self.hull = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, HULL)
        self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot")
        self.qpos = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
                     for j in ("robot/x", "robot/y", "robot/yaw")]
        self.dof = [model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
                    for j in ("robot/x", "robot/y", "robot/yaw")]
        self.act = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, j)
                    for j in ("robot/x", "robot/y", "robot/yaw")]
        self.v = 0.0
        self.w = 0.0

    def set_pose(self, data: mujoco.MjData, x: float, y: float, yaw: float) -> None:
        data.qpos[self.qpos] = [x, y, yaw]
        data.qvel[self.dof] = 0.0
        self.v = self.w = 0.0

    def pose(self, data: mujoco.MjData) -> tuple[float, float, float]:
        x, y, yaw = (float(v) for v in data.qpos[self.qpos])
        return x, y, math.atan2(math.sin(yaw), math.cos(yaw))

    def command(self, data: mujoco.MjData, vx: float, wz: float, dt: float) -> None:
        """Clip to limits, ramp with the acceleration limits over dt, set actuator targets."""
        cfg = self.cfg
        vx = float(np.clip(vx, -cfg.max_vx, cfg.max_vx))
        wz = float(np.clip(wz, -cfg.max_wz, cfg.max_wz))
        self.v += float(np.clip(vx - self.v, -cfg.max_ax * dt, cfg.max_ax * dt))
        self.w += float(np.clip(wz - self.w, -cfg.max_aw * dt, cfg.max_aw * dt))
        yaw = data.qpos[self.qpos[2]]
        data.ctrl[self.act] = [self.v * math.cos(yaw), self.v * math.sin(yaw), self.w]
