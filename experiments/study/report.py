"""report.md and figures of a study, in the layout of the paper's Table tab:robot_success."""

from __future__ import annotations

from pathlib import Path

from experiments.study.figures import bar_figure, map_figure
from optigeo.atomic import atomic_write_bytes

# The paper's Table tab:robot_success (Scenes 1-3 = the three study scenes), per scene
# in percent, and its average over the three.
PAPER_SCENES = ("glass_door", "glass_partition", "glass_obstacles")
PAPER = {"sensor": ("RealSense D435 (paper, real robot)", dict(zip(PAPER_SCENES, (5, 15, 10))), 10.0),
         "student": ("OptiGeo (paper, real robot)", dict(zip(PAPER_SCENES, (70, 85, 80))), 78.3)}


def paper_rows(scenes: list[str]) -> list[str]:
    """Table rows of the paper's numbers: a cell only under the paper's own scenes, the
    average only when the study ran exactly those three; none when it ran none of them."""
    if not set(scenes) & set(PAPER_SCENES):
        return []
    rows = []
    for label, per, avg in PAPER.values():
        cells = [f"{per[sc]}%" if sc in per else "" for sc in scenes]
        mean = f"{avg}%" if set(scenes) == set(PAPER_SCENES) else ""
        rows.append(f"| *{label}* | " + " | ".join(cells) + f" | {mean} | | |")
    return rows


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
    trial = cfg.trial
    stack = f"navigation profile `{trial.nav_profile}`" + (
        " with " + ", ".join(f"`{k}={v}`" for k, v in trial.nav_overrides) if trial.nav_overrides else "")
    if trial.controller:
        stack += f", controller `{trial.controller}`"
    lines = ["# Closed-loop navigation study", ""]
    errors = [r for r in rows if r["outcome"] == "error"]
    if errors:
        lines += [f"**Incomplete: {len(errors)} of {len(rows)} trials errored** (see Errors below); they are "
                  "left out of every rate and interval. `optigeo study --resume` retries them.", ""]
    lines += [f"> {w}" for w in results.get("warnings", [])] + ([""] if results.get("warnings") else [])
    lines += [f"{cfg.trials} trials per scene, world seeds shared by every source; sensor preset "
              f"`{trial.sensor}`, time limit {trial.time_limit:.0f} s, goal tolerance "
              f"{trial.nav.xy_goal_tolerance} m, {stack}. Trials run at git "
              + ", ".join(f"`{_short_commit(g)}`" for g in results["trial_git"]) + ".", "",
              "## Success rate (as the paper's Table tab:robot_success)", "",
              "| Method | " + " | ".join(scenes) + " | Avg. | 95% CI (Wilson) | SPL |",
              "|---|" + "---|" * (len(scenes) + 3)]
    for source, s in results["sources"].items():
        cells = [_pct(s["per_scene"][sc]["success_rate"]) for sc in scenes]
        ci = "-" if s["ci95"] is None else f"{_pct(s['ci95'][0])}-{_pct(s['ci95'][1])}"
        spl = "-" if s["spl"] is None else f"{s['spl']:.3f}"
        lines.append(f"| {source} | " + " | ".join(cells) + f" | {_pct(s['success_rate'])} | {ci} | {spl} |")
    lines += paper_rows(scenes)
    lines += ["", "## Outcomes", "",
              "| Method | success | collision | timeout | gave up | error | collisions by optical class |",
              "|---|---|---|---|---|---|---|"]
    for source, s in results["sources"].items():
        o = s["outcomes"]
        by = ", ".join(f"{k}: {v}" for k, v in sorted(s["collisions_by_class"].items())) or "-"
        lines.append(f"| {source} | {o['success']} | {o['collision']} | {o['timeout']} | {o['gave_up']} | "
                     f"{o['error']} | {by} |")
    lines += ["", "A timeout is a trial that did not reach the goal in the time limit; \"gave up\" one where "
              "the navigator exhausted its recoveries first; \"error\" one that did not run to an outcome "
              "(a broken depth source, the wall-clock limit, a crash): not counted in the rates."]
    lines += ["", "## Figures", "", "![success](success.png)", ""]
    lines += [f"![{f}]({f})" for f in figures]
    if errors:
        lines += ["", "## Errors", ""]
        for r in errors[:10]:
            lines += [f"### {r['scene']} trial {r['trial']} {r['source']}", "```", r["detail"].strip(), "```"]
    atomic_write_bytes(out / "report.md", ("\n".join(lines) + "\n").encode())
