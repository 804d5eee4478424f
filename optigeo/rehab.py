"""Teacher-guided real-label rehabilitation (paper Sec. 4.1, suppl. "Real-label rehabilitation").

frozen teacher -> relative z-depth D^t -> residual-trimmed scale-shift fit of D^t to
the sensor depth D^s on its valid pixels (tau = 10 %) -> dense corrected label
a * D^t + b over the whole image. The trimming only chooses the pixels that
estimate (a, b); the label is dense.

Output depth conventions (DESIGN.md): +inf where the teacher sees no surface,
NaN where the aligned depth is not positive (unknown), metres elsewhere.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from optigeo.atomic import atomic_write
from optigeo.alignment import TrimmedFit, trimmed_scale_shift_stats
from optigeo.frames import read_frame, read_index

STATS_FILE = "rehab_stats.jsonl"
SUMMARY_FILE = "rehab_summary.json"


class Teacher(Protocol):
    """Relative (affine-invariant) z-depth of an image: (H, W, 3) uint8 -> (H, W) float32.

    Non-finite values mark pixels where the teacher predicts no surface.
    """

    def __call__(self, rgb: np.ndarray) -> np.ndarray: ...


class ModelTeacher:
    """Adapter: a PointMapModel as a Teacher (z of its point map, +inf where its mask is off)."""

    def __init__(self, model, num_tokens: int | None = None) -> None:
        self.model = model.eval()
        self.num_tokens = num_tokens

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        out = self.model.infer(rgb, num_tokens=self.num_tokens)
        return np.where(out["mask"], out["depth"], np.inf).astype(np.float32)


@dataclass(frozen=True)
class RehabResult:
    """Dense corrected depth (H, W) float32 metres and the fit statistics."""

    depth: np.ndarray
    fit: TrimmedFit


def rehabilitate(teacher_depth: np.ndarray, sensor_depth: np.ndarray, tau: float = 0.1,
                 sensor_mask: np.ndarray | None = None) -> RehabResult:
    """Align a relative teacher depth to sensor depth with the residual-trimmed fit.

    Args:
        teacher_depth: (H, W) relative z-depth; non-finite = no surface.
        sensor_depth: (H, W) metres, 0.0 / non-finite = no return.
        tau: trimmed fraction in [0, 1). sensor_mask: optional extra validity (H, W) bool.
    Raises:
        ValueError: shapes differ, or fewer than 2 usable pixels / constant teacher depth.
    """
    t = np.asarray(teacher_depth, dtype=np.float64)
    s = np.asarray(sensor_depth, dtype=np.float64)
    if t.shape != s.shape:
        raise ValueError(f"rehabilitate: teacher depth {t.shape} and sensor depth {s.shape} differ in shape")
    valid = np.isfinite(s) & (s > 0) & np.isfinite(t)
    if sensor_mask is not None:
        valid &= np.asarray(sensor_mask, dtype=bool)
    fit = trimmed_scale_shift_stats(t, s, valid, tau)
    with np.errstate(invalid="ignore"):
        dense = fit.a * t + fit.b
    dense = np.where(np.isfinite(t), np.where(dense > 0, dense, np.nan), np.inf)
    return RehabResult(dense.astype(np.float32), fit)


_atomic_bytes = atomic_write


def _save_npy(path: Path, array: np.ndarray) -> None:
    _atomic_bytes(path, lambda f: np.save(f, array))


def _save_json(path: Path, obj: dict) -> None:
    _atomic_bytes(path, lambda f: f.write((json.dumps(obj, indent=2, sort_keys=True) + "\n").encode()))


@dataclass
class RehabSummary:
    """Counts of one pass over a dataset."""

    rehabilitated: int
    already_done: int
    no_sensor: int
    failed: int
    tau: float

    def to_dict(self) -> dict:
        return asdict(self)


def rehab_frame(frame_dir: str | os.PathLike, teacher: Teacher, tau: float = 0.1,
                teacher_name: str = "teacher") -> dict | None:
    """Rehabilitate one frame folder in place; returns its stats, or None if already done.

    Keeps the original label as depth_original.npy and meta "label_type_original";
    meta.json (written last, atomically) commits the frame, so an interrupted run
    redoes at most this frame and never loses the original label.
    """
    d = Path(frame_dir)
    meta = json.loads((d / "meta.json").read_text())
    if meta.get("label_type") == "rehabilitated" and "rehab" in meta:
        return None
    rec = read_frame(d)
    if rec.sensor_depth is None:
        raise FileNotFoundError(f"{d}: no sensor_depth.npy to rehabilitate against")
    if not (d / "depth_original.npy").is_file():
        _save_npy(d / "depth_original.npy", rec.depth)
    res = rehabilitate(teacher(rec.rgb), rec.sensor_depth, tau)
    _save_npy(d / "depth.npy", res.depth)
    stats = {**res.fit._asdict(), "tau": tau, "teacher": teacher_name,
             "dense_fraction": float(np.isfinite(res.depth).mean())}
    meta.setdefault("label_type_original", meta.get("label_type", "sensor"))
    meta["label_type"] = "rehabilitated"
    meta["rehab"] = stats
    _save_json(d / "meta.json", meta)
    return stats


def rehab_dataset(data_dir: str | os.PathLike, teacher: Teacher, tau: float = 0.1,
                  teacher_name: str = "teacher", progress: bool = False) -> RehabSummary:
    """Rehabilitate every frame of a dataset that has sensor_depth.npy (resumable).

    Appends one JSON line per frame to `data_dir/rehab_stats.jsonl` and writes
    `rehab_summary.json`. Frames whose fit fails (too few valid sensor pixels)
    keep their original label and are counted as failed.
    """
    if not 0.0 <= tau < 1.0:
        raise ValueError(f"tau={tau} outside the allowed range [0, 1)")
    root = Path(data_dir)
    frames = read_index(root)
    summary = RehabSummary(0, 0, 0, 0, tau)
    from tqdm import tqdm
    with open(root / STATS_FILE, "a") as log:
        for d in tqdm(frames, desc="rehab", disable=not progress):
            if not (d / "sensor_depth.npy").is_file():
                summary.no_sensor += 1
                continue
            try:
                stats = rehab_frame(d, teacher, tau, teacher_name)
            except ValueError as exc:
                summary.failed += 1
                log.write(json.dumps({"frame": d.name, "error": str(exc)}) + "\n")
                continue
            if stats is None:
                summary.already_done += 1
                continue
            summary.rehabilitated += 1
            log.write(json.dumps({"frame": d.name, **stats}) + "\n")
            log.flush()
    _save_json(root / SUMMARY_FILE, summary.to_dict())
    return summary
