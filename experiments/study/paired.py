"""Two depth sources on the same worlds, world by world:
`python -m experiments.study.paired TRIALS.jsonl[,MORE.jsonl] SOURCE_A SOURCE_B`.

Every source of a study meets the same seeded worlds, so two sources compare pairwise:
per scene, the worlds both succeed on, only A, only B, neither; and the exact McNemar
p-value of the split of the discordant worlds (`stats.mcnemar_exact`). Two rates whose
intervals overlap may still differ on the same worlds, and two rates 4 points apart may
be a 7-3 split of 10 worlds (p = 0.34): this says which. Errored trials, and worlds one of
the two did not run, are left out and counted. Several trials files (comma-separated) are
read as one: two studies on the same worlds (`--seed`, `--trials`) pair up.
"""

from __future__ import annotations

import sys

from experiments.study.compare import _rows
from experiments.study.stats import mcnemar_exact


def paired(path: str, a: str, b: str) -> dict[str, dict]:
    """{scene (and "all"): {"both", "only_a", "only_b", "neither", "unpaired", "p"}}.
    ValueError naming a source the file does not hold."""
    rows = {key: row for p in path.split(",") for key, row in _rows(p).items()}
    held = sorted({source for _, _, source in rows})
    for source in (a, b):
        if source not in held:
            raise ValueError(f"{path}: no trials of source {source!r}; it holds {held}")
    worlds = sorted({(scene, trial) for scene, trial, _ in rows})
    out = {key: {"both": 0, "only_a": 0, "only_b": 0, "neither": 0, "unpaired": 0}
           for key in [*sorted({scene for scene, _ in worlds}), "all"]}
    for scene, trial in worlds:
        for key in (scene, "all"):
            c = out[key]
            ra, rb = rows.get((scene, trial, a)), rows.get((scene, trial, b))
            if ra is None or rb is None or "error" in (ra["outcome"], rb["outcome"]):
                c["unpaired"] += 1
                continue
            if ra["seed"] != rb["seed"]:
                raise ValueError(f"{scene} trial {trial}: {a} ran world {ra['seed']}, {b} world {rb['seed']}; "
                                 "pair studies of the same --seed")
            sa, sb = ra["outcome"] == "success", rb["outcome"] == "success"
            c["both" if sa and sb else "only_a" if sa else "only_b" if sb else "neither"] += 1
    for c in out.values():
        c["p"] = mcnemar_exact(c["only_a"], c["only_b"])
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(f"error: expected {' '.join(__doc__.splitlines()[:2])}", file=sys.stderr)
        return 2
    try:
        table = paired(*argv)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"A = {argv[1]}\nB = {argv[2]}")
    heads = ("both", "only A", "only B", "neither", "unpaired", "McNemar p")
    print(f"{'scene':18s} " + " ".join(f"{h:>{max(5, len(h) + 1)}s}" for h in heads))
    for scene, c in table.items():
        print(f"{scene:18s} {c['both']:5d} {c['only_a']:7d} {c['only_b']:7d} {c['neither']:8d} {c['unpaired']:9d} "
              f"{c['p']:10.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
