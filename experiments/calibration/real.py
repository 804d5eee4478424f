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

REAL_DIR = Path(__file__).resolve().parents[2] / "data" / "cleargrasp-real-d435"  # in this repository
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


# -- navigation acceptance on the rendered study scenes ------------------------------

STUDY_CRITERIA = {"wrong_min": 0.80, "valid_min": 0.90, "absrel_max": 0.02}
OPAQUE_RANGE = (0.3, 3.0)  # m: the D435's ideal range, where navigation needs it valid


def study_frame_stats(frame, depth: np.ndarray, kind: np.ndarray, ideal: np.ndarray) -> dict:
    """Acceptance statistics of one rendered study frame.

    Args:
        frame: `sim.frame.Frame`; depth, kind: a sensor's `measure_with_kind` output;
        ideal: the `ideal` preset's depth of the same frame.
    Returns:
        dict of pixel counts (so frames pool): glass_px, wrong (transparent pixels
        that are dropout or off by > 10% of the true depth), leak / dropout / surface
        (transparent pixels of that kind), opaque_px (opaque, truth in 0.3-3 m),
        opaque_valid (of those with a return); opaque_rel: the AbsRel of each of
        those returns (1-D array); ideal_exact.
    """
    from sim.sensors import DROPOUT, LEAK, SURFACE

    z = frame.depth
    tr = frame.mask("transparent")
    with np.errstate(invalid="ignore"):
        op = frame.mask("opaque") & (z >= OPAQUE_RANGE[0]) & (z <= OPAQUE_RANGE[1])
    dt, zt, kt = depth[tr], z[tr], kind[tr]
    ok = depth[op] > 0
    return {
        "glass_px": int(tr.sum()),
        "wrong": int(np.sum((dt == 0) | (np.abs(dt - zt) > 0.1 * zt))),
        "leak": int(np.sum(kt == LEAK)), "dropout": int(np.sum(kt == DROPOUT)),
        "surface": int(np.sum(kt == SURFACE)),
        "opaque_px": int(op.sum()), "opaque_valid": int(ok.sum()),
        "opaque_rel": np.abs(depth[op][ok] - z[op][ok]) / z[op][ok],
        "ideal_exact": bool(np.array_equal(ideal, np.where(np.isfinite(z), z, 0.0).astype(np.float32))),
    }


def closer_view(frame, T_world_cam: np.ndarray, distance: float = 1.2) -> np.ndarray | None:
    """The same camera moved forward along its optical axis until the median glass
    pixel is `distance` m ahead (the robot approaching the glass); None if no glass
    is in view or the camera is already that close."""
    tr = frame.mask("transparent")
    if tr.sum() < 50:
        return None
    ahead = float(np.median(frame.depth[tr])) - distance
    if ahead <= 0.1:
        return None
    T = np.array(T_world_cam, np.float64, copy=True)
    T[:3, 3] += ahead * T[:3, 2]
    return T


def study_rows(scenes, seeds, preset: str = "d435", size: tuple[int, int] = (424, 240)) -> list[dict]:
    """One row per (scene, view kind) over `seeds`: per-frame acceptance statistics
    of `preset` on views[0] (the robot camera at the start) and on a closer view."""
    import mujoco

    from sim.camera import CameraSpec
    from sim.render import MujocoRenderer
    from sim.sensors import DepthSensor, sensor_config
    from worlds import build_world

    sensor, ideal = DepthSensor(sensor_config(preset)), DepthSensor(sensor_config("ideal"))
    rows = []
    for scene in scenes:
        per_view: dict[str, list[dict]] = {"start": [], "closer": []}
        for seed in seeds:
            world = build_world(scene, seed)
            data = mujoco.MjData(world.model)
            mujoco.mj_forward(world.model, data)
            renderer = MujocoRenderer(world.model, CameraSpec(*size))
            try:
                frame = renderer.render(data, world.views[0])
                poses = {"start": frame}
                T = closer_view(frame, world.views[0])
                if T is not None:
                    poses["closer"] = renderer.render(data, T)
            finally:
                renderer.close()
            for view, f in poses.items():
                rng = np.random.default_rng([seed, 0 if view == "start" else 1, 0x5E45])
                depth, kind = sensor.measure_with_kind(f, rng)
                per_view[view].append(study_frame_stats(f, depth, kind, ideal.measure(f, rng)))
        for view, stats in per_view.items():
            if stats:
                rows.append(_study_row(scene, view, stats))
    return rows


