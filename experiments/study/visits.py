"""Where a driver's own trials take the robot: the poses of `gen-data --pose visited`.

DAgger for the depth student: run the study's trial (`run_trial`, default `TrialConfig`)
in a training world with the student driving, keep the camera pose of every perception
tick that has glass within the costmap's marking range (all ticks when none has), and
draw the dataset's views from those. The frames are then rendered and labelled like any
gen-data frame, so the student is trained on the views its own driving leads to, the
approaches that end in a collision included.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from experiments.datagen.gen_data import VisitedPoses
from experiments.study.trace import near_glass
from experiments.study.trial import TrialConfig, run_trial, seed_trial


def visited_poses(driver: str, outcomes: Counter | None = None, cfg: TrialConfig | None = None) -> VisitedPoses:
    """poses(world name, world seed, n, rng) of the `student:<driver>` trial in that world;
    `outcomes` counts the trials' outcomes. ValueError when a trial errors (a broken driver)."""
    cfg = cfg or TrialConfig()
    max_range = cfg.nav.costmap.obstacle_max_range
    source = f"student:{driver}"

    def poses(name: str, world_seed: int, n: int, rng: np.random.Generator) -> list[np.ndarray]:
        base, trial = seed_trial(world_seed)
        ticks = []

        def on_frame(episode, depth) -> None:
            frame = episode.last_observation.frame
            ticks.append((frame.T_world_cam.copy(), bool(near_glass(frame, max_range).any())))

        record = run_trial(name, trial, source, cfg, base, on_frame=on_frame)
        if record.outcome == "error":
            raise ValueError(f"--driver {driver}: its trial in {name} (world {world_seed}) failed: "
                             f"{record.detail.strip().splitlines()[-1]}")
        if outcomes is not None:
            outcomes[record.outcome] += 1
        pool = [T for T, near in ticks if near] or [T for T, _ in ticks]
        picks = np.sort(rng.choice(len(pool), size=n, replace=len(pool) < n))
        return [pool[i] for i in picks]

    return poses
