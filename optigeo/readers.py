"""Dataset readers, numpy only: every layout becomes the same `Sample` record.

Layouts (auto-detected by `detect_layout`):

- ``frames``: the frame format of docs/frame-format.md (`index.txt` + frame folders), via
  `optigeo.frames.read_frame`.
- ``cleargrasp``: ClearGrasp real (`NNN-transparent-rgb-img.jpg`,
  `NNN-transparent-depth-img.exr` raw sensor metres 0 = none,
  `NNN-opaque-depth-img.exr` ground truth, `NNN-mask.png`, `camera_intrinsics.yaml`).
- ``transcg``: TransCG (`sceneN/metadata.json`, `sceneN/P/{rgb,depth,depthK-gt,
  depthK-gt-mask}.png`, `camera_intrinsics/camIntrinsics-{D435,L515}.npy`);
  camera 1 = D435 (mm), camera 2 = L515 (1/4000 m).
- ``moge``: MoGe-style folders (`image.jpg`, `depth.png` log-encoded uint16 with
  `near`/`far` PNG text chunks, 0 = unknown, 65535 = +inf, `meta.json` with
  normalised intrinsics). `write_moge` writes the same layout.

Depth in a `Sample`: float32 metres, +inf = no surface, NaN = unknown ground truth.
Sensor depth: float32 metres, 0.0 = no return.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, PngImagePlugin

from optigeo import frames
from optigeo.intrinsics import check_intrinsics


@dataclass
class Sample:
    """One RGB-D sample. Shapes (H, W[, 3]); K in pixels at this resolution."""

    name: str
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres; +inf no surface, NaN unknown
    K: np.ndarray  # (3, 3) float64
    label_type: str
    sensor_depth: np.ndarray | None = None  # (H, W) float32, 0.0 = no return
    masks: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (H, W) bool

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a known finite ground-truth depth > 0."""
        return np.isfinite(self.depth) & (self.depth > 0)


