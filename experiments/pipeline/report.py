"""report.md (and tau.png) of a pipeline run: steps and wall times, label quality per tau,
the held-out evaluation, and the ablation tables beside the paper's direction of effect.

Every number is read from the steps' own outputs (`label_quality.json` of the rehab
steps, the `optigeo eval` JSONs); a missing output leaves its row out, so a report of
an unfinished run shows what is done.
"""

from __future__ import annotations

import json
from pathlib import Path

from experiments.pipeline.config import MAIN_STUDENT, PipelineConfig
from experiments.pipeline.steps import DATA_DIR, PARENT, Step, finetune_steps

TAU_PLOT = "tau.png"
# (eval key, column, format); MAE is reported in millimetres as the paper does
DEPTH_COLUMNS = (("abs_rel", "AbsRel", ".4f"), ("silog", "SiLog", ".2f"), ("rmse", "RMSE (m)", ".3f"),
                 ("mae", "MAE (mm)", ".1f"), ("delta_1.05", "d1.05", ".3f"), ("delta_1.10", "d1.10", ".3f"),
                 ("delta_1.25", "d1.25", ".3f"), ("boundary_f1_r1", "F1 r1", ".3f"))
REGIONS = ("all", "transparent")


def eval_names(evaluation: dict) -> list[str]:
    """The evaluated datasets: the held-out splits, then the external folders."""
    return [*evaluation["splits"], *evaluation.get("external", {})]


def _fmt(v, spec: str = ".4f") -> str:
    return "-" if v is None else format(v, spec)


def read_json(path: Path) -> dict | None:
    """A step output's JSON, or None while the step has not written it."""
    return json.loads(path.read_text()) if path.is_file() else None


def read_losses(path: Path) -> list[dict]:
    """A training run's losses.jsonl rows ([] before its first log line)."""
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.is_file() else []


def depth_cells(row: dict) -> list[str]:
    """The DEPTH_COLUMNS cells of one eval summary row (MAE in mm)."""
    return [_fmt(None if row.get(k) is None else row[k] * (1000 if k == "mae" else 1), f) for k, _, f in DEPTH_COLUMNS]


def student_evals(cfg: PipelineConfig, steps: dict[str, Step]) -> dict[str, dict[str, dict]]:
    """{student name: {split: eval summary}} for the pipeline's student and every ablation."""
    folders = {**({} if cfg.parent else {MAIN_STUDENT: steps["eval"].folder}),
               **{a.name: steps[f"eval-{a.name}"].folder for a in cfg.ablations}}
    out = {}
    for name, folder in folders.items():
        got = {s: read_json(folder / f"{s}__student.json") for s in eval_names(cfg.eval)}
        out[name] = {s: r["summary"] for s, r in got.items() if r is not None}
    return out


def _labels(cfg: PipelineConfig) -> dict[str, str]:
    if cfg.parent is not None:
        return {PARENT: f"the parent (`{cfg.parent['onnx']}`)"}
    tau = cfg.rehab.get("tau", 0.1)
    return {MAIN_STUDENT: f"+Trim+Refine (tau = {tau:g}), the pipeline's student",
            **{a.name: a.label for a in cfg.ablations}}


def _quality_rows(title: str, paths: dict[float, Path]) -> list[str]:
    lines = [f"### {title}", "", "| tau | label | region | coverage | AbsRel | d1.05 |", "|---:|---|---|---:|---:|---:|"]
    for tau, path in sorted(paths.items()):
        q = read_json(path)
        if q is None or q["quality"] is None:
            continue
        for label in ("sensor", "rehabilitated"):
            for region, row in q["quality"][label].items():
                lines.append(f"| {tau:g} | {label} | {region} | {_fmt(row['coverage'], '.3f')} "
                             f"| {_fmt(row['abs_rel'])} | {_fmt(row['delta_1.05'], '.3f')} |")
    return lines + [""]


def _rehab_steps(cfg: PipelineConfig, steps: dict[str, Step], prefix: str) -> dict[float, Path]:
    main = "rehab" if prefix == "rehab" else f"{prefix}-tau{cfg.taus()[0]:g}"
    names = {cfg.taus()[0]: main, **{t: f"{prefix}-tau{t:g}" for t in cfg.taus()[1:]}}
    return {t: steps[n].folder / DATA_DIR / "label_quality.json" for t, n in names.items() if n in steps}


def _value(evals: dict, name: str, split: str, region: str, key: str):
    return evals.get(name, {}).get(split, {}).get(region, {}).get(key)


