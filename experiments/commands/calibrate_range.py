"""`optigeo calibrate-range --preset d435 --against d435-pbr [--set FIELD=VALUE ...]`:
glass returns by range on the robot's approach to each study scene's first glass
obstacle, for the physically based sensor, the parametric preset and, with --set,
the preset with those fields changed (e.g. an edge fading). Nothing is fitted and
the preset is not changed; the table is printed and written to
--out/calibrate_range.json."""

from __future__ import annotations

import argparse
import time

COMMAND = "calibrate-range"
HELP = "glass returns by range on the study scenes: parametric sensor vs the physically based one"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="d435", help="parametric preset (default d435)")
    parser.add_argument("--against", default="d435-pbr", help="physically based preset (default d435-pbr)")
    parser.add_argument("--scenes", default="glass_door,glass_partition,glass_obstacles",
                        help="comma-separated study scenes (default glass_door,glass_partition,glass_obstacles)")
    parser.add_argument("--seeds", type=int, default=6, help="worlds per scene, seeds seed..seed+N-1 (default 6)")
    parser.add_argument("--seed", type=int, default=0, help="first world seed (default 0)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="also show the preset with this field changed (repeatable), e.g. "
                             "--set glass_edge_range=1.3 --set glass_edge_falloff=2")
    parser.add_argument("--against-set", action="append", default=[], metavar="FIELD=VALUE",
                        help="change a field of the physically based preset (repeatable), e.g. "
                             "--against-set glass_scatter=0.05")
    parser.add_argument("--out", default="runs/calibrate_range", help="output folder (default runs/calibrate_range)")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier run of this command in --out")


def _check(args: argparse.Namespace):
    """Validate everything before any rendering; returns (preset cfg, changed cfg or None, pbr cfg,
    scenes, seeds)."""
    from experiments.commands.args import parse_sensor_overrides, pbr_preset_name, scene_list, seed_list
    from experiments.io import claim_output_dir
    from sim.sensors import sensor_config
    from sim.sensors.active_stereo_config import pbr_config
    from worlds import STUDY_WORLDS

    args.out = claim_output_dir(args.out, COMMAND, force=args.force)
    seeds = seed_list(args)
    base = sensor_config(args.preset)
    overrides = parse_sensor_overrides(args.set)
    changed = base.replaced(**overrides) if overrides else None
    pbr = pbr_config(pbr_preset_name(args.against, "--against"),
                     **parse_sensor_overrides(args.against_set, "--against-set"))
    return base, changed, pbr, scene_list(args.scenes, STUDY_WORLDS, "{s} is not a study scene"), seeds


def run(args: argparse.Namespace) -> int:

    from experiments.calibration.edge_range import DEPTH_BINS, format_table, parametric_depths, render_views, return_table
    from experiments.io import create_output_dir
    from optigeo.atomic import atomic_write_json
    from sim.camera import CameraSpec

    base, changed, pbr_cfg, scenes, seeds = _check(args)
    t0 = time.perf_counter()
    views = render_views(scenes, seeds, pbr_cfg, CameraSpec())
    pbr_name = " ".join([args.against] + args.against_set)
    sensors = {pbr_name: (pbr_cfg, [v.pbr_depth for v in views]), args.preset: (base, None)}
    if changed is not None:
        sensors[" ".join(args.set)] = (changed, None)
    tables = {name: return_table(views, depths if depths is not None else parametric_depths(cfg, views))
              for name, (cfg, depths) in sensors.items()}
    seconds = time.perf_counter() - t0

    print(f"calibrate-range: {', '.join(tables)} on {', '.join(scenes)}, seeds {seeds[0]}-{seeds[-1]}, "
          f"{len(views)} approach views at 424x240, {seconds:.0f} s")
    print(format_table(tables, scenes))

    def rows(table):
        return [{"scene": k[0], "depth": [DEPTH_BINS[k[1]], DEPTH_BINS[k[1] + 1]], "group": k[2], "measure": k[3],
                 "percent": v[0], "pixels": v[1]} for k, v in sorted(table.items())]

    out = create_output_dir(args.out, COMMAND)
    atomic_write_json(out / "calibrate_range.json", {
        "scenes": scenes, "seeds": seeds, "views": len(views), "seconds": seconds,
        "sensors": {name: {"config": cfg.to_dict(), "table": rows(tables[name])}
                    for name, (cfg, _) in sensors.items()}})
    print(f"wrote {out / 'calibrate_range.json'}")
    return 0
