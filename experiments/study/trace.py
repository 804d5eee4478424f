"""Trace one trial tick by tick, to see where a depth source loses the glass:
`python -m experiments.study.trace SCENE TRIAL SOURCE [--seed BASE]`.

One line per perception tick: the robot pose, how many glass pixels lie within the
costmap's marking range (first-surface depth < `obstacle_max_range`), the share of them
the source puts within 15% of the pane (`seen`, the rest read the room behind it or are
unknown), and how many of the glass cells of the world's footprint the navigator's global
costmap (the default `nav2` profile's) holds marked after the update. A pane marked from
far away and then cleared by frames that miss it shows as `seen` dropping and `marked`
falling to 0 before the collision. The trial is the study's (`run_trial` with the default
`TrialConfig`), so its outcome is the study's row.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from experiments.study.trial import TrialConfig, run_trial
from worlds.static_map import glass_map

SEEN_TOLERANCE = 0.15  # a glass pixel is seen when the source's depth is within this share of the pane's


def near_glass(frame, max_range: float) -> np.ndarray:
    """Pixels of `frame` (a sim Frame) on glass closer than `max_range` (the marking range)."""
    return frame.mask("transparent") & (frame.depth < max_range)


def trace(scene: str, trial: int, source: str, base_seed: int = 0, out=sys.stdout) -> str:
    """Run the study's trial (`run_trial`), print a line per perception tick to `out`;
    return its outcome ("success", "collision with GEOM", "gave_up", "timeout", "error: ...")."""
    cfg = TrialConfig()
    max_range = cfg.nav.costmap.obstacle_max_range
    glass = []  # the world's glass cells, taken from the first frame's episode

    def on_frame(ep, depth):
        if not glass:
            glass.append(glass_map(ep.world.model, ep.world.static_map).occupied)
            print(f"{scene} trial {trial} ({source}): {int(glass[0].sum())} glass cells", file=out)
        frame = ep.last_observation.frame
        near = near_glass(frame, max_range)
        seen = float("nan")
        if near.any():
            d, pane = depth[near], frame.depth[near]
            seen = float(np.mean((d > 0) & (np.abs(d - pane) <= SEEN_TOLERANCE * pane)))
        marked = int((ep.nav.costmap.obstacles.grid & glass[0]).sum())
        x, y, yaw = ep.pose
        print(f"t={ep.time:5.1f} pose=({x:.2f}, {y:.2f}, {math.degrees(yaw):6.1f} deg) "
              f"glass_px={int(near.sum()):6d} seen={seen:.2f} marked={marked}", file=out)

    record = run_trial(scene, trial, source, cfg, base_seed, on_frame=on_frame)
    if record.outcome == "collision":
        return f"collision with {record.collided_with}"
    return f"error: {record.detail}" if record.outcome == "error" else record.outcome


def main(argv: list[str]) -> int:
    usage = " ".join(__doc__.splitlines()[:2])
    base = 0
    try:
        if "--seed" in argv:
            i = argv.index("--seed")
            base, argv = int(argv[i + 1]), argv[:i] + argv[i + 2:]
        scene, trial, source = argv
        trial = int(trial)
    except (ValueError, IndexError):
        print(f"error: expected {usage}", file=sys.stderr)
        return 2
    outcome = trace(scene, trial, source, base)
    if outcome.startswith("error: "):  # a bad scene or source, or a broken source: its last line says which
        print(f"error: {outcome.strip().splitlines()[-1].removeprefix('error: ')}", file=sys.stderr)
        return 2
    print(outcome)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