def _check(rows: list[str], evals: dict, split: str, check: str, labels: dict[str, str]) -> str:
    """One sentence on the transparent AbsRel of `rows` against the table's expected effect."""
    vals = {r: _value(evals, r, split, "transparent", "abs_rel") for r in rows}
    if any(v is None for v in vals.values()):
        return "not all rows evaluated yet"
    text = ", ".join(f"{labels[r].split(' (')[0]} {v:.4f}" for r, v in vals.items())
    if check == "none":
        return f"transparent AbsRel {text}"
    if check == "ordered":
        ok = all(vals[a] >= vals[b] for a, b in zip(rows, rows[1:]))
        return f"transparent AbsRel {text}: the expected order {'holds' if ok else 'does NOT hold'}"
    best = min(vals, key=vals.get)
    want = check.split(":", 1)[1]
    return f"transparent AbsRel {text}: best is {labels[best].split(' (')[0]} " \
           f"({'as expected' if best == want else 'expected ' + labels[want].split(' (')[0]})"


def ablation_tables(cfg: PipelineConfig, evals: dict, tables: list[dict]) -> list[str]:
    labels = _labels(cfg)
    lines = []
    for t in tables:
        rows = [r for r in t["rows"] if r in labels]
        lines += [f"### {t['title']}", "", f"Paper: {t['paper']}", ""]
        for split in eval_names(cfg.eval):
            lines += [f"**{split}** — {_check(rows, evals, split, t['check'], labels)}", "",
                      "| student | region | " + " | ".join(c for _, c, _ in DEPTH_COLUMNS) + " |",
                      "|---|---|" + "---:|" * len(DEPTH_COLUMNS)]
            for r in rows:
                for region in REGIONS:
                    row = evals.get(r, {}).get(split, {}).get(region)
                    if row is None:
                        continue
                    lines.append(f"| {labels[r]} | {region} | " + " | ".join(depth_cells(row)) + " |")
            lines.append("")
    return lines