def _study_row(scene: str, view: str, stats: list[dict]) -> dict:
    """Pool the frames' pixels; also the worst single frame (context, not a criterion)."""
    def total(key: str) -> int:
        return sum(s[key] for s in stats)

    def share(num: str, den: str) -> float:
        d = total(den)
        return total(num) / d if d else float("nan")

    glass = [s for s in stats if s["glass_px"] > 0]
    rel = np.concatenate([s["opaque_rel"] for s in stats])
    row = {"scene": scene, "view": view, "frames": len(stats), "glass_frames": len(glass),
           "glass_px": total("glass_px"), "wrong": share("wrong", "glass_px"),
           "wrong_frame_min": min((s["wrong"] / s["glass_px"] for s in glass), default=float("nan")),
           "leak": share("leak", "glass_px"), "dropout": share("dropout", "glass_px"),
           "surface": share("surface", "glass_px"), "opaque_valid": share("opaque_valid", "opaque_px"),
           "valid_frame_min": min(s["opaque_valid"] / s["opaque_px"] for s in stats if s["opaque_px"]),
           "opaque_absrel": float(np.median(rel)) if rel.size else float("nan"),
           "ideal_exact": all(s["ideal_exact"] for s in stats)}
    c = STUDY_CRITERIA
    row["passes"] = bool(row["wrong"] >= c["wrong_min"] and row["opaque_valid"] >= c["valid_min"]
                         and row["opaque_absrel"] <= c["absrel_max"] and row["ideal_exact"]
                         and (scene != "glass_door" or row["leak"] > max(row["dropout"], row["surface"])))
    return row


def format_study(rows: list[dict]) -> str:
    """The study acceptance table as fixed-width text (percent of pooled pixels)."""
    lines = [f"{'scene':<16} {'view':<7} {'frames':>6} {'glass px':>8} {'wrong':>6} {'(worst)':>7} {'leak':>6} "
             f"{'drop':>6} {'surf':>6} {'opq valid':>9} {'(worst)':>7} {'AbsRel':>7}  ideal  pass", "-" * 110]
    for r in rows:
        lines.append(
            f"{r['scene']:<16} {r['view']:<7} {r['frames']:>6} {r['glass_px']:>8} {100 * r['wrong']:>5.1f}% "
            f"{100 * r['wrong_frame_min']:>6.1f}% {100 * r['leak']:>5.1f}% {100 * r['dropout']:>5.1f}% "
            f"{100 * r['surface']:>5.1f}% {100 * r['opaque_valid']:>8.1f}% {100 * r['valid_frame_min']:>6.1f}% "
            f"{100 * r['opaque_absrel']:>6.2f}%  {'exact' if r['ideal_exact'] else 'NO':>5}  "
            f"{'yes' if r['passes'] else 'NO'}")
    c = STUDY_CRITERIA
    lines.append(f"criteria (pixels pooled over the frames): transparent wrong (dropout or |err| > 10%) >= "
                 f"{100 * c['wrong_min']:.0f}%; opaque with truth {OPAQUE_RANGE[0]}-{OPAQUE_RANGE[1]} m valid >= "
                 f"{100 * c['valid_min']:.0f}%, median AbsRel <= {100 * c['absrel_max']:.0f}%; ideal = truth; "
                 "glass_door: leak > dropout and surface. (worst) = the worst single frame, for context.")
    return "\n".join(lines)