def _need(path: Path) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"dataset file missing: {path}")
    return path


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from any image OpenCV reads."""
    bgr = cv2.imread(str(_need(path)), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{path}: not a readable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_exr_depth(path: Path) -> np.ndarray:
    """(H, W) float32 from the first channel of a single-part EXR."""
    import OpenEXR  # optional at import time; needed only for EXR layouts

    channels = OpenEXR.File(str(_need(path))).parts[0].channels
    if not channels:
        raise ValueError(f"{path}: EXR has no channels")
    pixels = np.asarray(next(iter(channels.values())).pixels)
    return (pixels[..., 0] if pixels.ndim == 3 else pixels).astype(np.float32)


def _unknown_to_nan(depth: np.ndarray) -> np.ndarray:
    """Ground truth where 0 or NaN means 'not measured' -> NaN."""
    depth = depth.astype(np.float32, copy=True)
    depth[~(depth > 0)] = np.nan
    return depth


def _check_shapes(s: Sample, where: str) -> Sample:
    h, w = s.rgb.shape[:2]
    arrays = {"depth": s.depth, "sensor_depth": s.sensor_depth, **s.masks}
    for key, a in arrays.items():
        if a is not None and a.shape != (h, w):
            raise ValueError(f"{where}: {key} shape {a.shape} does not match rgb {(h, w)}")
    return s


# ---------------------------------------------------------------- frame format
def record_sample(rec: frames.FrameRecord) -> Sample:
    """The Sample of a frame already read (`frames.read_frame`)."""
    return Sample(rec.path.name, rec.rgb, rec.depth, rec.K, rec.meta.get("label_type", "synthetic"),
                  rec.sensor_depth, rec.masks)


def _load_frame(path: Path) -> Sample:
    return record_sample(frames.read_frame(path))


def _index_frames(root: Path) -> list[tuple[str, Callable[[], Sample]]]:
    return [(p.name, partial(_load_frame, p)) for p in frames.read_index(root)]


# ---------------------------------------------------------------- ClearGrasp real
def _read_cleargrasp_K(path: Path) -> np.ndarray:
    values = {}
    for line in _need(path).read_text().splitlines():
        m = re.match(r"\s*(\w+)\s*:\s*([^#\s]+)", line)
        if m:
            values[m.group(1)] = m.group(2).strip("'\"")
    try:
        fx, fy, cx, cy = (float(values[k]) for k in ("fx", "fy", "cx", "cy"))
    except KeyError as exc:
        raise ValueError(f"{path}: missing intrinsic {exc.args[0]!r} (need fx, fy, cx, cy)") from None
    except ValueError as exc:
        raise ValueError(f"{path}: bad intrinsic value ({exc})") from None
    return check_intrinsics([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], str(path))


def _load_cleargrasp(root: Path, stem: str, K: np.ndarray) -> Sample:
    rgb = read_rgb(root / f"{stem}-transparent-rgb-img.jpg")
    sensor = read_exr_depth(root / f"{stem}-transparent-depth-img.exr")
    sensor = np.where(np.isfinite(sensor) & (sensor > 0), sensor, 0.0).astype(np.float32)
    gt = _unknown_to_nan(read_exr_depth(root / f"{stem}-opaque-depth-img.exr"))
    mask = cv2.imread(str(_need(root / f"{stem}-mask.png")), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise ValueError(f"{root / f'{stem}-mask.png'}: not a readable image")
    # The opaque copy was captured with the same D435: its label type is "sensor".
    s = Sample(stem, rgb, gt, K, "sensor", sensor, {"transparent": mask > 127})
    return _check_shapes(s, str(root / stem))


def _index_cleargrasp(root: Path) -> list[tuple[str, Callable[[], Sample]]]:
    K = _read_cleargrasp_K(root / "camera_intrinsics.yaml")
    stems = sorted(p.name[: -len("-transparent-rgb-img.jpg")] for p in root.glob("*-transparent-rgb-img.jpg"))
    return [(s, partial(_load_cleargrasp, root, s, K)) for s in stems]


# ---------------------------------------------------------------- TransCG
TRANSCG_CAMERAS = {1: ("D435", 1000.0), 2: ("L515", 4000.0)}  # id -> (name, units per metre)


def _load_png16(path: Path) -> np.ndarray:
    a = cv2.imread(str(_need(path)), cv2.IMREAD_UNCHANGED)
    if a is None or a.ndim != 2:
        raise ValueError(f"{path}: expected a single-channel 16-bit PNG")
    return a


def _load_transcg(view: Path, cam: int, K: np.ndarray) -> Sample:
    name, per_metre = TRANSCG_CAMERAS[cam]
    sensor = _load_png16(view / f"depth{cam}.png").astype(np.float32) / per_metre
    gt = _unknown_to_nan(_load_png16(view / f"depth{cam}-gt.png").astype(np.float32) / per_metre)
    masks = {"transparent": _load_png16(view / f"depth{cam}-gt-mask.png") > 0}
    s = Sample(f"{view.parent.name}/{view.name}/{name}", read_rgb(view / f"rgb{cam}.png"), gt, K,
               "sensor", sensor, masks)
    return _check_shapes(s, str(view))


def _index_transcg(root: Path) -> list[tuple[str, Callable[[], Sample]]]:
    Ks = {cam: check_intrinsics(np.load(_need(root / "camera_intrinsics" / f"camIntrinsics-{name}.npy")),
                                str(root / "camera_intrinsics" / f"camIntrinsics-{name}.npy"))
          for cam, (name, _) in TRANSCG_CAMERAS.items()}
    items = []
    scenes = sorted(root.glob("scene*/metadata.json"), key=lambda p: int(re.sub(r"\D", "", p.parent.name) or 0))
    for meta_path in scenes:
        meta = json.loads(meta_path.read_text())
        for cam, (name, _) in TRANSCG_CAMERAS.items():
            for pid in meta.get(f"{name}_valid_perspective_list", []):
                view = meta_path.parent / str(pid)
                items.append((f"{view.parent.name}/{pid}/{name}", partial(_load_transcg, view, cam, Ks[cam])))
    return items


# ---------------------------------------------------------------- MoGe folders
def write_moge(out_dir: str | os.PathLike, sample: Sample) -> Path:
    """Write `sample` as a MoGe folder (image.jpg, depth.png, meta.json), atomically.

    depth.png: 1 + round(log(d/near)/log(far/near) * 65533), 0 = unknown (NaN),
    65535 = +inf; `near`/`far` stored as PNG text chunks.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = sample.depth.astype(np.float32)
    finite = np.isfinite(d) & (d > 0)
    if not finite.any():
        raise ValueError(f"{sample.name}: no finite depth to encode")
    near = float(max(d[finite].min(), 1e-5))
    far = float(max(near * 1.1, d[finite].max()))
    code = np.zeros(d.shape, np.uint16)
    t = np.log(np.clip(d[finite], near, far) / near) / np.log(far / near)
    code[finite] = 1 + np.round(np.clip(t, 0, 1) * 65533).astype(np.uint16)
    code[np.isposinf(d)] = 65535
    info = PngImagePlugin.PngInfo()
    info.add_text("near", repr(near))
    info.add_text("far", repr(far))
    h, w = d.shape
    K = sample.K
    meta = {"intrinsics": [[K[0, 0] / w, 0.0, K[0, 2] / w], [0.0, K[1, 1] / h, K[1, 2] / h], [0.0, 0.0, 1.0]],
            "label_type": sample.label_type}
    tmp = {n: out / f".tmp-{n}" for n in ("image.jpg", "depth.png", "meta.json")}
    if not cv2.imwrite(str(tmp["image.jpg"]), cv2.cvtColor(sample.rgb, cv2.COLOR_RGB2BGR),
                       [cv2.IMWRITE_JPEG_QUALITY, 95]):
        raise OSError(f"could not write {out / 'image.jpg'}")
    Image.fromarray(code).save(tmp["depth.png"], format="PNG", pnginfo=info)
    tmp["meta.json"].write_text(json.dumps(meta, indent=2) + "\n")
    for n, p in tmp.items():
        os.replace(p, out / n)
    return out


