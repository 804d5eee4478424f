"""`optigeo calibrate-sensor --preset d435 --against d435-pbr`: fit the parametric
sensor's glass and noise parameters to the physically based one on rendered glass
scenes, and print pbr | parametric before | after | real D435 per statistic.
The shipped preset is not changed; the fit is printed and written to
--out/calibrate_sensor.json."""

from __future__ import annotations

import argparse
import time

COMMAND = "calibrate-sensor"
HELP = "fit the parametric depth sensor to the physically based one (d435-pbr) on glass scenes"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from experiments.calibration.fit import DEFAULT_SCENES

    parser.add_argument("--preset", default="d435", help="parametric preset to fit (default d435)")
    parser.add_argument("--against", default="d435-pbr", help="physically based preset (default d435-pbr)")
    parser.add_argument("--scenes", default=",".join(DEFAULT_SCENES),
                        help=f"comma-separated worlds (default {','.join(DEFAULT_SCENES)})")
    parser.add_argument("--seeds", type=int, default=2, help="worlds per scene, seeds seed..seed+N-1 (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="first world seed (default 0)")
    parser.add_argument("--size", default="424x240", help="frame size WIDTHxHEIGHT (default 424x240)")
    parser.add_argument("--sweeps", type=int, default=2, help="coordinate-search sweeps (default 2)")
    parser.add_argument("--real-dir", default=None, help="ClearGrasp real D435 folder (default: data/cleargrasp-real-d435 in this repository)")
    parser.add_argument("--out", default="runs/calibrate_sensor", help="output folder (default runs/calibrate_sensor)")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier run of this command in --out")


def _check(args: argparse.Namespace):
    """Validate everything before any rendering; returns (base cfg, pbr cfg, scenes, size, seeds)."""
    from experiments.commands.args import pbr_preset_name, scene_list, seed_list
    from sim.camera import CameraSpec, parse_size
    from sim.sensors import sensor_config
    from sim.sensors.active_stereo_config import pbr_config
    from experiments.io import claim_output_dir
    from worlds import WORLDS

    args.out = claim_output_dir(args.out, COMMAND, force=args.force)
    seeds = seed_list(args)
    if args.sweeps < 1:
        raise ValueError(f"--sweeps={args.sweeps}: expected at least 1")
    base = sensor_config(args.preset)
    pbr = pbr_config(pbr_preset_name(args.against, "--against"))
    scenes = scene_list(args.scenes, WORLDS, "unknown world {s}")
    size = parse_size(args.size)
    CameraSpec(*size)
    return base, pbr, scenes, size, seeds


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from experiments.calibration.fit import (FrameGroup, depth_range_for, fit_parametric, format_rows,
                                              group_stats, mean_stats, real_ranges, render_groups)
    from experiments.calibration.real import REAL_DIR, real_stats
    from experiments.io import create_output_dir
    from optigeo.atomic import atomic_write_json

    base, pbr_cfg, scenes, size, seeds = _check(args)
    real = real_ranges(real_stats(args.real_dir or REAL_DIR))
    t0 = time.perf_counter()
    rendered = render_groups(scenes, seeds, pbr_cfg, size)
    t_render = time.perf_counter() - t0
    groups = [FrameGroup(s, frames, mean_stats(frames, depths, depth_range_for(s)), depth_range_for(s))
              for s, (frames, depths) in rendered.items()]
    before = group_stats(base, groups, args.seed)
    fit = fit_parametric(base, groups, args.seed, sweeps=args.sweeps)
    after = group_stats(dataclasses.replace(base, **fit.params), groups, args.seed)
    t_total = time.perf_counter() - t0

    n_frames = sum(len(g.frames) for g in groups)
    print(f"calibrate-sensor: {args.preset} fitted to {args.against} on {', '.join(scenes)}, seeds "
          f"{seeds[0]}-{seeds[-1]}, {size[0]}x{size[1]}, {n_frames} frames; real D435 = the 4 ClearGrasp "
          "tabletop frames (0.3-1.3 m), for reference")
    for g, b, a in zip(groups, before, after):
        print(format_rows(g.name, g.target, b, a, real, g.depth_range, len(g.frames)))
    print("fitted (shipped value -> fit):")
    for name, value in fit.params.items():
        print(f"  {name:<22} {getattr(base, name):>7g} -> {value:g}")
    print(f"loss {fit.loss_before:.2f} -> {fit.loss_after:.2f} ({fit.evaluations} parametric runs); "
          f"{t_render:.0f} s rendering, {t_total:.0f} s total. The {args.preset} preset is unchanged.")

    out = create_output_dir(args.out, COMMAND)
    atomic_write_json(out / "calibrate_sensor.json", _finite_or_none({
        "preset": args.preset, "against": args.against, "scenes": scenes, "seeds": seeds, "size": list(size),
        "base": base.to_dict(), "pbr": pbr_cfg.to_dict(), "fitted": fit.params,
        "loss_before": fit.loss_before, "loss_after": fit.loss_after, "evaluations": fit.evaluations,
        "groups": {g.name: {"frames": len(g.frames), "depth_range": list(g.depth_range), "pbr": g.target,
                            "before": b, "after": a} for g, b, a in zip(groups, before, after)},
        "real_range": {k: list(v) for k, v in real.items()},
        "seconds": {"render": t_render, "total": t_total}}))
    print(f"wrote {out / 'calibrate_sensor.json'}")
    _print_pane_returns(args.preset, pbr_cfg, size)
    return 0


def _print_pane_returns(preset: str, pbr_cfg, size) -> None:
    """The term the statistics above leave free: returns from inside a pane."""
    from experiments.calibration.edge_range import format_pane_returns, pane_returns
    from sim.camera import CameraSpec
    from sim.sensors import sensor_config

    base = sensor_config(preset)
    parametric = {preset: base, f"{preset} glass_surface_prob=0.04": base.replaced(glass_surface_prob=0.04)}
    seeds = list(range(6))
    print(format_pane_returns(pane_returns(parametric, pbr_cfg, seeds, CameraSpec(*size)), seeds))


def _finite_or_none(obj):
    """NaN / inf (an undefined statistic) -> None, so the file is strict JSON."""
    import math

    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
