"""The frame format of docs/frame-format.md, numpy only: one folder per frame.

    rgb.png  depth.npy  [sensor_depth.npy]  [depth_truth.npy]  masks.npz  meta.json  [world.xml]

depth.npy is the training label (its meta "label_type" says what it is: the
rendered truth, sensor depth with 0.0 = no return, a rehabilitated label with
0.0 = unknown); depth_truth.npy is the clean truth kept beside a label so the
label can be scored (+inf = no surface).

Writes are atomic (a temporary sibling folder renamed into place), so an
interrupted run never leaves half a frame.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from optigeo.atomic import current_umask
from optigeo.intrinsics import check_intrinsics

LABEL_TYPES = ("synthetic", "sfm", "lidar", "sensor", "rehabilitated")
MASK_NAMES = ("transparent", "mirror", "specular")


@dataclass
class FrameRecord:
    """A frame read back from disk. Depth +inf = no surface; sensor 0.0 = no return."""

    path: Path
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres
    sensor_depth: np.ndarray | None  # (H, W) float32 metres
    masks: dict[str, np.ndarray]  # name -> (H, W) bool
    meta: dict
    depth_truth: np.ndarray | None = None  # (H, W) float32 metres, +inf = no surface

    @property
    def K(self) -> np.ndarray:
        return np.asarray(self.meta["K"], dtype=np.float64)


def write_frame(out_dir: str | os.PathLike, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray,
                meta: dict, sensor_depth: np.ndarray | None = None,
                masks: dict[str, np.ndarray] | None = None, world_xml: str | None = None,
                T_world_cam: np.ndarray | None = None, extra_files: dict[str, bytes] | None = None,
                depth_truth: np.ndarray | None = None) -> Path:
    """Write one frame folder atomically and return its path.

    Args:
        out_dir: the frame folder to create (replaced whole if it exists).
        rgb: (H, W, 3) uint8. depth: (H, W) float32 metres, +inf = no surface.
        K: (3, 3) intrinsics in pixels. meta: extra meta.json keys (world, seed,
            renderer, sensor, label_type, ...); K/width/height/T_world_cam are filled in.
        sensor_depth: (H, W) float32, 0.0 = no return. masks: name -> (H, W) bool.
        extra_files: more files to place in the folder (name -> bytes), e.g. preview.png.
        depth_truth: (H, W) float32 clean truth, +inf = no surface, kept beside the
            label (depth_truth.npy) so the label can be scored.
    """
    out_dir = Path(out_dir)
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    h, w = rgb.shape[:2]
    depth = np.asarray(depth, dtype=np.float32)
    if depth.shape != (h, w):
        raise ValueError(f"depth shape {depth.shape} does not match rgb {(h, w)}")
    if np.isnan(depth).any():
        raise ValueError("depth has NaN values; use +inf for no surface")
    if sensor_depth is not None:
        sensor_depth = np.asarray(sensor_depth, dtype=np.float32)
        if sensor_depth.shape != (h, w) or not np.all(np.isfinite(sensor_depth)):
            raise ValueError("sensor_depth must be finite (H, W) with 0.0 = no return")
    if depth_truth is not None:
        depth_truth = np.asarray(depth_truth, dtype=np.float32)
        if depth_truth.shape != (h, w) or np.isnan(depth_truth).any():
            raise ValueError(f"depth_truth must be (H, W) = {(h, w)} without NaN (+inf = no surface), "
                             f"got shape {depth_truth.shape}")
    label_type = meta.get("label_type", "synthetic")
    if label_type not in LABEL_TYPES:
        raise ValueError(f"label_type {label_type!r} not one of {LABEL_TYPES}")
    full_meta = dict(meta, K=check_intrinsics(K, "write_frame").tolist(), width=w, height=h, label_type=label_type)
    full_meta["T_world_cam"] = None if T_world_cam is None else np.asarray(T_world_cam, float).tolist()

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes 0700; a frame folder is an ordinary folder
        if not cv2.imwrite(str(tmp / "rgb.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {tmp / 'rgb.png'}")
        np.save(tmp / "depth.npy", depth)
        if sensor_depth is not None:
            np.save(tmp / "sensor_depth.npy", sensor_depth)
        if depth_truth is not None:
            np.save(tmp / "depth_truth.npy", depth_truth)
        masks = masks or {}
        np.savez_compressed(tmp / "masks.npz", **{k: np.asarray(v, bool) for k, v in masks.items()})
        (tmp / "meta.json").write_text(json.dumps(full_meta, indent=2, sort_keys=True) + "\n")
        if world_xml is not None:
            (tmp / "world.xml").write_text(world_xml)
        for name, data in (extra_files or {}).items():
            (tmp / name).write_bytes(data)
        if out_dir.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old-", dir=out_dir.parent))
            os.replace(out_dir, old / "frame")
            os.replace(tmp, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _require(path: Path) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"frame file missing: {path}")
    return path


def _load_array(path: Path) -> np.ndarray:
    """A float32 .npy array; ValueError naming the file when it is not one."""
    try:
        return np.load(path, allow_pickle=False).astype(np.float32, copy=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable .npy array ({exc})") from None


def read_frame(frame_dir: str | os.PathLike) -> FrameRecord:
    """Read and validate one frame folder.

    Raises:
        FileNotFoundError: a required file (rgb.png, depth.npy, meta.json) is missing.
        ValueError: shapes disagree, K is not a finite 3x3 with positive focals, or
            meta.json is not valid JSON.
    """
    d = Path(frame_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"frame folder missing: {d}")
    meta_path = _require(d / "meta.json")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta_path}: invalid JSON ({exc})") from None
    if "K" not in meta:
        raise ValueError(f"{meta_path}: no 'K' intrinsics")
    meta["K"] = check_intrinsics(meta["K"], str(meta_path)).tolist()
    bgr = cv2.imread(str(_require(d / "rgb.png")), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{d / 'rgb.png'}: not a readable image")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    depth = _load_array(_require(d / "depth.npy"))
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"{d / 'depth.npy'}: shape {depth.shape} does not match rgb.png {rgb.shape[:2]}")
    sensor = None
    if (d / "sensor_depth.npy").is_file():
        sensor = _load_array(d / "sensor_depth.npy")
        if sensor.shape != depth.shape:
            raise ValueError(f"{d / 'sensor_depth.npy'}: shape {sensor.shape} does not match depth {depth.shape}")
    truth = None
    if (d / "depth_truth.npy").is_file():
        truth = _load_array(d / "depth_truth.npy")
        if truth.shape != depth.shape:
            raise ValueError(f"{d / 'depth_truth.npy'}: shape {truth.shape} does not match depth {depth.shape}")
    masks = {}
    if (d / "masks.npz").is_file():
        with np.load(d / "masks.npz") as z:
            masks = {k: z[k].astype(bool) for k in z.files}
        for k, v in masks.items():
            if v.shape != depth.shape:
                raise ValueError(f"{d / 'masks.npz'}: mask {k!r} shape {v.shape} does not match depth {depth.shape}")
    return FrameRecord(d, rgb, depth, sensor, masks, meta, truth)


def write_index(dataset_dir: str | os.PathLike, names: list[str]) -> None:
    """A dataset's index.txt (one frame folder, relative to the root, per line), atomically."""
    from optigeo.atomic import atomic_write_bytes

    atomic_write_bytes(Path(dataset_dir) / "index.txt", ("\n".join(names) + "\n").encode())


def read_index(dataset_dir: str | os.PathLike) -> list[Path]:
    """Frame folders listed in a dataset's index.txt (one relative path per line)."""
    root = Path(dataset_dir)
    index = root / "index.txt"
    if not index.is_file():
        raise FileNotFoundError(f"dataset index missing: {index}")
    return [root / line.strip() for line in index.read_text().splitlines() if line.strip()]
