"""Training data from the simulator: frame-format datasets, resumable and atomic.

Frames come in groups of `views_per_world` from one seeded world. Study scenes and
the indoor generator are seen from robot-like poses, facing glass more often than not:
`pose="varied"` puts the camera 0.25-0.40 m above the floor with a little pitch, for a
model not tied to one rig; `pose="robot"` exactly at the study robot's camera mount
(`sim.robot.RobotConfig`), for a metric model fine-tuned to that camera; `pose="approach"`
at that mount too, but standing 0.25-2.5 m from glass (inside the costmap's marking range)
and facing a random cell of it, head-on to grazing: the views a robot has while it drives up
to and along a pane, where a missed frame clears the pane from its costmap; `pose="visited"`
where a driver model's own trial in that world took the robot (DAgger: the views the
student meets under its own driving, failures included; `visited_poses` of the gen-data
command runs the trials, so this library needs no navigation). The tabletop generator is
seen from its own views.
Frame i's world seed and pose come from (base seed, i) alone, so any subset of a
dataset can be regenerated bit for bit, and a rerun skips finished frames.

Labels (`label`): "truth" writes the rendered first-surface depth as `depth.npy`
(`label_type: synthetic`); "sensor" writes the simulated sensor's depth there
(`label_type: sensor`, 0.0 = no return): metric and biased exactly where glass is,
the "real" data of the paper's recipe. Either way the clean truth is kept beside
it as `depth_truth.npy` and the sensor depth as `sensor_depth.npy`.

World seeds: training data draw from `TRAINING_SEEDS`, held-out benchmark splits
from `HELDOUT_SEEDS`; both lie above every study seed (`trial_seed(base, i) =
base * 100_000 + i` stays below 1e9 for study base seeds < 10,000) and every test
seed, so no study or test world is ever trained on.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from experiments.io import MARKER, check_same_config, claim_output_dir, clean_partial, create_output_dir
from optigeo.atomic import atomic_write_json
from optigeo.frames import write_index

ROBOT_VIEW_WORLDS = ("glass_door", "glass_partition", "glass_obstacles", "indoor_random")
DEFAULT_WORLDS = ROBOT_VIEW_WORLDS + ("tabletop_glassware",)
TRAINING_SEEDS = range(1_000_000_000, 1_500_000_000)  # world seeds of training data
HELDOUT_SEEDS = range(1_500_000_000, 2_000_000_000)  # world seeds of held-out benchmark splits
SEED_RANGES = {"train": TRAINING_SEEDS, "heldout": HELDOUT_SEEDS}
LABEL_TYPES = {"truth": "synthetic", "sensor": "sensor"}  # --label -> the frames' label_type
POSES = ("varied", "robot", "approach", "visited")
# visited(world name, world seed, n, rng) -> n camera poses (T_world_cam) of a driver's trial there
VisitedPoses = Callable[[str, int, int, np.random.Generator], list[np.ndarray]]
COMMAND = "gen-data"
ROOT_FILES = ("gen_config.json", "index.txt", "dataset.json", "frames")


@dataclass(frozen=True)
class GenConfig:
    """What to generate. `worlds` are drawn round-robin, one world per group of views.

    label: "truth" (depth.npy = rendered truth) or "sensor" (depth.npy = the sensor's depth).
    seed: base world seed; group g uses world seed `seed + g`, all inside one of SEED_RANGES.
    sensor: a frame-based sensor preset (sim.sensors), simulated for every frame.
    pose: "varied" (camera 0.25-0.40 m high, pitch ~ N(0, 0.08 rad)) or "robot" (the study
        robot's camera height and pitch) or "approach" (that mount, 0.25-2.5 m from glass,
        facing it) or "visited" (where `driver`'s trial took the robot); all but "varied"
        take robot-view worlds only.
    driver / driver_sha256: the ONNX student that drives the "visited" trials, and its digest
        (a resume with another file is refused).
    """

    worlds: tuple[str, ...] = DEFAULT_WORLDS
    frames: int = 1000
    views_per_world: int = 8
    seed: int = TRAINING_SEEDS.start
    width: int = 424
    height: int = 240
    sensor: str = "d435"
    label: str = "truth"
    pose: str = "varied"
    driver: str = ""
    driver_sha256: str = ""

    def __post_init__(self):
        if not 1 <= self.frames <= 10_000_000:
            raise ValueError(f"frames={self.frames!r} out of range 1..1e7")
        if not 1 <= self.views_per_world <= 64:
            raise ValueError(f"views_per_world={self.views_per_world!r} out of range 1..64")
        if not self.worlds:
            raise ValueError("worlds must name at least one world")
        if self.label not in LABEL_TYPES:
            raise ValueError(f"label={self.label!r}: expected one of {sorted(LABEL_TYPES)}")
        if self.pose not in POSES:
            raise ValueError(f"pose={self.pose!r}: expected one of {list(POSES)}")
        if (self.pose == "visited") != bool(self.driver):
            raise ValueError(f"pose={self.pose!r}, driver={self.driver!r}: a driver model goes with pose "
                             "'visited' and only with it")
        fixed_view = [w for w in self.worlds if w not in ROBOT_VIEW_WORLDS]
        if self.pose != "varied" and fixed_view:
            raise ValueError(f"pose={self.pose!r} needs robot-view worlds ({', '.join(ROBOT_VIEW_WORLDS)}); "
                             f"{', '.join(fixed_view)} are seen from their own views")
        seed_split(self.seed, self.groups)

    @property
    def groups(self) -> int:
        return math.ceil(self.frames / self.views_per_world)

    @property
    def split(self) -> str:
        """"train" or "heldout": the seed range holding every world seed of this dataset."""
        return seed_split(self.seed, self.groups)


def seed_split(seed: int, count: int = 1) -> str:
    """The name of the range of SEED_RANGES holding world seeds seed .. seed + count - 1.

    Raises ValueError naming the seed and the ranges when no single range holds them all.
    """
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed={seed!r}: expected an integer")
    last = seed + count - 1
    for name, seeds in SEED_RANGES.items():
        if seed in seeds and last in seeds:
            return name
    ranges = ", ".join(f"{k} [{r.start:,}, {r.stop:,})" for k, r in SEED_RANGES.items())
    raise ValueError(f"seed={seed!r}: the world seeds {seed}..{last} must lie in one range ({ranges}), "
                     "away from every study and test seed")


def _robot_poses(world, n: int, rng: np.random.Generator, pose: str) -> list[np.ndarray]:
    """Camera poses of a robot standing in free space, mostly facing glass."""
    import mujoco

    from sim.robot import RobotConfig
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
    mount = RobotConfig()
    poses = []
    for _ in range(n):
        k = rng.integers(len(rows))
        x = truth.origin[0] + (cols[k] + rng.uniform()) * truth.resolution
        y = truth.origin[1] + (rows[k] + rng.uniform()) * truth.resolution
        z = rng.uniform(0.25, 0.40)  # drawn for either pose, so both see the same places
        if len(targets) and rng.uniform() < 0.7:
            t = targets[rng.integers(len(targets))]
            yaw = math.atan2(t[1] - y, t[0] - x) + rng.normal(0.0, 0.35)
        else:
            yaw = rng.uniform(-math.pi, math.pi)
        pitch = rng.normal(0.0, 0.08)
        if pose == "robot":
            z, pitch = mount.camera_z, mount.camera_pitch
        poses.append(_camera_pose(x, y, z, yaw, pitch))
    return poses


def _camera_pose(x: float, y: float, z: float, yaw: float, pitch: float) -> np.ndarray:
    """T_world_cam of a camera at (x, y, z) looking along yaw, pitched down by pitch."""
    from worlds.geometry import look_at

    eye = np.array([x, y, z])
    return look_at(eye, eye + np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch),
                                        -math.sin(pitch)]))


APPROACH_RANGE = (0.25, 2.5)  # m from the nearest glass cell; 2.5 = CostmapConfig.obstacle_max_range
APPROACH_YAW_SD = 0.6  # rad around the bearing of the glass cell faced: head-on to grazing


def _approach_poses(world, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Robot-mount camera poses in free space APPROACH_RANGE from glass, each facing a random
    glass cell (robot poses when no free space lies that close to glass)."""
    from scipy import ndimage

    from sim.robot import RobotConfig
    from worlds.static_map import footprint_map, glass_map

    truth = footprint_map(world.model)
    glass = glass_map(world.model, truth).occupied
    res = truth.resolution
    clear = ndimage.distance_transform_edt(~truth.occupied) * res > APPROACH_RANGE[0]
    to_glass = ndimage.distance_transform_edt(~glass) * res
    rows, cols = np.nonzero(clear & (to_glass <= APPROACH_RANGE[1]))
    if not len(rows):  # no glass, or none with free space in range
        return _robot_poses(world, n, rng, "robot")
    glass_rows, glass_cols = np.nonzero(glass)
    mount = RobotConfig()
    poses = []
    for _ in range(n):
        k, j = rng.integers(len(rows)), rng.integers(len(glass_rows))
        x = truth.origin[0] + (cols[k] + rng.uniform()) * res
        y = truth.origin[1] + (rows[k] + rng.uniform()) * res
        gx = truth.origin[0] + (glass_cols[j] + 0.5) * res
        gy = truth.origin[1] + (glass_rows[j] + 0.5) * res
        yaw = math.atan2(gy - y, gx - x) + rng.normal(0.0, APPROACH_YAW_SD)
        poses.append(_camera_pose(x, y, mount.camera_z, yaw, mount.camera_pitch))
    return poses


def _group_poses(world, name: str, n: int, rng: np.random.Generator, pose: str) -> list[np.ndarray]:
    if name in ROBOT_VIEW_WORLDS:
        return _approach_poses(world, n, rng) if pose == "approach" else _robot_poses(world, n, rng, pose)
    views = list(world.views)
    return [views[i % len(views)] for i in range(n)]


def _is_old_set(path: Path) -> bool:
    """An unmarked folder holding only a gen-data set's own entries (made before markers)."""
    return (path / "gen_config.json").is_file() and all(
        e in ROOT_FILES or (e.startswith(".") and ".tmp" in e) for e in os.listdir(path))


def _check_inputs(cfg: GenConfig):
    """The sensor config, after checking worlds and sensor; ValueError naming the bad one."""
    from sim.sensors import sensor_config
    from worlds.registry import WORLDS

    for name in cfg.worlds:
        if name not in WORLDS:
            raise ValueError(f"unknown world {name!r}; expected one of {sorted(WORLDS)}")
    return sensor_config(cfg.sensor)


def generate(cfg: GenConfig, out: str | Path, progress: bool = True, visited: VisitedPoses | None = None) -> dict:
    """Generate (or finish) the dataset in `out`; return its dataset.json content.

    `out` must be new, empty, or a gen-data set of the same config (it is then finished);
    nothing is created before every input is checked. `visited` gives the poses of
    pose "visited" (required for it).

    Raises:
        ValueError: unknown world or sensor preset, `out` is not gen-data's or holds a
            set made with another config.
        PermissionError / NotADirectoryError: `out` cannot be written.
    """
    import mujoco
    from tqdm import tqdm

    from experiments.datagen.render_frame import sensor_rng
    from optigeo.frames import write_frame
    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors import DepthSensor
    from worlds import build_world

    scfg = _check_inputs(cfg)
    if (cfg.pose == "visited") != (visited is not None):
        raise ValueError("pose 'visited' takes its poses from a driver's trials (`optigeo gen-data --pose visited "
                         "--driver M.onnx`), and only it")
    camera = CameraSpec(cfg.width, cfg.height)
    sensor = DepthSensor(scfg)
    out = claim_output_dir(out, COMMAND, resume=True, adopt=_is_old_set)
    config_path = out / "gen_config.json"
    check_same_config(config_path, _jsonable(cfg), "a dataset")
    create_output_dir(out, COMMAND)
    clean_partial(out, ROOT_FILES + (MARKER,))
    clean_partial(out / "frames")  # frame folders' temporaries: .<frame>.tmp-* / .old-*
    atomic_write_json(config_path, _jsonable(cfg))

    label_type = LABEL_TYPES[cfg.label]
    bar = tqdm(total=cfg.frames, desc="frames", unit="frame", disable=not progress)
    for g in range(cfg.groups):
        name = cfg.worlds[g % len(cfg.worlds)]
        ids = _group_ids(cfg, g)
        missing = [i for i in ids if not (out / _frame_name(i)).is_dir()]
        bar.update(len(ids) - len(missing))
        if not missing:
            continue
        world_seed = cfg.seed + g
        world = build_world(name, world_seed)
        rng = np.random.default_rng([cfg.seed, g])
        poses = (visited(name, world_seed, len(ids), rng) if visited is not None
                 else _group_poses(world, name, len(ids), rng, cfg.pose))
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
                        "sensor": scfg.to_dict(), "label_type": label_type, "split": cfg.split}
                label = depth if cfg.label == "sensor" else frame.depth
                write_frame(out / _frame_name(i), frame.rgb, label, frame.K, meta, sensor_depth=depth,
                            masks=frame.masks(), world_xml=world.xml, T_world_cam=frame.T_world_cam,
                            depth_truth=frame.depth)
                bar.update()
        finally:
            renderer.close()
    bar.close()
    return _finish(cfg, out)


def _group_ids(cfg: GenConfig, g: int) -> range:
    return range(g * cfg.views_per_world, min(cfg.frames, (g + 1) * cfg.views_per_world))


def _frame_name(i: int) -> str:
    return f"frames/{i:07d}"


def _jsonable(cfg: GenConfig) -> dict:
    d = asdict(cfg)
    d["worlds"] = list(cfg.worlds)
    if cfg.pose == "varied":  # the sets made before `pose` existed keep resuming
        del d["pose"]
    if cfg.pose != "visited":  # ... and those made before a driver existed
        del d["driver"], d["driver_sha256"]
    return d


def _finish(cfg: GenConfig, out: Path) -> dict:
    write_index(out, [_frame_name(i) for i in range(cfg.frames)])
    counts: dict[str, int] = {}
    for g in range(cfg.groups):
        name = cfg.worlds[g % len(cfg.worlds)]
        counts[name] = counts.get(name, 0) + len(_group_ids(cfg, g))
    seeds = SEED_RANGES[cfg.split]
    info = {"generator": "optigeo gen-data", "config": _jsonable(cfg), "counts": counts, "frames": cfg.frames,
            "label_type": LABEL_TYPES[cfg.label], "split": cfg.split,
            "world_seeds": [cfg.seed, cfg.seed + cfg.groups - 1], "seed_range": [seeds.start, seeds.stop]}
    atomic_write_json(out / "dataset.json", info)
    return info
