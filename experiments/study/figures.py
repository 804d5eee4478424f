"""Figures of a study: per-scene maps of every trial's world and paths, and the success bar chart.

Every trial has its own seeded world (room size, door, glass layout, start and goal
all move), so a map draws each trial on its own world: one row of panels per source,
one panel per trial, the same trial in the same column for every source.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from scipy import ndimage

from experiments.study.stats import wilson_interval
from optigeo.atomic import atomic_write_bytes
from worlds import build_world
from worlds.static_map import glass_map

OUTCOME_COLOURS = {"success": "#2ca02c", "collision": "#d62728", "timeout": "#ff7f0e", "gave_up": "#9467bd",
                   "error": "#7f7f7f"}
GLASS_RGB = (0.35, 0.75, 1.0)
WALL_RGB = (0.25, 0.25, 0.25)
MAX_COLUMNS = 10


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    _pyplot().close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _world_image(scene: str, seed: int):
    """(RGB image, extent, world) of one trial's world: known map dark, glass blue."""
    world = build_world(scene, seed)
    sm = world.static_map
    glass = glass_map(world.model, sm)
    ny, nx = sm.occupied.shape
    extent = [sm.origin[0], sm.origin[0] + nx * sm.resolution, sm.origin[1], sm.origin[1] + ny * sm.resolution]
    # A pane is one 5 cm cell thick; a small panel samples fewer pixels than cells, so
    # glass is drawn two cells wider each side or it can vanish from the panel.
    drawn_glass = ndimage.binary_dilation(glass.occupied, iterations=2)
    img = np.ones((ny, nx, 3))
    img[drawn_glass & ~sm.occupied] = GLASS_RGB
    img[sm.occupied] = WALL_RGB
    return img, extent, world


def _short(source: str, sep: str = ":") -> str:
    kind, _, arg = source.partition(":")
    return f"{kind}{sep}{Path(arg).name}" if arg else kind


def map_figure(path: Path, scene: str, rows: list[dict]) -> None:
    """Rows of panels per source (wrapped at MAX_COLUMNS trials), one panel per trial."""
    plt = _pyplot()
    sources = sorted({r["source"] for r in rows})
    trials = sorted({r["trial"] for r in rows})
    seeds = {r["trial"]: r["seed"] for r in rows}
    by_key = {(r["source"], r["trial"]): r for r in rows}
    cols = min(MAX_COLUMNS, len(trials))
    bands = -(-len(trials) // cols)
    legend_rows = 1 if cols >= 6 else 2
    fig, axes = plt.subplots(len(sources) * bands, cols, squeeze=False, layout="constrained",
                             figsize=(1.9 * cols + 0.6, 1.6 * len(sources) * bands + 0.45 + 0.25 * legend_rows))
    for ax in axes.flat:
        ax.set_axis_off()
    for j, trial in enumerate(trials):
        img, extent, world = _world_image(scene, seeds[trial])
        band, col = divmod(j, cols)
        for i, source in enumerate(sources):
            ax = axes[i * bands + band, col]
            ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")
            ax.plot(*world.start[:2], "k^", ms=4)
            ax.plot(*world.goal, "k*", ms=6)
            r = by_key.get((source, trial))
            outcome = r["outcome"] if r else "missing"
            if r and r.get("path"):
                p = np.asarray(r["path"])
                colour = OUTCOME_COLOURS[outcome]
                ax.plot(p[:, 0], p[:, 1], color=colour, lw=1.0)
                ax.plot(p[-1, 0], p[-1, 1], "x" if outcome == "collision" else ".", color=colour, ms=5)
            ax.set_title(f"trial {trial}: {outcome}", fontsize=7, color=OUTCOME_COLOURS.get(outcome, "k"))
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_axis_on()
            if col == 0:
                k = sum(by_key[(source, t)]["outcome"] == "success" for t in trials if (source, t) in by_key)
                label = _short(source, sep="\n")
                ax.set_ylabel(f"{label}\n{k}/{len(trials)} success", fontsize=7)
    handles = [plt.Line2D([], [], color=c, label=o) for o, c in OUTCOME_COLOURS.items()]
    handles += [plt.Rectangle((0, 0), 1, 1, color=GLASS_RGB, label="glass (not in the known map; drawn thicker)"),
                plt.Rectangle((0, 0), 1, 1, color=WALL_RGB, label="known static map"),
                plt.Line2D([], [], color="k", marker="^", ls="", label="start"),
                plt.Line2D([], [], color="k", marker="*", ls="", label="goal")]
    fig.suptitle(f"{scene}: each trial on its own world, sources in rows", fontsize=9)
    fig.legend(handles=handles, loc="outside lower center", ncol=-(-len(handles) // legend_rows), fontsize=7)
    _save(fig, path)


def bar_figure(path: Path, results: dict, scenes: list[str]) -> None:
    plt = _pyplot()
    sources = list(results["sources"])
    groups = scenes + ["average"]
    x = np.arange(len(groups))
    width = 0.8 / max(1, len(sources))
    fig, ax = plt.subplots(figsize=(2 + 1.6 * len(groups), 3.8))
    for i, source in enumerate(sources):
        s = results["sources"][source]
        rates, lo, hi = [], [], []
        for g in groups:
            k, n = (s["success"], s["trials"]) if g == "average" else \
                (s["per_scene"][g]["success"], s["per_scene"][g]["trials"])
            p = k / n if n else 0.0
            a, b = wilson_interval(k, n) if n else (0.0, 0.0)
            rates.append(p)
            lo.append(max(0.0, p - a))
            hi.append(max(0.0, b - p))
        ax.bar(x + (i - (len(sources) - 1) / 2) * width, rates, width, yerr=[lo, hi], capsize=3,
               label=_short(source))
    ax.set_xticks(x, groups)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (95% Wilson CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
