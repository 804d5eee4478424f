"""Regression suites: fixed, seeded small studies defined in experiments/configs/regress_<name>.json,
and the setup a baseline records so that it is compared only with runs of the same setup."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from experiments.study.trial import TrialConfig
from optigeo.atomic import read_json_object
from planners.config import DEFAULT_NAV_PROFILE

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@dataclass(frozen=True)
class Suite:
    """A regression suite.

    Attributes:
        name: the suite's name (`--suite NAME`, file regress_NAME.json).
        scenes: study scenes; every trial i of a scene uses world seed trial_seed(seed, i).
        trials: trials per scene and source (1..100: a suite is small).
        sources: depth sources as `--sources` takes them (sensor, oracle, student, LABEL=SPEC).
        seed: base seed of the world seeds.
        sensor: the robot camera's sensor preset.
        nav_profile: the navigation profile; None = the default profile
            (planners.config.DEFAULT_NAV_PROFILE) at the time of the run.
        time_limit: simulated seconds per trial.
        description: what the suite is for (free text).
    """

    name: str
    scenes: tuple[str, ...]
    trials: int
    sources: tuple[str, ...]
    seed: int = 0
    sensor: str = "d435"
    nav_profile: str | None = None
    time_limit: float = 90.0
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.trials, int) or not 1 <= self.trials <= 100:
            raise ValueError(f"suite {self.name!r}: trials={self.trials!r} must be an integer in [1, 100]")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"suite {self.name!r}: seed={self.seed!r} must be an integer >= 0")
        if not self.scenes or not self.sources:
            raise ValueError(f"suite {self.name!r}: needs at least one scene and one source")
        if not 1.0 <= self.time_limit <= 3600.0:
            raise ValueError(f"suite {self.name!r}: time_limit={self.time_limit!r} out of range [1, 3600] s")

    @property
    def profile(self) -> str:
        """The navigation profile this run uses (the default one when the suite names none)."""
        return self.nav_profile or DEFAULT_NAV_PROFILE

    def trial_config(self) -> TrialConfig:
        """The TrialConfig of every trial (ValueError for an unknown sensor preset or profile)."""
        return TrialConfig(sensor=self.sensor, time_limit=self.time_limit, nav_profile=self.profile)


def suite_path(name: str) -> Path:
    """The file of suite `name`: experiments/configs/regress_<name>.json, or `name` itself when it
    is a path to a .json file (a suite kept outside the package)."""
    return Path(name) if name.endswith(".json") else CONFIGS / f"regress_{name}.json"


def suite_name(path: Path) -> str:
    return path.stem[len("regress_"):] if path.stem.startswith("regress_") else path.stem


def baseline_path(name: str) -> Path:
    """A suite's baseline beside its file: experiments/configs/regress_<name>_baseline.json for
    the suites here, <file>_baseline.json for a suite given as a path."""
    path = suite_path(name)
    return path.with_name(f"{path.stem}_baseline.json")


def available_suites() -> list[str]:
    return sorted(suite_name(p) for p in CONFIGS.glob("regress_*.json") if not p.stem.endswith("_baseline"))


def load_suite(name: str) -> Suite:
    """The suite `name` (or the suite file `name`.json); ValueError listing the suites for an
    unknown name, naming a bad key or value."""
    path = suite_path(name)
    if path.stem.endswith("_baseline") or not path.is_file():
        raise ValueError(f"--suite {name!r}: no such suite; expected one of {available_suites()} "
                         f"(files {CONFIGS.name}/regress_<name>.json) or a path to a suite's .json file")
    data = read_json_object(path, "suite")
    valid = [f.name for f in fields(Suite) if f.name != "name"]
    unknown = sorted(set(data) - set(valid))
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; valid keys: {valid}")
    for key in ("scenes", "sources"):
        if key in data:
            if not isinstance(data[key], list):
                raise ValueError(f"{path}: {key} must be a list")
            data[key] = tuple(data[key])
    try:
        return Suite(name=suite_name(path), **data)
    except TypeError as exc:
        raise ValueError(f"{path}: {exc}") from None


def suite_setup(suite: Suite) -> dict:
    """What a baseline's outcomes depend on besides the code and the sources: the suite's
    trials and seeds, the sensor preset and its every parameter, the navigation profile and
    its every parameter, and the rest of the trial configuration (JSON-serialisable)."""
    trial = suite.trial_config()
    rest = {k: v for k, v in asdict(trial).items() if k not in ("sensor", "sensor_overrides", "nav", "nav_profile")}
    return json.loads(json.dumps({
        "scenes": list(suite.scenes), "trials": suite.trials, "seed": suite.seed,
        "sensor": suite.sensor, "sensor_config": trial.sensor_config().to_dict(),
        "nav_profile": suite.profile, "nav": asdict(trial.nav), "trial": rest}))


def setup_differences(baseline: dict, now: dict) -> list[str]:
    """The keys (nested as a.b) whose values differ between two setups."""
    out = []
    for key in sorted(set(baseline) | set(now)):
        a, b = baseline.get(key), now.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += [f"{key}.{k}" for k in setup_differences(a, b)]
        elif a != b:
            out.append(key)
    return out


def check_same_setup(baseline: dict, now: dict, path: Path) -> None:
    """ValueError unless the baseline at `path` was made with this setup: naming the sensor preset
    and navigation profile when they differ, else the parameters that do."""
    then = baseline.get("setup", {})
    hint = f"rerun with --update-baseline to make a new baseline for this setup (it rewrites {path})"
    for key, what in (("nav_profile", "navigation profile"), ("sensor", "sensor preset")):
        if then.get(key) != now[key]:
            raise ValueError(f"baseline {path} was made with {what} {then.get(key)!r}, this run uses {now[key]!r}; "
                             f"{hint}")
    diff = setup_differences(then, now)
    if diff:
        shown = ", ".join(diff[:8]) + (", ..." if len(diff) > 8 else "")
        raise ValueError(f"baseline {path} was made with another setup ({shown} differ); {hint}")
