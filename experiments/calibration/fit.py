"""Fit the parametric depth-sensor model to the physically based one.

Glass scenes are rendered once with MuJoCo (the `Frame` the parametric model
reads) and measured once with the physically based sensor (`d435-pbr`: Mitsuba
IR pair + semi-global matching). The statistics of `experiments.calibration.real`
(glass no-return, returns > 1 cm behind the glass, their median error, opaque
no-return and AbsRel) are computed per scene group for both; a coordinate search
over a grid of the parametric model's glass and noise parameters, on those cached
frames with fixed noise seeds, minimises the scaled squared differences. The
shipped preset is not changed: the fitted values are a report.
"""

from __future__ import annotations

import math
from typing import Mapping, NamedTuple, Sequence

import numpy as np

from experiments.calibration.real import OPAQUE_RANGE, SENSOR_STATS, SIM_RANGE, sim_stats

DEFAULT_SCENES = ("tabletop_glassware", "glass_door", "glass_partition")
TABLETOP = "tabletop_glassware"
# a statistic's scale in the loss, absolute + relative to the target: a difference of
# one scale costs 1. The median error is relative too: behind a glass door it is metres
# (the background), on glassware millimetres, and both should weigh alike.
STAT_SCALES: dict[str, tuple[float, float]] = {
    "no_return": (0.05, 0.0), "behind_1cm": (0.05, 0.0), "median_error_mm": (10.0, 0.1),
    "opaque_no_return": (0.05, 0.0), "opaque_absrel": (0.001, 0.0)}
# what each statistic constrains: glass outcome rates, the edge blend (error of the
# returns), opaque dropout and disparity noise
FIT_GRID: dict[str, tuple[float, ...]] = {
    "glass_leak_prob": (0.0, 0.1, 0.2, 0.3, 0.45, 0.6, 0.75, 0.9, 1.0),
    "glass_surface_prob": (0.0, 0.02, 0.04, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0),
    "glass_edge_prob": (0.0, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8),
    "glass_edge_contrast": (0.0, 1.0, 3.0, 6.0, 10.0, 20.0),
    "opaque_dropout_prob": (0.0, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3),
    "subpixel_std": (0.03, 0.05, 0.08, 0.12, 0.16, 0.24, 0.32),
}
_NOISE_TAG = 0x5E45  # parametric noise stream, as calibrate-real
_PBR_TAG = 0x9B12  # physically based sensor stream


class FrameGroup(NamedTuple):
    """Frames of one scene kind and the statistics the fit aims at.

    name: scene name; frames: `sim.frame.Frame`s; target: statistic -> value (the
    physically based sensor's mean over the frames); depth_range: truth range (m)
    of the statistics.
    """

    name: str
    frames: list
    target: dict
    depth_range: tuple[float, float]


class FitResult(NamedTuple):
    """params: fitted field -> value; loss_before / loss_after: the loss at the base
    config and at the fit; evaluations: parametric runs over all frames."""

    params: dict
    loss_before: float
    loss_after: float
    evaluations: int


def depth_range_for(scene: str) -> tuple[float, float]:
    """Tabletop statistics use the real frames' 0.3-1.3 m; the study scenes 0.3-3 m."""
    return SIM_RANGE if scene == TABLETOP else OPAQUE_RANGE


def mean_stats(frames: Sequence, depths: Sequence[np.ndarray], depth_range: tuple[float, float]) -> dict:
    """Statistic -> mean over frames (frames where it is undefined are skipped; NaN if all)."""
    per_frame = sim_stats(list(frames), list(depths), depth_range)
    out = {}
    for name in SENSOR_STATS:
        v = np.array([s[name] for s in per_frame], float)
        v = v[np.isfinite(v)]
        out[name] = float(v.mean()) if v.size else math.nan
    return out


def measure_parametric(cfg, frames: Sequence, seed: int) -> list[np.ndarray]:
    """The parametric sensor's depth of every frame; frame i uses the noise seed [seed, i, tag]."""
    from sim.sensors import DepthSensor

    sensor = DepthSensor(cfg)
    return [sensor.measure(f, np.random.default_rng([seed, i, _NOISE_TAG])) for i, f in enumerate(frames)]


def loss(stats: Sequence[dict], targets: Sequence[dict]) -> float:
    """Sum over groups and statistics of ((value - target) / scale)^2, scale = abs + rel
    |target| (`STAT_SCALES`); undefined pairs are skipped."""
    total = 0.0
    for got, want in zip(stats, targets):
        for name, (absolute, relative) in STAT_SCALES.items():
            a, b = got.get(name, math.nan), want.get(name, math.nan)
            if math.isfinite(a) and math.isfinite(b):
                total += ((a - b) / (absolute + relative * abs(b))) ** 2
    return total


