"""Success statistics: Wilson intervals and SPL summaries.

An errored trial (the source, the code or the machine failed, not the robot) is
not a failure of the robot: rates, intervals and SPL count only the trials that
ran to an outcome (`trials`); `errors` and `outcomes["error"]` say how many are
missing, and a study with errors says so in its summary.
"""

from __future__ import annotations

import math

from experiments.study.trial import OUTCOMES


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (n > 0)."""
    if n <= 0:
        raise ValueError(f"wilson_interval needs n > 0, got {n}")
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: the chance, if two sources were equally good on the
    same worlds, of a split of the discordant worlds (one succeeds, the other not) at least
    this uneven. Binomial(only_a + only_b, 1/2), both tails; 1.0 with no discordant world."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"mcnemar_exact needs counts >= 0, got {only_a}, {only_b}")
    n, k = only_a + only_b, min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def summarise(trials: list[dict], sources: list[str], scenes: list[str]) -> dict:
    """The `sources` block of results.json (docs/results-format.md)."""
    out = {}
    for source in sources:
        every = [t for t in trials if t["source"] == source]
        outcomes = {o: sum(t["outcome"] == o for t in every) for o in OUTCOMES}
        rows = [t for t in every if t["outcome"] != "error"]
        n = len(rows)
        k = sum(t["outcome"] == "success" for t in rows)
        by_class: dict[str, int] = {}
        for t in rows:
            if t["outcome"] == "collision":
                by_class[t["collided_class"]] = by_class.get(t["collided_class"], 0) + 1
        per_scene = {}
        for scene in scenes:
            s_rows = [t for t in rows if t["scene"] == scene]
            s_k = sum(t["outcome"] == "success" for t in s_rows)
            per_scene[scene] = {"trials": len(s_rows), "success": s_k,
                                "success_rate": s_k / len(s_rows) if s_rows else None}
        out[source] = {
            "trials": n, "success": k, "success_rate": k / n if n else None,
            "ci95": list(wilson_interval(k, n)) if n else None,
            "spl": sum(t["spl"] for t in rows) / n if n else None,
            "per_scene": per_scene, "outcomes": outcomes, "collisions_by_class": by_class,
            "errors": outcomes["error"],
        }
    return out
