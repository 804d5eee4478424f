"""A stress sweep: one study per grid cell, resumable, summarised in sweep.csv and sweep.png.

Layout of the output folder:

    sweep.json          the sweep's setup (parameters, values, sources, trials, ...)
    cells/<cell>/       one study per cell (`run_study`: trials.jsonl, results.json, report.md)
    sweep.csv           one row per cell and source (rewritten after every cell)
    sweep.png           success against each parameter, one line per source

Resuming skips the cells whose study finished (results.json and report.md written,
no errored trial) and resumes the others from their trials.jsonl, so a killed sweep
loses at most the trials that were running. The folder carries the `stress` output
marker (experiments.io); `force` starts over, removing only the files above.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from experiments.io import (atomic_write_bytes, atomic_write_json, claim_output_dir, create_output_dir,
                            remove_outputs)
from experiments.stress.grid import SweepParam, Value, cell_name, cells, format_value
from experiments.stress.plot import plot_sweep
from experiments.stress.sources import Source, display_spec
from experiments.study.runner import StudyConfig, run_study
from experiments.study.runner import validate as validate_study
from experiments.study.trial import OUTCOMES, TrialConfig
from planners.config import DEFAULT_NAV_PROFILE
from worlds import STUDY_WORLDS


class Cell(NamedTuple):
    name: str
    values: tuple[Value, ...]


@dataclass(frozen=True)
class SweepConfig:
    """A sweep: the grid of `params` x `sources`, each cell a study of `trials` per scene.

    sensor: the sensor preset the sensor parameters modify; nav_profile: the navigation
    profile the navigation parameters modify; time_limit: simulated seconds per trial;
    workers: trials in parallel processes (does not change results).
    """

    params: tuple[SweepParam, ...]
    sources: tuple[Source, ...]
    scenes: tuple[str, ...] = STUDY_WORLDS
    trials: int = 5
    seed: int = 0
    sensor: str = "d435"
    nav_profile: str = DEFAULT_NAV_PROFILE
    time_limit: float = 90.0
    workers: int = 1

    def __post_init__(self) -> None:
        if not self.params:
            raise ValueError("a sweep needs at least one parameter")
        if not self.sources:
            raise ValueError("a sweep needs at least one source")
        if not self.scenes:
            raise ValueError("a sweep needs at least one scene")

    def cells(self) -> list[Cell]:
        return [Cell(cell_name(self.params, v), v) for v in cells(self.params)]

    def study(self, values: tuple[Value, ...]) -> StudyConfig:
        """The StudyConfig of one cell (ValueError from the sensor or navigation config for a bad value)."""
        pairs = list(zip(self.params, values))
        sensor = tuple((p.key, v) for p, v in pairs if p.target == "sensor")
        nav = tuple((p.key, v) for p, v in pairs if p.target == "nav")
        trial = TrialConfig(sensor=self.sensor, sensor_overrides=sensor, time_limit=self.time_limit,
                            nav_profile=self.nav_profile, nav_overrides=nav)
        return StudyConfig(scenes=self.scenes, trials=self.trials, sources=tuple(s.spec for s in self.sources),
                           seed=self.seed, workers=self.workers, trial=trial)


def validate(cfg: SweepConfig) -> None:
    """Every cell's sensor and navigation config, the scenes and the sources, before anything runs."""
    base = cfg.study(())  # trials, workers, seed, time limit and profile, without any override
    for cell in cfg.cells():
        try:
            study = cfg.study(cell.values)
            study.trial.sensor_config()
        except ValueError as exc:
            raise ValueError(f"--param cell {cell.name}: {exc}") from None
    validate_study(base)  # scenes and sources are the same in every cell


def setup(cfg: SweepConfig) -> dict:
    """sweep.json: what the sweep's results depend on (not `workers`)."""
    return {"command": "stress", "sensor": cfg.sensor, "nav_profile": cfg.nav_profile,
            "params": [{"name": p.name, "target": p.target, "key": p.key, "values": list(p.values)}
                       for p in cfg.params],
            "sources": [[s.label, display_spec(s.spec)] for s in cfg.sources], "scenes": list(cfg.scenes),
            "trials": cfg.trials, "seed": cfg.seed, "time_limit": cfg.time_limit,
            "cells": [c.name for c in cfg.cells()]}


OUTPUTS = ("sweep.json", "sweep.csv", "sweep.png", "cells")  # what --force removes