def group_stats(cfg, groups: Sequence[FrameGroup], seed: int) -> list[dict]:
    """The parametric sensor's mean statistics per group."""
    return [mean_stats(g.frames, measure_parametric(cfg, g.frames, seed), g.depth_range) for g in groups]


def fit_parametric(base, groups: Sequence[FrameGroup], seed: int,
                   grid: Mapping[str, Sequence[float]] = FIT_GRID, sweeps: int = 2) -> FitResult:
    """Coordinate search: each field in turn takes the grid value with the least loss
    (the others held), `sweeps` times over the fields; ties keep the current value.

    Args:
        base: the parametric `SensorConfig` to start from (its other fields stay).
        groups: frames and targets; seed: the parametric noise seed (fixed, so the
            loss is a deterministic function of the parameters).
    Returns:
        FitResult.
    Raises:
        ValueError: a grid field that SensorConfig does not have, or sweeps < 1.
    """
    import dataclasses

    unknown = sorted(set(grid) - set(base.field_names()))
    if unknown:
        raise ValueError(f"fit grid fields {unknown} are not SensorConfig fields")
    if sweeps < 1:
        raise ValueError(f"sweeps={sweeps}: expected at least 1")
    targets = [g.target for g in groups]
    evaluations = 0

    def evaluate(params: dict) -> float:
        nonlocal evaluations
        evaluations += 1
        return loss(group_stats(dataclasses.replace(base, **params), groups, seed), targets)

    current = {name: getattr(base, name) for name in grid}
    best = before = evaluate(current)
    for _ in range(sweeps):
        changed = False
        for name, values in grid.items():
            for v in values:
                if v == current[name]:
                    continue
                trial = evaluate({**current, name: v})
                if trial < best - 1e-12:
                    best, current, changed = trial, {**current, name: v}, True
        if not changed:
            break
    return FitResult(current, before, best, evaluations)


def render_groups(scenes: Sequence[str], seeds: Sequence[int], pbr_cfg, size: tuple[int, int]):
    """Render every scene x seed with MuJoCo and measure it with the physically based sensor.

    Views: every view of each world, plus, for the study scenes, views[0] moved until
    the glass is 1.2 m ahead (`calibration.closer_view`).

    Returns:
        {scene: (frames, pbr depths)}.
    """
    import mujoco

    from experiments.calibration.real import closer_view
    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors.active_stereo import ActiveStereoSensor
    from worlds import build_world

    camera = CameraSpec(*size)
    pbr = ActiveStereoSensor(pbr_cfg)
    out: dict[str, tuple[list, list]] = {}
    for scene in scenes:
        frames, depths = [], []
        for seed in seeds:
            world = build_world(scene, seed)
            data = mujoco.MjData(world.model)
            mujoco.mj_forward(world.model, data)
            renderer = MujocoRenderer(world.model, camera)
            try:
                poses = list(world.views)
                views = [renderer.render(data, T) for T in poses]
                if scene != TABLETOP:
                    T = closer_view(views[0], poses[0])
                    if T is not None:
                        poses.append(T)
                        views.append(renderer.render(data, T))
            finally:
                renderer.close()
            for k, (T, frame) in enumerate(zip(poses, views)):
                rng = np.random.default_rng([seed, k, _PBR_TAG])
                frames.append(frame)
                depths.append(pbr.measure_scene(world.model, data, T, camera, rng))
        out[scene] = (frames, depths)
    return out


def real_ranges(real: dict[str, dict]) -> dict[str, tuple[float, float]]:
    """Statistic -> (min, max) over the real ClearGrasp D435 frames."""
    return {name: (min(s[name] for s in real.values()), max(s[name] for s in real.values()))
            for name in SENSOR_STATS}


def format_rows(name: str, pbr: dict, before: dict, after: dict, real: Mapping[str, tuple[float, float]],
                depth_range: tuple[float, float], frames: int) -> str:
    """One scene group's table: statistic | pbr | parametric before | after | real D435 range."""
    def fmt(stat: str, v: float) -> str:
        if not math.isfinite(v):
            return "-"
        if stat == "median_error_mm":
            return f"{v:.1f}"
        return f"{100 * v:.2f}%" if stat == "opaque_absrel" else f"{100 * v:.1f}%"

    lines = [f"{name} ({frames} frames, truth {depth_range[0]}-{depth_range[1]} m)",
             f"  {'statistic':<18} {'pbr':>9} {'before':>9} {'after':>9} {'real D435':>17}"]
    for stat in SENSOR_STATS:
        lo, hi = real[stat]
        lines.append(f"  {stat:<18} {fmt(stat, pbr[stat]):>9} {fmt(stat, before[stat]):>9} "
                     f"{fmt(stat, after[stat]):>9} {fmt(stat, lo) + ' - ' + fmt(stat, hi):>17}")
    return "\n".join(lines)
