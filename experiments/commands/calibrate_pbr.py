"""`optigeo calibrate-pbr --sweep glass_scatter=0,0.01,0.02,0.05`: the physically based
sensor on the tabletop glassware worlds for each value of one of its fields, against
the real ClearGrasp D435 frames (the same statistics as `calibrate-real`), and the
value whose statistics come nearest the real frames' means. The preset is not changed;
the table is printed and written to --out/calibrate_pbr.json."""

from __future__ import annotations

import argparse
import time

COMMAND = "calibrate-pbr"
HELP = "sweep one field of the physically based sensor against the real D435 tabletop frames"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="d435-pbr", help="physically based preset (default d435-pbr)")
    parser.add_argument("--sweep", required=True, metavar="FIELD=V1,V2,...",
                        help="the field and its values, e.g. glass_scatter=0,0.01,0.02,0.05")
    parser.add_argument("--seeds", type=int, default=3, help="tabletop worlds, seeds seed..seed+N-1 (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="first world seed (default 0)")
    parser.add_argument("--real-dir", default=None, help="ClearGrasp real D435 folder (default: data/cleargrasp-real-d435 in this repository)")
    parser.add_argument("--out", default="runs/calibrate_pbr", help="output folder (default runs/calibrate_pbr)")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier run of this command in --out")


def parse_sweep(text: str) -> tuple[str, list[float]]:
    """'field=0,0.01' -> ('field', [0.0, 0.01]); ValueError naming a malformed sweep."""
    field, sep, values = text.partition("=")
    try:
        numbers = [float(v) for v in values.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"--sweep {text!r}: values must be numbers, e.g. glass_scatter=0,0.01") from None
    if not sep or not field or not numbers:
        raise ValueError(f"--sweep {text!r} is not FIELD=V1,V2,...")
    return field.strip(), numbers


def _check(args: argparse.Namespace):
    """Validate everything before any rendering; returns (field, configs per value, seeds)."""
    from experiments.commands.args import SENSOR_IDENTITY_FIELDS, pbr_preset_name, seed_list
    from experiments.io import claim_output_dir
    from sim.sensors.active_stereo_config import pbr_config

    args.out = claim_output_dir(args.out, COMMAND, force=args.force)
    seeds = seed_list(args)
    pbr_preset_name(args.preset, "--preset")
    field, values = parse_sweep(args.sweep)
    if field in SENSOR_IDENTITY_FIELDS:
        raise ValueError(f"--sweep {field}=...: {field!r} names the sensor; sweep one of its parameters")
    return field, [pbr_config(args.preset, **{field: v}) for v in values], seeds


def run(args: argparse.Namespace) -> int:

    from experiments.calibration.fit import TABLETOP, loss, mean_stats, real_ranges, render_groups
    from experiments.calibration.real import REAL_DIR, SENSOR_STATS, SIM_RANGE, real_stats
    from experiments.io import create_output_dir
    from optigeo.atomic import atomic_write_json

    field, configs, seeds = _check(args)
    real = real_stats(args.real_dir or REAL_DIR)
    ranges = real_ranges(real)
    real_mean = {s: sum(f[s] for f in real.values()) / len(real) for s in SENSOR_STATS}
    t0 = time.perf_counter()
    rows = []
    for cfg in configs:
        frames, depths = render_groups([TABLETOP], seeds, cfg, (424, 240))[TABLETOP]
        stats = mean_stats(frames, depths, SIM_RANGE)
        rows.append({"value": getattr(cfg, field), "stats": stats, "loss": loss([stats], [real_mean]),
                     "frames": len(frames)})
    seconds = time.perf_counter() - t0
    best = min(rows, key=lambda r: r["loss"])

    print(f"calibrate-pbr: {args.preset} on {TABLETOP} seeds {seeds[0]}-{seeds[-1]} ({rows[0]['frames']} views, "
          f"424x240, truth {SIM_RANGE[0]}-{SIM_RANGE[1]} m) for {field} in {[r['value'] for r in rows]}; "
          f"real = the {len(real)} ClearGrasp D435 frames; {seconds:.0f} s")
    print(f"  {'statistic':<18}" + "".join(f"{field[:12] + '=' + format(r['value'], 'g'):>20}" for r in rows)
          + f"{'real mean':>11}{'real min-max':>18}")
    for stat in SENSOR_STATS:
        def fmt(v: float) -> str:
            return f"{v:.1f}" if stat == "median_error_mm" else (
                f"{100 * v:.2f}%" if stat == "opaque_absrel" else f"{100 * v:.1f}%")
        lo, hi = ranges[stat]
        print(f"  {stat:<18}" + "".join(f"{fmt(r['stats'][stat]):>20}" for r in rows)
              + f"{fmt(real_mean[stat]):>11}{fmt(lo) + ' - ' + fmt(hi):>18}")
    print(f"  {'loss vs real mean':<18}" + "".join(f"{r['loss']:>20.2f}" for r in rows))
    print(f"nearest the real frames: {field}={best['value']:g}. The {args.preset} preset is unchanged.")
    out = create_output_dir(args.out, COMMAND)
    atomic_write_json(out / "calibrate_pbr.json", {
        "preset": args.preset, "field": field, "seeds": seeds, "rows": rows, "best": best["value"],
        "real_mean": real_mean, "real_range": {k: list(v) for k, v in ranges.items()}, "seconds": seconds})
    print(f"wrote {out / 'calibrate_pbr.json'}")
    return 0
