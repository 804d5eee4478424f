"""Teacher-guided real-label rehabilitation (paper Sec. 4.1, suppl. "Real-label rehabilitation").

frozen teacher -> relative z-depth D^t -> residual-trimmed scale-shift fit of D^t to
the sensor label D^s on its valid pixels (`optigeo.alignment`, tau = 10 %) -> dense
label a * D^t + b over the whole image. The trimming only chooses the pixels that
estimate (a, b); the label is dense.

`plan_rehab` validates a whole input dataset and the output's earlier state (creating
nothing); `run_rehab` writes the new dataset: frames labelled "sensor" get the
rehabilitated label (label_type "rehabilitated"), other frames are copied as they
are, and a frame whose fit fails is left out of index.txt and listed under "failed"
in dataset.json (never written with its old label). Every frame is written
atomically; a rerun skips finished frames. The input is only read.

Label conventions on disk (docs/frame-format.md): +inf where the teacher sees no
surface, 0.0 where the aligned depth is not positive (unknown); in memory
(`rehabilitate`) unknown is NaN.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from tqdm import tqdm

from optigeo.alignment import TrimmedFit, trimmed_scale_shift_stats
from optigeo.atomic import atomic_write_json, current_umask, file_sha256
from optigeo.frames import LABEL_TYPES, FrameRecord, read_frame, read_index, write_frame, write_index
from optigeo.metrics import depth_metrics
from optigeo.runtime import OnnxDepthModel

CONFIG_FILE = "rehab_config.json"
QUALITY_FILE = "label_quality.json"
REGIONS = ("transparent", "opaque")
QUALITY_KEYS = ("abs_rel", "delta_1.05")


class Teacher(Protocol):
    """Relative (affine-invariant) z-depth of an image: rgb (H, W, 3) uint8, K (3, 3) -> (H, W).

    Non-finite values mark pixels where the teacher predicts no surface.
    """

    def __call__(self, rgb: np.ndarray, K: np.ndarray) -> np.ndarray: ...


class ModelTeacher:
    """A torch PointMapModel as a Teacher: z of its point map, +inf where its mask is off."""

    def __init__(self, model, num_tokens: int | None = None) -> None:
        self.model = model.eval()
        self.num_tokens = num_tokens

    def __call__(self, rgb: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        out = self.model.infer(rgb, num_tokens=self.num_tokens)
        return np.where(out["mask"], out["depth"], np.inf).astype(np.float32)


class OnnxTeacher:
    """An exported model (optigeo.runtime) as a Teacher: its depth, +inf where its mask is off."""

    def __init__(self, model) -> None:
        self.model = model

    def __call__(self, rgb: np.ndarray, K: np.ndarray) -> np.ndarray:
        pred = self.model.infer(rgb, K, points=False)
        return np.where(pred.mask > 0.5, pred.depth, np.inf).astype(np.float32)


def _torch_teacher(path: Path, tokens: int | None, threads: int) -> tuple[Teacher, str]:
    import torch

    from optigeo.checkpoint import load_model

    torch.set_num_threads(threads)
    model = load_model(path)
    return ModelTeacher(model, tokens), model.config.name


def _onnx_teacher(path: Path, tokens: int | None, threads: int) -> tuple[Teacher, str]:
    if tokens is not None:
        raise ValueError(f"--tokens applies to torch checkpoints; {path} is ONNX with a fixed input size")
    model = OnnxDepthModel(path, threads=threads)
    return OnnxTeacher(model), model.name


# model file suffix -> loader(path, tokens, threads) -> (teacher, model name)
TEACHER_LOADERS = {".onnx": _onnx_teacher, ".pt": _torch_teacher, ".pth": _torch_teacher}


def teacher_identity(path: str | os.PathLike) -> dict:
    """{"path", "sha256"} of a teacher model file; FileNotFoundError / ValueError if unusable."""
    p = Path(path)
    if p.suffix not in TEACHER_LOADERS:
        raise ValueError(f"--teacher {str(p)!r}: expected a model file ending in {', '.join(TEACHER_LOADERS)}")
    if not p.is_file():
        raise FileNotFoundError(f"--teacher {str(p)!r}: no such model file")
    return {"path": str(p), "sha256": file_sha256(p)}


def load_teacher(path: str | os.PathLike, tokens: int | None = None, threads: int = 1) -> tuple[Teacher, str]:
    """The Teacher in a model file (.onnx via optigeo.runtime, .pt/.pth checkpoints) and its name."""
    if threads < 1:
        raise ValueError(f"--threads={threads}: expected >= 1")
    teacher_identity(path)
    p = Path(path)
    return TEACHER_LOADERS[p.suffix](p, tokens, threads)


@dataclass(frozen=True)
class RehabResult:
    """Dense corrected depth (H, W) float32 metres (+inf no surface, NaN unknown) and the fit."""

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


@dataclass(frozen=True)
class RehabConfig:
    """tau: trimmed residual fraction in [0, 1) (paper 0.1; 0 = "+Refine").
    min_valid_fraction: a frame's fit fails below this fraction of valid sensor pixels, in [0, 1].
    tokens: teacher token budget (torch checkpoints; None = native size).
    """

    tau: float = 0.1
    min_valid_fraction: float = 0.01
    tokens: int | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.tau < 1.0:
            raise ValueError(f"--tau={self.tau}: outside the allowed range [0, 1)")
        if not 0.0 <= self.min_valid_fraction <= 1.0:
            raise ValueError(f"min_valid_fraction={self.min_valid_fraction}: outside [0, 1]")
        if self.tokens is not None and not 16 <= self.tokens <= 20000:
            raise ValueError(f"--tokens={self.tokens}: expected 16..20000")


@dataclass
class RehabPlan:
    """What `run_rehab` will do. names: the input's index.txt lines; teacher: teacher_identity();
    done: frames an earlier run finished."""

    source: Path
    out: Path
    cfg: RehabConfig
    teacher: dict
    names: list[str]
    label_types: dict[str, str]
    done: set[str] = field(default_factory=set)

    def config(self) -> dict:
        """What an earlier output at `out` must have been made with to be continued."""
        return {"source": str(self.source), "teacher_sha256": self.teacher["sha256"], **asdict(self.cfg)}


def plan_rehab(data: str | os.PathLike, out: str | os.PathLike, cfg: RehabConfig, teacher: dict) -> RehabPlan:
    """Validate every input frame and an earlier output at `out`; create nothing.

    Raises:
        FileNotFoundError / ValueError naming the frame or file: a missing index or frame,
            an unreadable frame, an unknown label type, `out` inside the input (or the
            reverse), or `out` made with another source, teacher or tau.
    """
    source, out = Path(data).resolve(), Path(out).resolve()
    if out == source or source in out.parents or out in source.parents:
        raise ValueError(f"--out {str(out)!r} and --data {str(source)!r} overlap; the input is never written: "
                         "choose an --out outside it")
    names, types = [], {}
    for d in read_index(source):
        rec = read_frame(d)  # raises naming the frame
        name = d.relative_to(source).as_posix()
        lt = rec.meta.get("label_type", "synthetic")
        if lt not in LABEL_TYPES:
            raise ValueError(f"{d / 'meta.json'}: label_type {lt!r} not one of {LABEL_TYPES}")
        names.append(name)
        types[name] = lt
    plan = RehabPlan(source, out, cfg, teacher, names, types)
    saved = out / CONFIG_FILE
    if saved.is_file():
        try:
            same = json.loads(saved.read_text()) == plan.config()
        except ValueError:
            same = False
        if not same:
            raise ValueError(f"{out} holds a rehab made with another source, teacher or tau ({saved}); "
                             "use another --out")
    plan.done = {n for n in names if (out / n / "meta.json").is_file()}
    return plan


def _copy_frame(src: Path, dst: Path) -> None:
    """Copy a frame folder atomically (temporary sibling, then rename)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dst.name}.tmp-", dir=dst.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())
        for f in sorted(src.iterdir()):
            if f.is_file():
                shutil.copyfile(f, tmp / f.name)
        os.replace(tmp, dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _rehab_frame(rec: FrameRecord, teacher: Teacher, teacher_name: str, plan: RehabPlan, name: str) -> str | None:
    """Write one rehabilitated frame to plan.out; return the reason if its fit fails (nothing written)."""
    cfg, label = plan.cfg, rec.depth  # a "sensor" frame's label is the sensor's depth, 0.0 = no return
    valid = float((np.isfinite(label) & (label > 0)).mean())
    if valid < cfg.min_valid_fraction:
        return f"{valid:.2%} of the pixels have a sensor return (< {cfg.min_valid_fraction:.2%})"
    try:
        res = rehabilitate(teacher(rec.rgb, rec.K), label, cfg.tau)
    except ValueError as exc:
        return str(exc)
    if not (np.isfinite(res.fit.a) and res.fit.a > 0):
        return f"fitted scale a = {res.fit.a:.4g} is not positive: the teacher's depth does not follow the sensor's"
    meta = {k: v for k, v in rec.meta.items() if k not in ("K", "width", "height", "T_world_cam")}
    meta.update(label_type="rehabilitated", label_type_original=rec.meta.get("label_type", "sensor"),
                rehab={**res.fit._asdict(), "tau": cfg.tau, "teacher": f"{teacher_name}:{plan.teacher['path']}",
                       "teacher_sha256": plan.teacher["sha256"],
                       "dense_fraction": float(np.isfinite(res.depth).mean())})
    xml = rec.path / "world.xml"
    write_frame(plan.out / name, rec.rgb, np.nan_to_num(res.depth, nan=0.0, posinf=np.inf), rec.K, meta,
                sensor_depth=label if rec.sensor_depth is None else rec.sensor_depth, masks=rec.masks,
                world_xml=xml.read_text() if xml.is_file() else None, T_world_cam=rec.meta.get("T_world_cam"),
                depth_truth=rec.depth_truth)
    return None


class _Quality:
    """Pooled per-pixel label quality against the clean truth, per region."""

    def __init__(self) -> None:
        self.sums = {r: {"pixels": 0, "covered": 0, **{k: 0.0 for k in QUALITY_KEYS}} for r in REGIONS}

    def add(self, label: np.ndarray, truth: np.ndarray, transparent: np.ndarray) -> None:
        known = np.isfinite(truth) & (truth > 0)
        has = np.isfinite(label) & (label > 0)
        for region, m in (("transparent", known & transparent), ("opaque", known & ~transparent)):
            s = self.sums[region]
            s["pixels"] += int(m.sum())
            n = int((m & has).sum())
            if n:
                metrics = depth_metrics(label, truth, m & has, align="none")
                s["covered"] += n
                for k in QUALITY_KEYS:
                    s[k] += metrics[k] * n

    def result(self) -> dict:
        out = {}
        for region, s in self.sums.items():
            n = s["covered"]
            out[region] = {"pixels": s["pixels"], "coverage": n / s["pixels"] if s["pixels"] else None,
                           **{k: (s[k] / n if n else None) for k in QUALITY_KEYS}}
        return out


def label_quality(plan: RehabPlan, names: list[str]) -> dict | None:
    """AbsRel and delta_1.05 (no alignment, pooled over pixels) of the raw sensor label (input
    depth.npy) and of the rehabilitated label (output depth.npy) against depth_truth.npy, on
    transparent and opaque pixels; coverage = labelled fraction of the truth's pixels.
    None when no frame carries a clean truth."""
    raw, new, frames = _Quality(), _Quality(), 0
    for name in names:
        before, after = read_frame(plan.source / name), read_frame(plan.out / name)
        if before.depth_truth is None:
            continue
        transparent = before.masks.get("transparent", np.zeros(before.depth.shape, bool))
        raw.add(before.depth, before.depth_truth, transparent)
        new.add(after.depth, before.depth_truth, transparent)
        frames += 1
    if not frames:
        return None
    return {"frames": frames, "sensor": raw.result(), "rehabilitated": new.result()}


def run_rehab(plan: RehabPlan, teacher: Teacher, teacher_name: str, progress: bool = False) -> dict:
    """Write the rehabilitated dataset of `plan` (the output folder must exist); return dataset.json
    plus "label_quality". teacher_name is recorded in every frame's meta "rehab".

    Also writes index.txt (every frame but the failed ones), rehab_config.json and
    label_quality.json (see `label_quality`).
    """
    atomic_write_json(plan.out / CONFIG_FILE, plan.config())
    failed: dict[str, str] = {}
    for name in tqdm(plan.names, desc="rehab", unit="frame", disable=not progress):
        if name in plan.done:
            continue
        if plan.label_types[name] != "sensor":
            _copy_frame(plan.source / name, plan.out / name)
            continue
        reason = _rehab_frame(read_frame(plan.source / name), teacher, teacher_name, plan, name)
        if reason is not None:
            failed[name] = reason
    kept = [n for n in plan.names if n not in failed]
    write_index(plan.out, kept)
    rehabbed = [n for n in kept if plan.label_types[n] == "sensor"]
    quality = label_quality(plan, rehabbed)
    atomic_write_json(plan.out / QUALITY_FILE, {"tau": plan.cfg.tau, "teacher_sha256": plan.teacher["sha256"],
                                                "quality": quality})
    info = {"generator": "optigeo rehab", "config": plan.config(), "teacher": {**plan.teacher, "name": teacher_name},
            "frames": len(kept),
            "counts": {"rehabilitated": len(rehabbed), "copied": len(kept) - len(rehabbed), "failed": len(failed)},
            "failed": [{"frame": n, "reason": r} for n, r in failed.items()]}
    atomic_write_json(plan.out / "dataset.json", info)
    return {**info, "label_quality": quality}