def _check_resume(out: Path, cfg: SweepConfig) -> None:
    path = out / "sweep.json"
    if not path.is_file():
        raise FileNotFoundError(f"--resume: {path} does not exist; start the sweep without --resume")
    logged, now = json.loads(path.read_text()), setup(cfg)
    diff = [k + (f" {logged.get(k)!r} -> {now.get(k)!r}" if isinstance(now.get(k), (str, int, float)) else "")
            for k in sorted(set(logged) | set(now)) if logged.get(k) != now.get(k)]
    if diff:
        raise ValueError(f"--resume: {out} was swept with different settings ({', '.join(diff)}); "
                         "use the same options (e.g. --nav-profile) or another --out")


def run_sweep(cfg: SweepConfig, out: str | Path, resume: bool = False, force: bool = False, progress: bool = True,
              ray_address: str | None = None) -> list[dict]:
    """Run (or resume) the sweep into `out`; return sweep.csv's rows (values typed).

    Raises ValueError / FileNotFoundError before anything is created for bad
    parameters, sources or scenes, an `out` that is not this command's (or holds an
    earlier sweep, without `resume` or `force`), or a resumed sweep whose settings differ.
    """
    out = claim_output_dir(out, "stress", force=force, resume=resume, resumable=True)
    validate(cfg)
    if resume:
        _check_resume(out, cfg)
    create_output_dir(out, "stress")
    if force:
        remove_outputs(out, OUTPUTS)
    atomic_write_json(out / "sweep.json", setup(cfg))
    rows: list[dict] = []
    all_cells = cfg.cells()
    for i, cell in enumerate(all_cells):
        study, cell_dir = cfg.study(cell.values), out / "cells" / cell.name
        results = _finished(cell_dir) if resume else None
        if results is None:
            results = run_study(study, cell_dir, resume=resume, progress=progress, ray_address=ray_address)
        cell_rows = _rows(cfg, cell, results)
        rows += cell_rows
        atomic_write_bytes(out / "sweep.csv", to_csv(cfg, rows))
        if progress:
            print(f"cell {i + 1}/{len(all_cells)} {cell.name}: " + ", ".join(
                f"{r['source']} {r['successes']}/{r['trials']}" for r in cell_rows), flush=True)
    plot_sweep(out / "sweep.png", cfg, rows)
    return rows


def _finished(cell_dir: Path) -> dict | None:
    """A cell's results when its study finished (results.json and report.md written) without
    errored trials, else None (resuming it runs only the missing and errored trials)."""
    results, report = cell_dir / "results.json", cell_dir / "report.md"
    if results.is_file() and report.is_file():
        data = json.loads(results.read_text())
        if not any(t["outcome"] == "error" for t in data["trials"]):
            return data
    return None


def _rows(cfg: SweepConfig, cell: Cell, results: dict) -> list[dict]:
    out = []
    for source in cfg.sources:
        s = results["sources"][source.spec]
        row: dict = {p.name: v for p, v in zip(cfg.params, cell.values)}
        row.update(source=source.label, trials=s["trials"], successes=s["success"], rate=s["success_rate"],
                   wilson_lo=s["ci95"][0], wilson_hi=s["ci95"][1], spl=s["spl"])
        row.update(s["outcomes"])
        row["cell"] = cell.name
        out.append(row)
    return out


def outcome_columns(cfg: SweepConfig, rows: list[dict]) -> list[str]:
    """The outcome counts in the rows: the study's outcomes in their order, then any others."""
    fixed = {p.name for p in cfg.params} | {"source", "trials", "successes", "rate", "wilson_lo", "wilson_hi",
                                            "spl", "cell"}
    others = {k for r in rows for k in r if k not in fixed and k not in OUTCOMES}
    return list(OUTCOMES) + sorted(others)


def to_csv(cfg: SweepConfig, rows: list[dict]) -> bytes:
    """sweep.csv's bytes: parameter values, source, counts, rate, Wilson 95% bounds, SPL, outcomes, cell."""
    names = [p.name for p in cfg.params]
    extra = outcome_columns(cfg, rows)
    header = names + ["source", "trials", "successes", "rate", "wilson_lo", "wilson_hi", "spl"] + extra + ["cell"]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for r in rows:
        writer.writerow([format_value(r[n]) for n in names] + [r["source"], r["trials"], r["successes"]]
                        + [f"{r[k]:.4f}" for k in ("rate", "wilson_lo", "wilson_hi", "spl")]
                        + [r.get(k, 0) for k in extra] + [r["cell"]])
    return buf.getvalue().encode()
