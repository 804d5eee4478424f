"""sweep.png: success against each swept parameter, one line per source, Wilson 95% bands.

With more than one parameter, a panel's point at value v pools every cell whose
parameter equals v (the other parameters marginalised: successes and trials
summed), and its band is the Wilson interval of the pooled counts.
"""

from __future__ import annotations

import io
from pathlib import Path

from experiments.io import atomic_write_bytes
from experiments.stress.grid import format_value
from experiments.study.stats import wilson_interval


def pooled(rows: list[dict], param, source: str) -> list[tuple[float, int, int]]:
    """[(x, successes, trials)] of `source` pooled over the other parameters, one per value of
    `param` (a SweepParam) in its order; x is the value, or its index for names and booleans."""
    acc: dict = {}
    for r in rows:
        if r["source"] == source:
            k, n = acc.get(r[param.name], (0, 0))
            acc[r[param.name]] = (k + r["successes"], n + r["trials"])
    numeric = not categorical(param)
    return [(float(v) if numeric else i, *acc[v]) for i, v in enumerate(param.values) if v in acc and acc[v][1]]


def categorical(param) -> bool:
    """Names and booleans are drawn at evenly spaced positions with their values as labels."""
    return any(isinstance(v, (bool, str)) for v in param.values)


def plot_sweep(path: Path, cfg, rows: list[dict]) -> None:
    """Write the figure to `path` (PNG, atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(cfg.params)
    fig, axes = plt.subplots(1, n, figsize=(max(6.0, 4.8 * n), 4.0), squeeze=False, constrained_layout=True)
    for ax, param in zip(axes[0], cfg.params):
        for source in cfg.sources:
            points = sorted(pooled(rows, param, source.label))
            if not points:
                continue
            xs = [v for v, _, _ in points]
            rates = [k / t for _, k, t in points]
            bands = [wilson_interval(k, t) for _, k, t in points]
            line, = ax.plot(xs, rates, marker="o", label=source.label)
            ax.fill_between(xs, [lo for lo, _ in bands], [hi for _, hi in bands], color=line.get_color(),
                            alpha=0.18, linewidth=0)
        ax.set_xlabel(f"{param.name} ({param.target})")
        if categorical(param):
            ax.set_xticks(range(len(param.values)), [format_value(v) for v in param.values])
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        if n > 1:
            ax.set_title(f"pooled over the other {n - 1} parameter(s)", fontsize=9)
    axes[0][0].legend(loc="best", fontsize=9)
    fig.suptitle(f"stress sweep: sensor {cfg.sensor}, navigation {cfg.nav_profile}\n{cfg.trials} trials x "
                 f"{len(cfg.scenes)} scenes per cell; bands: Wilson 95% intervals", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
