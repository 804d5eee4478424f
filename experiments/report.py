"""report.md and figures of a study, in the layout of the paper's Table tab:robot_success."""

from __future__ import annotations

from pathlib import Path

from experiments.io import atomic_write_bytes

OUTCOME_COLOURS = {"success": "#2ca02c", "collision": "#d62728", "timeout": "#ff7f0e", "error": "#7f7f7f"}
PAPER = {"sensor": ("RealSense D435 (paper, real robot)", [5, 15, 10], 10.0),
         "student": ("OptiGeo (paper, real robot)", [70, 85, 80], 78.3)}


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def write_report(out: Path, results: dict, rows: list[dict], cfg) -> None:
    scenes = list(cfg.scenes)
    figures = []
    for scene in scenes:
        name = f"map_{scene}.png"
        _map_figure(out / name, scene, [r for r in rows if r["scene"] == scene], cfg.seed)
        figures.append(name)
    _bar_figure(out / "success.png", results, scenes)
    lines = ["# Closed-loop navigation study", "",
             f"{cfg.trials} trials per scene, world seeds shared by every source; sensor preset "
             f"`{cfg.trial.sensor}`, time limit {cfg.trial.time_limit:.0f} s, goal tolerance "
             f"{cfg.trial.goal_tolerance} m. Git `{results['git'][:10]}`.", "",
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
        lines.append(f"| {source} | {o['success']} | {o['collision']} | {o['timeout']} | {o['error']} | {by} |")
    lines += ["", "## Figures", "", "![success](success.png)", ""]
    lines += [f"![{f}]({f})" for f in figures]
    errors = [r for r in rows if r["outcome"] == "error"]
    if errors:
        lines += ["", "## Errors", ""]
        for r in errors[:10]:
            lines += [f"### {r['scene']} trial {r['trial']} {r['source']}", "```", r["detail"].strip(), "```"]
    atomic_write_bytes(out / "report.md", ("\n".join(lines) + "\n").encode())


def _map_figure(path: Path, scene: str, rows: list[dict], base_seed: int) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from experiments.trial import trial_seed
    from worlds import build_world
    from worlds.static_map import glass_map

    world = build_world(scene, trial_seed(base_seed, 0))
    sm = world.static_map
    glass = glass_map(world.model, sm)
    ny, nx = sm.occupied.shape
    extent = [sm.origin[0], sm.origin[0] + nx * sm.resolution, sm.origin[1], sm.origin[1] + ny * sm.resolution]
    img = np.ones((ny, nx, 3))
    img[sm.occupied] = 0.25
    img[glass.occupied & ~sm.occupied] = (0.35, 0.75, 1.0)
    sources = sorted({r["source"] for r in rows})
    fig, axes = plt.subplots(1, len(sources), figsize=(5.5 * len(sources), 5), squeeze=False)
    for ax, source in zip(axes[0], sources):
        ax.imshow(img, origin="lower", extent=extent)
        for r in rows:
            if r["source"] != source or not r.get("path"):
                continue
            p = np.asarray(r["path"])
            ax.plot(p[:, 0], p[:, 1], color=OUTCOME_COLOURS[r["outcome"]], lw=1.2, alpha=0.8)
            ax.plot(p[-1, 0], p[-1, 1], "x" if r["outcome"] == "collision" else ".",
                    color=OUTCOME_COLOURS[r["outcome"]])
        ax.plot(*world.start[:2], "k^", label="start (trial 0)")
        ax.plot(*world.goal, "k*", ms=12, label="goal (trial 0)")
        k = sum(r["outcome"] == "success" for r in rows if r["source"] == source)
        n = sum(r["source"] == source for r in rows)
        ax.set_title(f"{scene} - {source}: {k}/{n} success")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    handles = [plt.Line2D([], [], color=c, label=o) for o, c in OUTCOME_COLOURS.items()]
    handles.append(plt.Rectangle((0, 0), 1, 1, color=(0.35, 0.75, 1.0), label="glass (not in the known map)"))
    handles.append(plt.Rectangle((0, 0), 1, 1, color=(0.25, 0.25, 0.25), label="known static map"))
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=8)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _bar_figure(path: Path, results: dict, scenes: list[str]) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from experiments.stats import wilson_interval

    sources = list(results["sources"])
    groups = scenes + ["average"]
    x = np.arange(len(groups))
    width = 0.8 / max(1, len(sources))
    fig, ax = plt.subplots(figsize=(2 + 1.6 * len(groups), 3.8))
    for i, source in enumerate(sources):
        s = results["sources"][source]
        rates, lo, hi = [], [], []
        for g in groups:
            if g == "average":
                k, n = s["success"], s["trials"]
            else:
                k, n = s["per_scene"][g]["success"], s["per_scene"][g]["trials"]
            p = k / n if n else 0.0
            a, b = wilson_interval(k, n) if n else (0.0, 0.0)
            rates.append(p)
            lo.append(max(0.0, p - a))
            hi.append(max(0.0, b - p))
        ax.bar(x + (i - (len(sources) - 1) / 2) * width, rates, width, yerr=[lo, hi], capsize=3, label=source)
    ax.set_xticks(x, groups)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (95% Wilson CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