def tau_plot(cfg: PipelineConfig, evals: dict, quality: dict[float, Path], path: Path) -> bool:
    """Transparent AbsRel against tau: each split's student, and the held-out rehabilitated label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if cfg.student is None:
        return False
    tau_of = {MAIN_STUDENT: cfg.taus()[0]}
    tau_of.update({a.name: a.tau for a in cfg.ablations if a.tau is not None and a.student.data == cfg.student.data})
    if len(tau_of) < 2:
        return False
    series = {}
    for split in cfg.eval["splits"]:
        pts = sorted((t, _value(evals, n, split, "transparent", "abs_rel")) for n, t in tau_of.items())
        series[f"student, {split}"] = [(t, v) for t, v in pts if v is not None]
    q = sorted((t, (read_json(p) or {}).get("quality")) for t, p in quality.items())
    labels = [(t, v["rehabilitated"]["transparent"]["abs_rel"]) for t, v in q if v]
    if not labels and not any(len(pts) >= 2 for pts in series.values()):
        return False  # nothing to draw against tau yet
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for name, pts in series.items():
        if pts:
            ax.plot(*zip(*pts), marker="o", label=name)
    if labels:
        ax.plot(*zip(*labels), marker="s", linestyle="--", color="k", label="rehabilitated label (held-out glass)")
    ax.set_xlabel("trimming ratio tau")
    ax.set_ylabel("AbsRel on transparent pixels")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def report(result: dict, steps: dict[str, Step], cfg: PipelineConfig, out: Path) -> str:
    finished = [r for r in result["steps"] if r["status"] != "not run"]
    total = sum(r["wall_s"] for r in finished)
    steps_wall = f"{total:,.1f} s ({total / 3600:.1f} h) of step wall time"
    run = (f"{'in progress: ' if result.get('partial') else ''}{len(finished)} of {len(result['steps'])} steps "
           f"done, {steps_wall}" + ("; `--report`, nothing ran" if result.get("progress") else
                                   f"; this run {result['wall_s']} s"))
    lines = [f"# Pipeline `{result['name']}`", "", f"Commit `{result['git']}`; {run}.", "",
             "Wall (s) is a step's last run: a step resumed after an interruption counts only the part after it.",
             "", "| step | status | wall (s) | key |", "|---|---|---:|---|"]
    lines += [f"| {r['name']} | {r['status']} | {r['wall_s']} | `{r['key'][:12]}` |" for r in result["steps"]]
    lines.append("")
    if cfg.rehab is not None:
        lines += ["## Label quality against the clean truth (no alignment, pooled over pixels)", ""]
        lines += _quality_rows("Rehabilitated training labels (the real frames)", _rehab_steps(cfg, steps, "rehab"))
    quality = _rehab_steps(cfg, steps, "quality") if cfg.label_quality else {}
    if quality:
        lines += _quality_rows(f"Held-out glass scenes ({cfg.label_quality}), rehabilitated only to be scored",
                               quality)
    if "eval" in steps:
        lines += _eval_table(steps["eval"], "Held-out evaluation (`optigeo eval`)")
        lines += _against_sensor(steps["eval"])
    tuned = [s.name for s in finetune_steps(steps)]
    for i, name in enumerate(tuned):
        shipped = " (the model the card describes and --ship copies)" if i == len(tuned) - 1 else ""
        lines += _eval_table(steps[f"eval-{name}"], f"The fine-tuned student, stage {i + 1} (`{name}`){shipped}")
    if "nav-check" in steps:
        lines += nav_table(steps["nav-check"], {"sensor": "raw sensor depth",
                                                **{n: f"the fine-tuned student, stage {i + 1}"
                                                   for i, n in enumerate(tuned)}, **_labels(cfg)})
    evals = student_evals(cfg, steps)
    if cfg.report:
        lines += ["## Ablations (scale-shift aligned, transparent AbsRel decides the check)", ""]
        lines += ablation_tables(cfg, evals, cfg.report)
    if tau_plot(cfg, evals, quality, out / TAU_PLOT):
        lines += [f"![transparent AbsRel against tau]({TAU_PLOT})", ""]
    return "\n".join(lines) + "\n"


def _against_sensor(ev: Step) -> list[str]:
    """Per split: does the student beat the raw sensor depth on transparent pixels?"""
    def transparent(split: str, model: str):
        res = read_json(ev.folder / f"{split}__{model}.json")
        return ((res or {}).get("summary", {}).get("transparent") or {}).get("abs_rel")

    lines = []
    for split in eval_names(ev.params):
        student, sensor = transparent(split, "student"), transparent(split, "sensor")
        if student is not None and sensor:
            verdict = "beats the sensor" if student < sensor else "does NOT beat the sensor"
            lines.append(f"- **{split}**: transparent AbsRel student {student:.4f}, raw sensor {sensor:.4f} "
                         f"({student / sensor:.2f}x): the student {verdict}")
    return ["### The student against the raw sensor depth", "", *lines, ""] if lines else []


def nav_table(nav: Step, labels: dict[str, str]) -> list[str]:
    """The nav-check rates of every model checked so far."""
    lines = [f"## Navigation check on `{nav.params['data']}` (`optigeo nav-check`: the costmap's marking rule, "
             "open loop)", "",
             "phantom: floor pixels whose point would mark an obstacle; recall: obstacle pixels marked within "
             "0.2 m of the truth. The sensor marks no floor; a student must not either before it can drive.", "",
             "| model | phantom | recall | glass recall |", "|---|---:|---:|---:|"]
    for name in nav.params["models"]:
        got = read_json(nav.folder / f"{name}.json")
        if got is not None:
            s = got["summary"]
            lines.append(f"| {labels.get(name, name)} | {_fmt(s['phantom'])} | {_fmt(s['recall'])} "
                         f"| {_fmt(s['glass_recall'])} |")
    return lines + [""]


def _eval_table(ev: Step, title: str) -> list[str]:
    lines = [f"## {title}", "",
             "| split | model | region | frames | coverage | AbsRel | d1.05 | d1.25 | F1 r1 |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    notes: list[str] = []
    for s in eval_names(ev.params):
        for m in ev.params["models"]:
            res = read_json(ev.folder / f"{s}__{m}.json")
            if res is None:
                continue
            errors = [f["error"] for f in res["frames"].values() if "error" in f]
            if errors:
                notes.append(f"{s} / {m}: {len(errors)} of {len(res['frames'])} frames not scored ({errors[0]})")
            for region, row in res["summary"].items():
                lines.append(f"| {s} | {m} | {region} | {row.get('frames', 0)} | {_fmt(row.get('coverage'), '.3f')} "
                             f"| {_fmt(row.get('abs_rel'))} | {_fmt(row.get('delta_1.05'), '.3f')} "
                             f"| {_fmt(row.get('delta_1.25'), '.3f')} | {_fmt(row.get('boundary_f1_r1'), '.3f')} |")
    return lines + [""] + [f"- {n}" for n in notes] + [""]
