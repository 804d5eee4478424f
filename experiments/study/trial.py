"""One closed-loop trial: a seeded world, a depth source in the loop, an outcome."""

from __future__ import annotations

import time
import traceback
from dataclasses import asdict, dataclass, field

import numpy as np

from planners.config import NavConfig

OUTCOMES = ("success", "collision", "timeout", "error")
GAVE_UP = "navigator gave up (recoveries exhausted)"  # the detail of a timeout that ended early


@dataclass(frozen=True)
class TrialConfig:
    """How a trial runs. Seconds are simulated time.

    Attributes:
        sensor: depth-sensor preset of the robot's camera.
        sensor_overrides: ((field, value), ...) applied to the preset, e.g. for
            sensor stress sweeps and ablations (`--sensor-set FIELD=VALUE`).
        width, height, fovy_deg: robot camera (D435 depth stream by default).
        time_limit: a trial that has not reached the goal by then is a timeout.
        control_rate: controller rate (Hz). perception_rate: depth frames per second
            fed to the costmap (Nav2 local costmap update rate).
        nav: the navigation stack (`planners.config.NavConfig`); its goal checker's
            `xy_goal_tolerance` is the success radius.
        path_sample: seconds between recorded trajectory points.
    """

    sensor: str = "d435"
    sensor_overrides: tuple[tuple[str, float | bool], ...] = ()
    width: int = 424
    height: int = 240
    fovy_deg: float = 58.0
    time_limit: float = 90.0
    control_rate: float = 10.0
    perception_rate: float = 5.0
    path_sample: float = 0.5
    nav: NavConfig = field(default_factory=NavConfig)

    def __post_init__(self):
        if not 1.0 <= self.time_limit <= 3600.0:
            raise ValueError(f"time_limit={self.time_limit!r} out of range 1..3600 s")
        if not 1.0 <= self.control_rate <= 100.0:
            raise ValueError(f"control_rate={self.control_rate!r} out of range 1..100 Hz")
        if not 0.5 <= self.perception_rate <= self.control_rate:
            raise ValueError(f"perception_rate={self.perception_rate!r} out of range 0.5..control_rate Hz")
        if not isinstance(self.nav, NavConfig):
            raise ValueError(f"nav: expected planners.config.NavConfig, got {type(self.nav).__name__}")

    def sensor_config(self):
        """The robot camera's sensor config: the preset with the overrides applied
        (a physically based preset such as d435-pbr gives an ActiveStereoConfig)."""
        from sim.sensors import any_sensor_config

        return any_sensor_config(self.sensor, **dict(self.sensor_overrides))


@dataclass
class TrialRecord:
    scene: str
    trial: int
    source: str
    seed: int
    outcome: str
    collided_with: str | None = None
    collided_class: str | None = None
    path_length: float = 0.0
    shortest_path: float = float("nan")
    time_s: float = 0.0
    spl: float = 0.0
    detail: str = ""
    path: list = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def trial_seed(base_seed: int, trial: int) -> int:
    """World seed of trial i: the same for every source, so sources meet identical worlds."""
    return base_seed * 100_000 + trial


def run_trial(scene: str, trial: int, source_spec: str, cfg: TrialConfig, base_seed: int = 0,
              video_path: str | None = None) -> TrialRecord:
    """Run one trial; any exception becomes outcome `error` with its traceback in `detail`."""
    seed = trial_seed(base_seed, trial)
    record = TrialRecord(scene, trial, source_spec, seed, "error")
    t0 = time.perf_counter()
    try:
        _run(record, scene, seed, source_spec, cfg, video_path)
    except Exception:
        record.outcome = "error"
        record.detail = traceback.format_exc(limit=8)
    record.wall_s = round(time.perf_counter() - t0, 3)
    return record


def _run(record: TrialRecord, scene: str, seed: int, source_spec: str, cfg: TrialConfig, video_path) -> None:
    from experiments.study.episode import Episode

    episode = Episode(scene, seed, source_spec, cfg)
    video = _Video(video_path) if video_path else None
    record.shortest_path = round(episode.shortest_path(), 4)
    nav = episode.nav
    try:
        sample_every = max(1, round(cfg.path_sample / episode.dt))
        pose = episode.pose
        record.path.append([round(pose[0], 3), round(pose[1], 3)])
        while True:
            depth, K, T = episode.perceive()
            if video and depth is not None:
                video.add(episode.last_observation, depth, nav)
            collision = episode.advance(episode.navigate(depth, K, T))
            pose = episode.pose
            if episode.steps % sample_every == 0:
                record.path.append([round(pose[0], 3), round(pose[1], 3)])
            if collision is not None:
                record.outcome = "collision"
                record.collided_with = collision.geom
                record.collided_class = collision.optical_class
                break
            if nav.status == "succeeded":
                record.outcome = "success"
                break
            if nav.status == "failed":
                record.outcome = "timeout"
                record.detail = GAVE_UP
                break
            if episode.time >= cfg.time_limit:
                record.outcome = "timeout"
                break
        record.path.append([round(pose[0], 3), round(pose[1], 3)])
        record.path_length = round(episode.travelled, 4)
        record.time_s = round(episode.time, 4)
        if record.outcome == "success" and np.isfinite(record.shortest_path):
            record.spl = round(record.shortest_path / max(record.path_length, record.shortest_path), 4)
    finally:
        episode.close()
        if video:
            video.close()


class _Video:
    """MP4 of a trial: RGB | sensor depth | depth used | costmap with path."""

    def __init__(self, path: str):
        import cv2

        self.path = path
        self.writer = None
        self.cv2 = cv2

    def add(self, obs, depth_used, nav) -> None:
        from experiments.study.video_panel import video_panel

        panel = video_panel(obs.frame.rgb, obs.sensor_depth, depth_used, nav.debug(), obs.pose)
        if self.writer is None:
            h, w = panel.shape[:2]
            self.writer = self.cv2.VideoWriter(self.path, self.cv2.VideoWriter_fourcc(*"mp4v"), 5.0, (w, h))
        self.writer.write(self.cv2.cvtColor(panel, self.cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
