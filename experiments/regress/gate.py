"""The regression gate: a run of a suite against its baseline.

Two rules; the run fails when either finds something.

1. Per trial (exact). Every trial is deterministic: its world, sensor noise and
   depth source are seeded from (base seed, trial), so the same code gives the
   same outcome bit for bit. A trial whose outcome differs from the baseline's
   (success -> collision, collision -> gave_up, and improvements too) fails,
   named by scene, trial, seed and source. An errored trial (the code or the
   machine failed, not the robot) always fails, and a baseline holds none.
2. Per source (statistical tolerance). With k successes in n trials (errored ones
   left out), the run fails when its rate is below the baseline's rate p0 and p0
   lies above the upper bound of the run's Wilson 95% interval:
   `k / n < p0 and wilson_interval(k, n)[1] < p0`. That is a one-sided binomial
   test at about the 2.5% level of "the new code succeeds as often as the old",
   taking the baseline's rate as the reference. It is honest but weak on a small
   suite: with n = 3 (the ci suite) it catches 100% -> 67% and 67% -> 0%, not
   67% -> 33% or 33% -> 0%. On the deterministic suite rule 1 catches every lost
   success anyway; rule 2 says whether a changed or replaced source (`LABEL=SPEC`)
   is worse overall, not only different, and gains power with more trials.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

from experiments.study.stats import wilson_interval

Kind = Literal["trial", "error", "rate"]


class Finding(NamedTuple):
    """One reason the gate fails. key: (scene, trial, source label) for trial findings, else None."""

    kind: Kind
    source: str
    message: str
    key: tuple[str, int, str] | None = None


def trial_key(row: dict) -> tuple[str, int, str]:
    return row["scene"], row["trial"], row["source"]


def describe(row: dict) -> str:
    """'collision (with glass_pane_0, transparent)', 'success', ..."""
    if row["outcome"] == "collision" and row.get("collided_with"):
        return f"collision (with {row['collided_with']}, {row.get('collided_class')})"
    return row["outcome"]


def name_trial(row: dict) -> str:
    return f"{row['scene']} trial {row['trial']} (seed {row['seed']}), source {row['source']}"


def counts(rows: list[dict], source: str) -> tuple[int, int]:
    """(successes, trials that ran to an outcome) of `source`."""
    ran = [r for r in rows if r["source"] == source and r["outcome"] != "error"]
    return sum(r["outcome"] == "success" for r in ran), len(ran)


def rate_check(k0: int, n0: int, k: int, n: int) -> str | None:
    """Why k/n is below the baseline's k0/n0 beyond the tolerance (rule 2), or None."""
    if n == 0:
        return "no trial ran to an outcome"
    p0 = k0 / n0
    lo, hi = wilson_interval(k, n)
    if k / n < p0 and hi < p0:
        return (f"success {k}/{n} = {100 * k / n:.1f}% (95% CI {100 * lo:.1f}-{100 * hi:.1f}%) is below the "
                f"baseline's {k0}/{n0} = {100 * p0:.1f}% beyond the tolerance (the baseline's rate is above "
                "the run's Wilson upper bound)")
    return None


def error_finding(row: dict) -> Finding:
    """An errored trial, with the last line of its detail (the exception)."""
    detail = (row.get("detail") or "").strip().splitlines()
    return Finding("error", row["source"], f"{name_trial(row)}: the trial errored: "
                                           f"{detail[-1] if detail else 'no detail'}", trial_key(row))


def compare(baseline: dict, rows: list[dict], sources: list[str]) -> list[Finding]:
    """Findings of a run's trial rows (labelled by source) against `baseline` for `sources`.

    Raises ValueError when the run lacks a baseline trial of those sources or has one
    the baseline does not (the suite itself changed: make a new baseline).
    """
    base = {trial_key(r): r for r in baseline["trials"] if r["source"] in sources}
    now = {trial_key(r): r for r in rows if r["source"] in sources}
    if set(base) != set(now):
        missing, extra = sorted(set(base) - set(now)), sorted(set(now) - set(base))
        raise ValueError(f"the run's trials are not the baseline's (missing {missing[:3]}, new {extra[:3]}); "
                         "the suite changed: rerun with --update-baseline")
    findings = []
    for key in sorted(base):
        old, new = base[key], now[key]
        if new["outcome"] == "error":
            findings.append(error_finding(new))
        elif new["outcome"] != old["outcome"]:
            verdict = "better than the baseline, update it if intended" if new["outcome"] == "success" else \
                "regressed" if old["outcome"] == "success" else "changed"
            findings.append(Finding("trial", key[2], f"{name_trial(new)}: outcome {describe(old)} -> "
                                                     f"{describe(new)} ({verdict})", key))
    for source in sources:
        k0, n0 = counts(baseline["trials"], source)
        why = rate_check(k0, n0, *counts(rows, source))
        if why:
            findings.append(Finding("rate", source, f"source {source}: {why}"))
    return findings
