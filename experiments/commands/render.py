"""optigeo render: one frame of a world in the frame format, plus preview.png."""

from __future__ import annotations

HELP = "render one frame of a world (RGB, depth, masks, sensor depth) to a frame folder"


def add_arguments(parser) -> None:
    parser.add_argument("--world", required=True, help="world name (see `optigeo worlds`)")
    parser.add_argument("--seed", type=int, default=0, help="world and sensor seed")
    parser.add_argument("--out", required=True, help="frame folder to write (new or empty; an earlier render's "
                                                     "with --force)")
    parser.add_argument("--force", action="store_true", help="replace an earlier `optigeo render` frame at --out")
    parser.add_argument("--sensor", default="d435", help="sensor preset (d435, d455, tof, ideal; d435-pbr, d455-pbr re-render with Mitsuba) or 'none'")
    parser.add_argument("--size", default="424x240", help="WIDTHxHEIGHT (default 424x240, max 1280x720)")
    parser.add_argument("--view", type=int, default=0, help="index into the world's views")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a sensor parameter, e.g. --set subpixel_std=0.1 (repeatable)")
    parser.add_argument("--renderer", default="mujoco", choices=["mujoco", "mitsuba"],
                        help="rendering backend: mujoco (raster) or mitsuba (path tracer, pip install -e '.[pbr]')")
    parser.add_argument("--spp", type=int, default=None,
                        help="mitsuba samples per pixel, 1..4096 (default 64); mitsuba only")


def run(args) -> int:
    from experiments.commands.args import parse_sensor_overrides
    from experiments.datagen.render_frame import render_world_frame
    from sim.camera import parse_size

    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    sensor = None if args.sensor.lower() == "none" else args.sensor
    overrides = parse_sensor_overrides(args.set)
    if overrides and sensor is None:
        raise ValueError("--set needs a sensor preset")
    out = render_world_frame(args.world, args.seed, args.out, sensor=sensor, size=parse_size(args.size),
                             view=args.view, sensor_overrides=overrides, renderer=args.renderer, spp=args.spp,
                             force=args.force)
    print(f"wrote {out} (preview: {out / 'preview.png'})")
    return 0
