"""Calibration of the simulated D435 against four real ClearGrasp D435 frames.

The same statistics are computed on real captures (`real_stats`) and on simulated
frames (`sim_stats`), per frame:

- transparent_share: fraction of the image covered by transparent objects (a scene
  property, reported for context, not a sensor target);
- no_return: fraction of transparent pixels (with a valid truth) with no return;
- behind_1cm: of the returns there, the fraction more than 1 cm behind the truth;
- median_error_mm: median signed error (sensor - truth) of those returns, mm;
- opaque_no_return: fraction of opaque pixels (valid truth) with no return;
- opaque_absrel: mean |sensor - truth| / truth of the opaque returns.

Real truth is the opaque-copy depth (the README's definition); sim truth is the
first-surface depth `frame.depth`, restricted to 0.3-1.3 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

REAL_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "cleargrasp-real-d435"
REAL_FRAMES = ("000000080", "000000123", "000000130", "000000153")
STATS = ("transparent_share", "no_return", "behind_1cm", "median_error_mm", "opaque_no_return", "opaque_absrel")
SENSOR_STATS = STATS[1:]  # the ones the sensor model is calibrated on
SIM_RANGE = (0.3, 1.3)  # m: the real frames' truth depths lie in 0.34-1.28 m


def frame_stats(sensor: np.ndarray, truth: np.ndarray, transparent: np.ndarray, opaque: np.ndarray) -> dict:
    """The statistics of one frame.

    Args:
        sensor: (H, W) sensor depth, m, 0 = no return.
        truth: (H, W) true depth, m; pixels with truth <= 0 or non-finite are ignored.
        transparent, opaque: (H, W) boolean masks.
    Returns:
        dict with the keys of `STATS` (NaN where a set is empty).
    """
    valid = np.isfinite(truth) & (truth > 0)
    tr, op = transparent & valid, opaque & valid
    ret = tr & (sensor > 0)
    err = (sensor[ret] - truth[ret]).astype(np.float64)
    op_ret = op & (sensor > 0)
    rel = np.abs(sensor[op_ret] - truth[op_ret]) / truth[op_ret]

    def mean(x) -> float:
        return float(np.mean(x)) if np.size(x) else float("nan")

    return {
        "transparent_share": float(transparent.mean()),
        "no_return": mean(sensor[tr] == 0),
        "behind_1cm": mean(err > 0.01),
        "median_error_mm": float(np.median(err) * 1000) if err.size else float("nan"),
        "opaque_no_return": mean(sensor[op] == 0),
        "opaque_absrel": mean(rel),
    }


def _read_exr(path: Path) -> np.ndarray:
    import OpenEXR

    if not path.is_file():
        raise FileNotFoundError(f"real D435 frame file missing: {path}")
    pixels = np.asarray(OpenEXR.File(str(path)).parts[0].channels["RGB"].pixels)
    return pixels[..., 0].astype(np.float32)


def real_stats(root: str | Path = REAL_DIR) -> dict[str, dict]:
    """Statistics of the real ClearGrasp D435 frames: {frame id: frame_stats(...)}."""
    import cv2

    root = Path(root)
    out = {}
    for fid in REAL_FRAMES:
        sensor = _read_exr(root / f"{fid}-transparent-depth-img.exr")
        truth = _read_exr(root / f"{fid}-opaque-depth-img.exr")
        mask_path = root / f"{fid}-mask.png"
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise FileNotFoundError(f"cannot read mask {mask_path}")
        transparent = mask > 127
        out[fid] = frame_stats(sensor, truth, transparent, ~transparent)
    return out


def sim_stats(frames, sensor_depths, depth_range: tuple[float, float] = SIM_RANGE) -> list[dict]:
    """Statistics of simulated frames (list of `sim.frame.Frame`) and their sensor
    depths ((H, W) float32 each), on pixels whose truth lies in `depth_range`."""
    if len(frames) != len(sensor_depths):
        raise ValueError(f"{len(frames)} frames but {len(sensor_depths)} sensor depths")
    out = []
    for frame, sensor in zip(frames, sensor_depths):
        truth = frame.depth
        with np.errstate(invalid="ignore"):
            inside = (truth >= depth_range[0]) & (truth <= depth_range[1])
        out.append(frame_stats(sensor, np.where(inside, truth, np.nan), frame.mask("transparent"),
                               frame.mask("opaque")))
    return out


def compare(real: dict[str, dict], sim: list[dict]) -> list[dict]:
    """One row per statistic: real min/max over frames, sim mean/min/max, in range?

    Sim frames without transparent pixels in range contribute NaN and are skipped.
    """
    rows = []
    for name in STATS:
        r = np.array([s[name] for s in real.values()], float)
        s = np.array([x[name] for x in sim], float)
        s = s[np.isfinite(s)]
        mean = float(s.mean()) if s.size else float("nan")
        rows.append({"stat": name, "real_min": float(r.min()), "real_max": float(r.max()), "sim_mean": mean,
                     "sim_min": float(s.min()) if s.size else float("nan"),
                     "sim_max": float(s.max()) if s.size else float("nan"),
                     "in_range": bool(r.min() <= mean <= r.max()), "sensor_stat": name in SENSOR_STATS})
    return rows


def format_table(rows: list[dict]) -> str:
    """The comparison as a fixed-width text table (percentages for fractions)."""
    def fmt(name: str, v: float) -> str:
        if name == "median_error_mm":
            return f"{v:7.1f}"
        if name == "opaque_absrel":
            return f"{100 * v:6.2f}%"
        return f"{100 * v:6.1f}%"

    lines = [f"{'statistic':<20} {'real min-max':>17} {'sim mean':>9} {'sim min-max':>17}  in range",
             "-" * 76]
    for r in rows:
        n = r["stat"]
        flag = ("yes" if r["in_range"] else "NO") if r["sensor_stat"] else "(scene)"
        lines.append(f"{n:<20} {fmt(n, r['real_min'])} -{fmt(n, r['real_max'])} {fmt(n, r['sim_mean']):>9} "
                     f"{fmt(n, r['sim_min'])} -{fmt(n, r['sim_max'])}  {flag}")
    return "\n".join(lines)
