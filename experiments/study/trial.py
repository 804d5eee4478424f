"""One closed-loop trial: a seeded world, a depth source in the loop, an outcome."""

from __future__ import annotations

import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import cv2
import numpy as np

from experiments.study.episode import Episode
from experiments.study.video_panel import video_panel
from planners.config import DEFAULT_NAV_PROFILE, LOCAL_CONTROLLERS, NavConfig, nav_config
from planners.depth_sources import DepthSourceError
from sim.camera import CameraSpec
from sim.sensors import any_sensor_config

OUTCOMES = ("success", "collision", "timeout", "gave_up", "error")
# How results format 1 filed a give-up: outcome "timeout" with this detail (see formats.py).
LEGACY_GAVE_UP = "navigator gave up (recoveries exhausted)"
POLICY_PREFIX = "ppo:"  # --controller ppo:PATH: an RL policy drives instead of the navigator
CUSTOM_PROFILE = "custom"  # nav_profile of a config whose NavConfig was given, not made from a profile
# load(path) -> driver(episode, depth, K, T) -> command, of a "ppo:PATH" controller. The RL
# package registers its loader here (experiments.rl.driver: POLICY_LOADERS["ppo"] =
# load_driver), or the caller passes it: the study never imports the RL package, which
# builds on the study.
PolicyLoader = Callable[[str], Callable]
POLICY_LOADERS: dict[str, PolicyLoader] = {}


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
        path_sample: seconds between recorded trajectory points.
        nav_profile, nav_overrides: the navigation profile (`planners.config.NAV_PROFILES`)
            and ((field, value), ...) applied to it (`--nav-profile`, `--nav-set`).
        controller: "" = the profile's own local controller; a key of
            `planners.config.LOCAL_CONTROLLERS` ("rpp", "mppi") = that local controller
            (`NavConfig.local_controller`); "ppo:PATH" = an RL policy
            (`experiments.rl.driver.load_driver(PATH)`) drives instead of the navigator.
        nav: the navigation stack (`planners.config.NavConfig`); its goal checker's
            `xy_goal_tolerance` is the success radius. None (default) = made from
            nav_profile, nav_overrides and controller. Given, it must agree with them
            when they are not the defaults; a given stack that is no profile's is
            recorded as nav_profile "custom".
    """

    sensor: str = "d435"
    sensor_overrides: tuple[tuple[str, float | bool], ...] = ()
    width: int = CameraSpec.width
    height: int = CameraSpec.height
    fovy_deg: float = CameraSpec.fovy_deg
    time_limit: float = 90.0
    control_rate: float = 10.0
    perception_rate: float = 5.0
    path_sample: float = 0.5
    nav_profile: str = DEFAULT_NAV_PROFILE
    nav_overrides: tuple[tuple[str, float | bool], ...] = ()
    controller: str = ""
    nav: NavConfig | None = None

    def __post_init__(self):
        if not 1.0 <= self.time_limit <= 3600.0:
            raise ValueError(f"time_limit={self.time_limit!r} out of range 1..3600 s")
        if not 1.0 <= self.control_rate <= 100.0:
            raise ValueError(f"control_rate={self.control_rate!r} out of range 1..100 Hz")
        if not 0.5 <= self.perception_rate <= self.control_rate:
            raise ValueError(f"perception_rate={self.perception_rate!r} out of range 0.5..control_rate Hz")
        check_controller(self.controller)
        if self.nav is not None and not isinstance(self.nav, NavConfig):
            raise ValueError(f"nav: expected planners.config.NavConfig, got {type(self.nav).__name__}")
        if self.nav_profile == CUSTOM_PROFILE:
            if self.nav is None:
                raise ValueError(f"nav_profile={CUSTOM_PROFILE!r} needs the NavConfig itself in nav")
            object.__setattr__(self, "nav", _with_controller(self.nav, self.controller))
            return
        made = _with_controller(nav_config(self.nav_profile, dict(self.nav_overrides)), self.controller)
        given = None if self.nav is None else _with_controller(self.nav, self.controller)
        if given is not None and given != made:
            if self.nav_profile != DEFAULT_NAV_PROFILE or self.nav_overrides:
                raise ValueError(f"nav: differs from nav_profile={self.nav_profile!r} with nav_overrides="
                                 f"{list(self.nav_overrides)}; pass one or the other")
            object.__setattr__(self, "nav_profile", CUSTOM_PROFILE)  # the record says what ran
        object.__setattr__(self, "nav", made if given is None else given)

    def sensor_config(self):
        """The robot camera's sensor config: the preset with the overrides applied
        (a physically based preset such as d435-pbr gives an ActiveStereoConfig)."""
        return any_sensor_config(self.sensor, **dict(self.sensor_overrides))

    @property
    def policy_path(self) -> str | None:
        """The RL policy file of a `ppo:PATH` controller, else None."""
        return self.controller[len(POLICY_PREFIX):] if self.controller.startswith(POLICY_PREFIX) else None


def check_controller(spec: str) -> None:
    """ValueError unless `spec` is "", one of LOCAL_CONTROLLERS or "ppo:PATH"."""
    if spec in ("", *LOCAL_CONTROLLERS) or (spec.startswith(POLICY_PREFIX) and len(spec) > len(POLICY_PREFIX)):
        return
    raise ValueError(f"controller={spec!r}: expected '' (the profile's own), one of {sorted(LOCAL_CONTROLLERS)} "
                     f"or '{POLICY_PREFIX}PATH' (an RL policy file)")


def _with_controller(nav: NavConfig, controller: str) -> NavConfig:
    """`nav` with its local controller replaced by "rpp" / "mppi"; unchanged otherwise."""
    if controller not in LOCAL_CONTROLLERS:
        return nav
    return replace(nav, local_controller=controller)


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


TRIALS_PER_BASE = 100_000  # trials of one base seed before the next base's worlds


def trial_seed(base_seed: int, trial: int) -> int:
    """World seed of trial i: the same for every source, so sources meet identical worlds."""
    return base_seed * TRIALS_PER_BASE + trial


def seed_trial(world_seed: int) -> tuple[int, int]:
    """(base seed, trial) whose `trial_seed` is `world_seed`: the trial that runs in that world."""
    return divmod(world_seed, TRIALS_PER_BASE)


def run_trial(scene: str, trial: int, source_spec: str, cfg: TrialConfig, base_seed: int = 0,
              video_path: str | None = None, policy_loader: PolicyLoader | None = None,
              on_frame: Callable[[Episode, np.ndarray], None] | None = None) -> TrialRecord:
    """Run one trial. A depth source that breaks (DepthSourceError) becomes outcome `error`
    with a one-line detail naming the source and the reason; any other exception
    becomes `error` with its traceback in `detail`. `policy_loader` loads a `ppo:PATH`
    controller's policy (default: the registered POLICY_LOADERS["ppo"]). `on_frame(episode,
    depth)` is called after each perception tick's control step (experiments.study.trace)."""
    seed = trial_seed(base_seed, trial)
    record = TrialRecord(scene, trial, source_spec, seed, "error")
    t0 = time.perf_counter()
    try:
        _run(record, scene, seed, source_spec, cfg, video_path, policy_driver(cfg, policy_loader), on_frame)
    except DepthSourceError as exc:
        _fail(record, str(exc))
    except Exception:
        _fail(record, traceback.format_exc(limit=8))
    record.wall_s = round(time.perf_counter() - t0, 3)
    return record


def _fail(record: TrialRecord, detail: str) -> None:
    """An errored trial: no outcome of the robot, no path statistics."""
    record.outcome, record.detail = "error", detail
    record.collided_with = record.collided_class = None
    record.spl = 0.0


def error_record(scene: str, trial: int, source_spec: str, base_seed: int, detail: str) -> TrialRecord:
    """The record of a trial that never reported (stopped at the wall-clock limit, or its
    worker process died)."""
    return TrialRecord(scene, trial, source_spec, trial_seed(base_seed, trial), "error", detail=detail)


def policy_loader_for(cfg: TrialConfig, loader: PolicyLoader | None = None) -> PolicyLoader | None:
    """The loader of a `ppo:PATH` controller's policy (`loader`, else the registered one),
    or None for the navigator. ValueError when there is none (the rl extra is missing)."""
    if cfg.policy_path is None:
        return None
    loader = loader or POLICY_LOADERS.get(POLICY_PREFIX[:-1])
    if loader is None:
        raise ValueError("--controller ppo: needs the rl extra (pip install -e '.[rl]') and its loader "
                         "(import experiments.rl.driver, which registers it)")
    return loader


def policy_driver(cfg: TrialConfig, loader: PolicyLoader | None = None):
    """The RL policy of a `ppo:PATH` controller as driver(episode, depth, K, T) -> command, or None."""
    loader = policy_loader_for(cfg, loader)
    return None if loader is None else loader(cfg.policy_path)


def _run(record: TrialRecord, scene: str, seed: int, source_spec: str, cfg: TrialConfig, video_path,
         driver, on_frame=None) -> None:
    episode = Episode(scene, seed, source_spec, cfg, simulate_sensor=True if video_path else None)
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
            # a policy updates the costmap itself (episode.update_costmap), then decides
            cmd = driver(episode, depth, K, T) if driver else episode.navigate(depth, K, T)
            collision = episode.advance(cmd)
            if on_frame and depth is not None:
                on_frame(episode, depth)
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
                record.outcome = "gave_up"
                record.detail = _failure_reason(nav)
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


def _failure_reason(nav) -> str:
    """Why the navigator gave up, from its last event ("failed: <why>")."""
    for _, event in reversed(getattr(nav, "events", [])):
        if event.startswith("failed: "):
            return "navigator gave up: " + event[len("failed: "):]
    return "navigator gave up"


class _Video:
    """MP4 of a trial: RGB | sensor depth | depth used | costmap with path."""

    def __init__(self, path: str):
        self.path = path
        self.writer = None

    def add(self, obs, depth_used, nav) -> None:
        panel = video_panel(obs.frame.rgb, obs.sensor_depth, depth_used, nav.debug(), obs.pose)
        if self.writer is None:
            h, w = panel.shape[:2]
            self.writer = cv2.VideoWriter(self.path, cv2.VideoWriter_fourcc(*"mp4v"), 5.0, (w, h))
        self.writer.write(cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
