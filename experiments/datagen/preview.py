"""preview.png: RGB | ground-truth depth | sensor depth | error | masks overlay."""

from __future__ import annotations

import io

import numpy as np

MASK_COLOURS = {"transparent": (0.1, 0.8, 1.0), "mirror": (1.0, 0.2, 0.8), "specular": (1.0, 0.8, 0.1)}


def preview_png(rgb: np.ndarray, depth: np.ndarray, sensor_depth: np.ndarray | None,
                masks: dict[str, np.ndarray], title: str = "") -> bytes:
    """PNG bytes of the five-panel preview. Depth panels share one colour scale;
    missing sensor returns are drawn black, surfaces with no depth white."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    finite = np.isfinite(depth)
    vmax = float(np.percentile(depth[finite], 99)) if finite.any() else 1.0
    vmin = 0.0
    cmap = matplotlib.colormaps["turbo"].with_extremes(bad="white")

    fig, axes = plt.subplots(1, 5, figsize=(22, 3.6), constrained_layout=True)
    axes[0].imshow(rgb)
    axes[0].set_title("RGB")
    gt = np.where(finite, depth, np.nan)
    im = axes[1].imshow(gt, cmap=cmap, vmin=vmin, vmax=vmax)
    axes[1].set_title("ground-truth depth (first surface)")
    if sensor_depth is not None:
        s_cmap = cmap.with_extremes(bad="black")
        axes[2].imshow(np.where(sensor_depth > 0, sensor_depth, np.nan), cmap=s_cmap, vmin=vmin, vmax=vmax)
        axes[2].set_title("sensor depth (black = no return)")
        err = np.where((sensor_depth > 0) & finite, sensor_depth - np.where(finite, depth, 0), np.nan)
        lim = max(0.05, float(np.nanpercentile(np.abs(err), 98))) if np.isfinite(err).any() else 0.1
        e_cmap = matplotlib.colormaps["coolwarm"].with_extremes(bad="black")
        eim = axes[3].imshow(err, cmap=e_cmap, vmin=-lim, vmax=lim)
        axes[3].set_title("sensor - truth (m; + = behind surface)")
        fig.colorbar(eim, ax=axes[3], fraction=0.046, label="m")
    else:
        for ax in axes[2:4]:
            ax.text(0.5, 0.5, "no sensor", ha="center", va="center", transform=ax.transAxes)
    fig.colorbar(im, ax=axes[1:3], fraction=0.03, label="z-depth (m)")
    overlay = rgb.astype(np.float32) / 255.0 * 0.45
    handles = []
    for name, colour in MASK_COLOURS.items():
        m = masks.get(name)
        if m is not None and m.any():
            overlay[m] = 0.35 * overlay[m] + 0.65 * np.array(colour)
        handles.append(Patch(color=colour, label=f"{name} ({0 if m is None else int(m.sum())} px)"))
    axes[4].imshow(np.clip(overlay, 0, 1))
    axes[4].set_title("optical-class masks")
    axes[4].legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.8)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()