def read_moge(folder: str | os.PathLike) -> Sample:
    """Read one MoGe folder; K de-normalised to pixels (fx*W, fy*H, cx*W, cy*H)."""
    d = Path(folder)
    rgb = read_rgb(d / "image.jpg")
    with Image.open(_need(d / "depth.png")) as im:
        try:
            near, far = float(im.info["near"]), float(im.info["far"])
        except KeyError as exc:
            raise ValueError(f"{d / 'depth.png'}: PNG text chunk {exc.args[0]!r} missing") from None
        code = np.asarray(im).astype(np.int64)
    t = (code - 1) / 65533.0
    depth = (near ** (1 - t) * far ** t).astype(np.float32)
    depth[code == 0] = np.nan
    depth[code == 65535] = np.inf
    meta_path = _need(d / "meta.json")
    meta = json.loads(meta_path.read_text())
    if "intrinsics" not in meta:
        raise ValueError(f"{meta_path}: no 'intrinsics'")
    h, w = depth.shape
    K = np.asarray(meta["intrinsics"], dtype=np.float64) * np.array([[w], [h], [1.0]])
    K = check_intrinsics(K, str(meta_path))
    masks = {}
    if (d / "mask.png").is_file():
        masks["valid"] = cv2.imread(str(d / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    return _check_shapes(Sample(d.name, rgb, depth, K, meta.get("label_type", "synthetic"), None, masks), str(d))


def _index_moge(root: Path) -> list[tuple[str, Callable[[], Sample]]]:
    if (root / "image.jpg").is_file():
        return [(root.name, partial(read_moge, root))]
    index = root / ".index.txt"
    if index.is_file():
        folders = [root / line.strip() for line in index.read_text().splitlines() if line.strip()]
    else:
        folders = sorted(p.parent for p in root.glob("*/meta.json") if (p.parent / "image.jpg").is_file())
    return [(str(f.relative_to(root)), partial(read_moge, f)) for f in folders]


# ---------------------------------------------------------------- layouts
LAYOUTS: dict[str, Callable[[Path], list[tuple[str, Callable[[], Sample]]]]] = {
    "frames": _index_frames,
    "cleargrasp": _index_cleargrasp,
    "transcg": _index_transcg,
    "moge": _index_moge,
}


def detect_layout(root: str | os.PathLike) -> str:
    """Name of the layout of dataset folder `root` (a key of LAYOUTS)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset folder missing: {root}")
    if (root / "index.txt").is_file():
        return "frames"
    if (root / "camera_intrinsics.yaml").is_file() or any(root.glob("*-transparent-rgb-img.jpg")):
        return "cleargrasp"
    if (root / "camera_intrinsics").is_dir() or any(root.glob("scene*/metadata.json")):
        return "transcg"
    if (root / "image.jpg").is_file() or (root / ".index.txt").is_file() or any(root.glob("*/image.jpg")):
        return "moge"
    raise ValueError(f"{root}: unknown dataset layout; expected one of {sorted(LAYOUTS)} "
                     "(frames: index.txt, cleargrasp: camera_intrinsics.yaml, "
                     "transcg: sceneN/metadata.json, moge: */image.jpg)")


class SampleDataset:
    """Random access to the samples of one dataset folder (numpy records).

    Args:
        root: dataset folder. layout: a key of LAYOUTS or "auto".
    """

    def __init__(self, root: str | os.PathLike, layout: str = "auto"):
        self.root = Path(root)
        self.layout = detect_layout(self.root) if layout == "auto" else layout
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout {layout!r} unknown; valid: {['auto', *sorted(LAYOUTS)]}")
        self._items = LAYOUTS[self.layout](self.root)
        if not self._items:
            raise ValueError(f"{self.root}: no samples found for layout {self.layout!r}")

    def __len__(self) -> int:
        return len(self._items)

    @property
    def names(self) -> list[str]:
        return [n for n, _ in self._items]

    def __getitem__(self, i: int) -> Sample:
        return self._items[i][1]()
