"""The student's model card, written from a finished pipeline run, and shipping it.

`card.json` (machine-readable) and `MODEL_CARD.md` go beside the exported ONNX in the
export step's folder. Everything in them is read from the run: the config and commit,
the datasets' frame counts and seeds, the training steps' wall times and final losses,
and the eval JSONs of every held-out split and external set. `card["check"]` names one
small split whose exact `gen-data` arguments and metrics a test regenerates and
compares against the shipped file (tests/test_shipped_student.py).

`optigeo pipeline --config C --ship DIR` copies the ONNX and both card files into DIR
(`optigeo-student.onnx`, `optigeo-student.card.json`, `README.md`).
"""

from __future__ import annotations

import json
from pathlib import Path

from experiments.pipeline.config import PARENT_FIELDS, PipelineConfig, flag_args
from experiments.pipeline.report import DEPTH_COLUMNS, depth_cells, eval_names, read_json, read_losses
from experiments.pipeline.steps import DATA_DIR, PARENT, RUN_DIR, Step, finetune_steps, shipped
from optigeo.atomic import atomic_write_bytes, atomic_write_json, file_sha256

CARD_JSON, CARD_MD, ONNX = "card.json", "MODEL_CARD.md", "student.onnx"
SHIPPED = {ONNX: "optigeo-student.onnx", CARD_JSON: "optigeo-student.card.json", CARD_MD: "README.md"}
CARD_MODELS = ("student", "student-metric", "sensor")


def _training(step: Step, record: dict | None) -> dict:
    rows = read_losses(step.folder / RUN_DIR / "losses.jsonl")
    tail = rows[-10:]
    return {"config": step.train, "wall_s": None if record is None else record["wall_s"],
            "steps": rows[-1]["step"] if rows else 0,
            "final_loss_mean_last_10": sum(r["loss"] for r in tail) / len(tail) if tail else None}


def build_card(cfg: PipelineConfig, steps: dict[str, Step], records: dict[str, dict], command: str) -> dict:
    """The card's content from the steps' outputs (see the module docstring)."""
    data = {}
    for name, spec in cfg.data.items():
        info = read_json(steps[f"data-{name}"].folder / DATA_DIR / "dataset.json") or {}
        data[name] = {"command": spec["command"], "args": spec.get("args", {}), "frames": info.get("frames"),
                      "wall_s": records.get(f"data-{name}", {}).get("wall_s")}
    def rehab(name: str, data: str) -> dict:
        info = read_json(steps[name].folder / DATA_DIR / "dataset.json") or {}
        return {"data": data, "frames": info.get("frames"), "failed": len(info.get("failed", [])),
                "tau": cfg.rehab.get("tau", 0.1)}

    trained, export, ev = shipped(steps)
    tuned = finetune_steps(steps)

    def summary(split: str, model: str) -> dict | None:  # the sensor's rows are the pipeline eval's own
        folder = (steps["eval"] if model == "sensor" else ev).folder
        return (read_json(folder / f"{split}__{model}.json") or {}).get("summary")

    metrics = {s: {m: summary(s, m) for m in CARD_MODELS if m in cfg.eval["models"]}
               for s in eval_names(cfg.eval)}
    onnx = export.folder / ONNX
    check = cfg.card.get("check")
    nav = steps.get("nav-check")
    nav_check = None if nav is None else {
        "data": nav.params["data"],
        **{m: (read_json(nav.folder / f"{m}.json") or {}).get("summary")
           for m in ("sensor", *((PARENT,) if cfg.parent else ()), trained.name)}}
    if cfg.parent is None:
        lineage = {"rehab": rehab("rehab", cfg.rehab["data"]),
                   **({"rehab_finetune": rehab("rehab-finetune", cfg.finetune_rehab)} if cfg.finetune_rehab else {}),
                   "teacher": _training(steps["teacher"], records.get("teacher")),
                   "student": _training(steps["student"], records.get("student"))}
    else:  # the parent's card holds its own teacher, rehab, student, data and seeds
        lineage = {"parent": {**{k: cfg.parent[k] for k in PARENT_FIELDS}, "card": cfg.parent["parent_card"],
                              "card_path": cfg.parent["card"]}}
    return {
        **cfg.model,
        "pipeline": {"name": cfg.name, "command": command, "git": records.get(trained.name, {}).get("git"),
                     "config": cfg.source},
        "onnx": {"sha256": file_sha256(onnx), "bytes": onnx.stat().st_size, "export": cfg.export},
        "data": data, **lineage,
        **({"finetune": [{"step": t.name, **_training(t, records.get(t.name))} for t in tuned]} if tuned else {}),
        "eval_args": cfg.eval["args"], "metrics": metrics, **({"nav_check": nav_check} if nav_check else {}),
        "check": None if check is None else {"split": check, "gen_data": cfg.data[check]["args"],
                                             "eval_args": cfg.eval["args"],
                                             "summary": (metrics.get(check) or {}).get("student")},
    }


def _table(summary: dict | None) -> list[str]:
    if not summary:
        return ["(not evaluated)"]
    lines = ["| region | frames | coverage | " + " | ".join(c for _, c, _ in DEPTH_COLUMNS) + " |",
             "|---|---:|---:|" + "---:|" * len(DEPTH_COLUMNS)]
    for region, row in summary.items():
        lines.append(f"| {region} | {row.get('frames', 0)} | {row.get('coverage', 0):.3f} | "
                     + " | ".join(depth_cells(row)) + " |")
    return lines


