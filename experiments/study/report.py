"""report.md and figures of a study, in the layout of the paper's Table tab:robot_success."""

from __future__ import annotations

from pathlib import Path

from experiments.io import atomic_write_bytes
from experiments.study.figures import bar_figure, map_figure
from experiments.study.trial import GAVE_UP

PAPER = {"sensor": ("RealSense D435 (paper, real robot)", [5, 15, 10], 10.0),
         "student": ("OptiGeo (paper, real robot)", [70, 85, 80], 78.3)}


def _short_commit(commit: str) -> str:
    return commit[:10] + ("+dirty" if commit.endswith("+dirty") else "")


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def write_report(out: Path, results: dict, rows: list[dict], cfg) -> None:
    scenes = list(cfg.scenes)
    figures = []
    for scene in scenes:
        name = f"map_{scene}.png"
        map_figure(out / name, scene, [r for r in rows if r["scene"] == scene])
        figures.append(name)
    bar_figure(out / "success.png", results, scenes)
    lines = ["# Closed-loop navigation study", "",
             f"{cfg.trials} trials per scene, world seeds shared by every source; sensor preset "
             f"`{cfg.trial.sensor}`, time limit {cfg.trial.time_limit:.0f} s, goal tolerance "
             f"{cfg.trial.nav.xy_goal_tolerance} m. Trials run at git "
             + ", ".join(f"`{_short_commit(g)}`" for g in results["trial_git"]) + ".", "",
             "## Success rate (as the paper's Table tab:robot_success)", "",
             "| Method | " + " | ".join(scenes) + " | Avg. | 95% CI (Wilson) | SPL |",
             "|---|" + "---|" * (len(scenes) + 3)]
    for source, s in results["sources"].items():
        cells = [_pct(s["per_scene"][sc]["success_rate"]) for sc in scenes]
        ci = s["ci95"]
        lines.append(f"| {source} | " + " | ".join(cells) + f" | {_pct(s['success_rate'])} | "
                     f"{_pct(ci[0])}-{_pct(ci[1])} | {s['spl']:.3f} |")
    if len(scenes) == 3:
        for key, (label, per, avg) in PAPER.items():
            lines.append(f"| *{label}* | " + " | ".join(f"{v}%" for v in per) + f" | {avg}% | | |")
    lines += ["", "## Outcomes", "", "| Method | success | collision | timeout | error | collisions by optical class |",
              "|---|---|---|---|---|---|"]
    for source, s in results["sources"].items():
        o = s["outcomes"]
        by = ", ".join(f"{k}: {v}" for k, v in sorted(s["collisions_by_class"].items())) or "-"
        gave_up = sum(r["source"] == source and r["outcome"] == "timeout" and r.get("detail") == GAVE_UP
                      for r in rows)
        timeout = f"{o['timeout']} ({gave_up} gave up)" if gave_up else str(o["timeout"])
        lines.append(f"| {source} | {o['success']} | {o['collision']} | {timeout} | {o['error']} | {by} |")
    lines += ["", "A timeout is a trial that did not reach the goal in the time limit; \"gave up\" counts "
              "those that ended earlier because the navigator exhausted its recoveries."]
    lines += ["", "## Figures", "", "![success](success.png)", ""]
    lines += [f"![{f}]({f})" for f in figures]
    errors = [r for r in rows if r["outcome"] == "error"]
    if errors:
        lines += ["", "## Errors", ""]
        for r in errors[:10]:
            lines += [f"### {r['scene']} trial {r['trial']} {r['source']}", "```", r["detail"].strip(), "```"]
    atomic_write_bytes(out / "report.md", ("\n".join(lines) + "\n").encode())
