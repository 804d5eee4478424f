"""Training data from the simulator: frame-format datasets, resumable and atomic.

Frames come in groups of `views_per_world` from one seeded world. Study scenes and
the indoor generator are seen from robot-like poses (camera 0.25-0.40 m above the
floor, facing glass more often than not); the tabletop generator from its own views.
Frame i's world seed and pose come from (base seed, i) alone, so any subset of a
dataset can be regenerated bit for bit, and a rerun skips finished frames.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from experiments.io import atomic_write_json, ensure_writable_dir
from optigeo.frames import write_index

ROBOT_VIEW_WORLDS = ("glass_door", "glass_partition", "glass_obstacles", "indoor_random")
DEFAULT_WORLDS = ROBOT_VIEW_WORLDS + ("tabletop_glassware",)


@dataclass(frozen=True)
class GenConfig:
    """What to generate. `worlds` are drawn round-robin, one world per group of views."""

    worlds: tuple[str, ...] = DEFAULT_WORLDS
    frames: int = 1000
    views_per_world: int = 8
    seed: int = 1_000_000  # far from the study's world seeds (0 .. trials-1)
    width: int = 424
    height: int = 240
    sensor: str = "d435"

    def __post_init__(self):
        if not 1 <= self.frames <= 10_000_000:
            raise ValueError(f"frames={self.frames!r} out of range 1..1e7")
        if not 1 <= self.views_per_world <= 64:
            raise ValueError(f"views_per_world={self.views_per_world!r} out of range 1..64")
        if self.seed < 0:
            raise ValueError(f"seed={self.seed!r} must be >= 0")
        if not self.worlds:
            raise ValueError("worlds must name at least one world")


def _robot_poses(world, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Camera poses of a robot standing in free space, mostly facing glass."""
    import mujoco

    from worlds.geometry import look_at
    from worlds.optics import CLASS_INDEX, geom_classes
    from worlds.static_map import footprint_map

    truth = footprint_map(world.model)
    from scipy import ndimage

    clear = ndimage.distance_transform_edt(~truth.occupied) * truth.resolution > 0.45
    rows, cols = np.nonzero(clear)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    classes = geom_classes(world.model)
    targets = data.geom_xpos[np.isin(classes, [CLASS_INDEX["transparent"], CLASS_INDEX["mirror"]])]
    poses = []
    for _ in range(n):
        k = rng.integers(len(rows))
        x = truth.origin[0] + (cols[k] + rng.uniform()) * truth.resolution
        y = truth.origin[1] + (rows[k] + rng.uniform()) * truth.resolution
        z = rng.uniform(0.25, 0.40)
        if len(targets) and rng.uniform() < 0.7:
            t = targets[rng.integers(len(targets))]
            yaw = math.atan2(t[1] - y, t[0] - x) + rng.normal(0.0, 0.35)
        else:
            yaw = rng.uniform(-math.pi, math.pi)
        pitch = rng.normal(0.0, 0.08)
        eye = np.array([x, y, z])
        target = eye + np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), -math.sin(pitch)])
        poses.append(look_at(eye, target))
    return poses


def _group_poses(world, name: str, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    if name in ROBOT_VIEW_WORLDS:
        return _robot_poses(world, n, rng)
    views = list(world.views)
    return [views[i % len(views)] for i in range(n)]


def generate(cfg: GenConfig, out: str | Path, progress: bool = True) -> dict:
    """Generate (or finish) the dataset in `out`; return its dataset.json content."""
    import mujoco
    from tqdm import tqdm

    from optigeo.frames import write_frame
    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors import DepthSensor, sensor_config
    from worlds import build_world
    from worlds.registry import WORLDS

    from experiments.datagen.render_frame import sensor_rng

    for name in cfg.worlds:
        if name not in WORLDS:
            raise ValueError(f"unknown world {name!r}; expected one of {sorted(WORLDS)}")
    camera = CameraSpec(cfg.width, cfg.height)
    scfg = sensor_config(cfg.sensor)
    sensor = DepthSensor(scfg)
    out = ensure_writable_dir(out)
    config_path = out / "gen_config.json"
    if config_path.exists() and json.loads(config_path.read_text()) != _jsonable(cfg):
        raise ValueError(f"{out} holds a dataset made with another config ({config_path}); use another --out")
    atomic_write_json(config_path, _jsonable(cfg))

    n_groups = math.ceil(cfg.frames / cfg.views_per_world)
    bar = tqdm(total=cfg.frames, desc="frames", unit="frame", disable=not progress)
    for g in range(n_groups):
        name = cfg.worlds[g % len(cfg.worlds)]
        ids = range(g * cfg.views_per_world, min(cfg.frames, (g + 1) * cfg.views_per_world))
        missing = [i for i in ids if not (out / _frame_name(i)).is_dir()]
        bar.update(len(ids) - len(missing))
        if not missing:
            continue
        world_seed = cfg.seed + g
        world = build_world(name, world_seed)
        rng = np.random.default_rng([cfg.seed, g])
        poses = _group_poses(world, name, len(ids), rng)
        data = mujoco.MjData(world.model)
        mujoco.mj_forward(world.model, data)
        renderer = MujocoRenderer(world.model, camera)
        try:
            for i, T in zip(ids, poses):
                if i not in missing:
                    continue
                frame = renderer.render(data, T)
                depth = sensor.measure(frame, sensor_rng(world_seed, i))
                meta = {"world": name, "seed": world_seed, "frame": i, "renderer": "mujoco",
                        "sensor": scfg.to_dict(), "label_type": "synthetic"}
                write_frame(out / _frame_name(i), frame.rgb, frame.depth, frame.K, meta, sensor_depth=depth,
                            masks=frame.masks(), world_xml=world.xml, T_world_cam=frame.T_world_cam)
                bar.update()
        finally:
            renderer.close()
    bar.close()
    return _finish(cfg, out)


def _frame_name(i: int) -> str:
    return f"frames/{i:07d}"


def _jsonable(cfg: GenConfig) -> dict:
    d = asdict(cfg)
    d["worlds"] = list(cfg.worlds)
    return d


def _finish(cfg: GenConfig, out: Path) -> dict:
    names = [_frame_name(i) for i in range(cfg.frames)]
    write_index(out, names)
    counts: dict[str, int] = {}
    for g in range(math.ceil(cfg.frames / cfg.views_per_world)):
        name = cfg.worlds[g % len(cfg.worlds)]
        counts[name] = counts.get(name, 0) + len(range(g * cfg.views_per_world,
                                                      min(cfg.frames, (g + 1) * cfg.views_per_world)))
    info = {"generator": "optigeo gen-data", "config": _jsonable(cfg), "counts": counts, "frames": cfg.frames}
    atomic_write_json(out / "dataset.json", info)
    return info