def card_markdown(card: dict) -> str:
    p, s, t, parent = card["pipeline"], card.get("student"), card.get("teacher"), card.get("parent")
    first = "student" if parent is None else "parent"
    lines = ["# `optigeo-student.onnx` - model card", "",
             f"The OptiGeo student of pipeline `{p['name']}` (commit `{p['git']}`), regenerated by", "",
             *([] if parent is None else [f"    {parent['card']['pipeline']['command']}   # the parent"]),
             f"    {p['command']}", "",
             "| | |", "|---|---|",
             f"| architecture | `{card['model']}` {card['model_overrides']} |",
             f"| output | {'metric' if card['model_overrides'].get('output') == 'metric' else 'affine'} point map "
             f"+ mask; export {card['onnx']['export']} |",
             f"| file | {card['onnx']['bytes'] / 2**20:.1f} MiB, sha256 `{card['onnx']['sha256'][:16]}...` |",
             *([] if parent is None else [
                 f"| parent | `{parent['onnx']}` (sha256 `{parent['sha256'][:16]}...`), the shipped student of "
                 f"pipeline `{parent['card']['pipeline']['name']}`; its card (teacher, rehab, stages, data, seeds, "
                 f"metrics) is `{parent['card_path']}` and is kept whole in this card's JSON |"]),
             *([] if s is None else [f"| student | {s['steps']} steps, {s['wall_s']} s, final loss "
                                     f"{s['final_loss_mean_last_10']} (mean of the last 10) |"]),
             *[f"| {f['step']} | from the {first if i == 0 else 'stage before'}, {f['steps']} steps, "
               f"{f['wall_s']} s, final loss {f['final_loss_mean_last_10']} |"
               for i, f in enumerate(card.get("finetune", []))],
             *([] if t is None else [f"| teacher | `{t['config']['model']}`, {t['steps']} steps, {t['wall_s']} s |"]),
             *[f"| {name.replace('_', ' ')} | `{r.get('data', '')}` at tau = {r['tau']}, {r['frames']} frames, "
               f"{r['failed']} failed fits |" for name, r in card.items() if name in ("rehab", "rehab_finetune")],
             "", "## Data", "", "| dataset | command | frames | seed | wall (s) |",
             "|---|---|---:|---:|---:|"]
    for name, d in card["data"].items():
        lines.append(f"| {name} | {d['command']} | {d['frames']} | {d['args'].get('seed')} | {d['wall_s']} |")
    lines += ["", f"## Held-out metrics (`optigeo eval`, {card['eval_args']})", "",
              "`student`: scale-shift aligned per frame; `student-metric`: its metric depth as is; "
              "`sensor`: the simulated D435 (real D435 on the ClearGrasp frames).", ""]
    for split, models in card["metrics"].items():
        for model, summary in models.items():
            lines += [f"### {split} / {model}", "", *_table(summary), ""]
    nav = card.get("nav_check")
    if nav:
        lines += [f"## Navigation check (`optigeo nav-check` on {nav['data']}: the costmap's marking rule)", "",
                  "| model | phantom floor marks | obstacle recall | glass recall |", "|---|---:|---:|---:|"]
        for model, s in nav.items():
            if model != "data" and s:
                lines.append(f"| {model} | {s['phantom']:.4f} | {s['recall']:.4f} | "
                             f"{'-' if s['glass_recall'] is None else format(s['glass_recall'], '.4f')} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def write_card(cfg: PipelineConfig, steps: dict[str, Step], records: dict[str, dict], command: str) -> Path | None:
    """Write card.json and MODEL_CARD.md beside the exported ONNX; None while it is not exported."""
    folder = shipped(steps)[1].folder
    if not (folder / ONNX).is_file():
        return None
    card = build_card(cfg, steps, records, command)
    atomic_write_json(folder / CARD_JSON, card)
    atomic_write_bytes(folder / CARD_MD, card_markdown(card).encode())
    return folder


def ship(folder: Path, dest: str | Path) -> list[Path]:
    """Copy the ONNX and its card from `folder` into `dest` under their shipped names."""
    dest = Path(dest)
    missing = [n for n in SHIPPED if not (folder / n).is_file()]
    if missing:
        raise ValueError(f"--ship: the pipeline has not produced {missing} in {folder} yet; run it until its "
                         "shipped model is evaluated (then `--report --ship DIR`), or to the end")
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    for src, name in SHIPPED.items():
        atomic_write_bytes(dest / name, (folder / src).read_bytes())
        out.append(dest / name)
    return out


def verify_card(card_path: str | Path, onnx: str | Path, workdir: str | Path, runner, atol: float = 1e-4) -> list[str]:
    """Regenerate the card's check split in `workdir` (its exact gen-data arguments), evaluate
    `onnx` on it with the card's eval arguments, and list every metric that differs from the
    card by more than `atol` ([] = the file reproduces its card). `runner(argv, log)` runs an
    `optigeo` command, as the pipeline's runners do."""
    card = json.loads(Path(card_path).read_text())
    check = card.get("check")
    if not check or not check.get("summary"):
        raise ValueError(f"{card_path}: the card records no check split with metrics")
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    data, js, log = work / "data", work / "check.json", work / "check.log"
    if runner(["gen-data", "--out", str(data), *flag_args(check["gen_data"])], log) != 0:
        raise ValueError(f"regenerating the check split failed; see {log}")
    if runner(["eval", "--model", str(onnx), "--data", str(data), "--json", str(js), "--force",
               *flag_args(check["eval_args"])], log) != 0:
        raise ValueError(f"evaluating {onnx} failed; see {log}")
    got = json.loads(js.read_text())["summary"]
    bad = []
    for region, row in check["summary"].items():
        for key, want in row.items():
            have = got.get(region, {}).get(key)
            if have is None or abs(have - want) > atol:
                bad.append(f"{region}.{key}: card {want}, now {have}")
    return bad
