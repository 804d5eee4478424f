"""Dataset readers, MoGe round trip, augmentation geometry, mixture sampler."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from optigeo import frames
from optigeo.augment import AugmentConfig, augment, flip_sample, resize_sample, size_for_tokens
from optigeo.data import MixtureSampler, TorchDepthDataset, sample_to_arrays
from optigeo.geometry import project_points
from optigeo.readers import Sample, SampleDataset, detect_layout, read_moge, write_moge

CLEARGRASP = Path(__file__).resolve().parents[1] / "data" / "cleargrasp-real-d435"  # shipped in the repo


def plane_depth(h: int, w: int, K: np.ndarray, a: float = 0.3, b: float = -0.2, c: float = 2.0) -> np.ndarray:
    """z-depth of the plane z = a x + b y + c seen through K (pixel centres at +0.5)."""
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rx, ry = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    return (c / (1 - a * rx - b * ry)).astype(np.float32)


def make_frames(root: Path, n: int = 2, h: int = 60, w: int = 80) -> Path:
    K = np.array([[70.0, 0, 41.0], [0, 72.0, 29.0], [0, 0, 1]])
    names = []
    for i in range(n):
        rgb = np.random.default_rng(i).integers(0, 256, (h, w, 3), dtype=np.uint8)
        depth = plane_depth(h, w, K)
        depth[:3, :5] = np.inf  # a little "sky"
        trans = np.zeros((h, w), bool)
        trans[20:30, 30:50] = True
        frames.write_frame(root / f"f{i:03d}", rgb, depth, K, {"label_type": "synthetic"},
                           sensor_depth=np.where(trans | np.isinf(depth), 0.0, depth).astype(np.float32),
                           masks={"transparent": trans})
        names.append(f"f{i:03d}")
    (root / "index.txt").write_text("\n".join(names) + "\n")
    return root


def test_cleargrasp_reader_shapes_units_K():
    ds = SampleDataset(CLEARGRASP)
    assert ds.layout == "cleargrasp" and ds.names == ["000000080", "000000123", "000000130", "000000153"]
    s = ds[0]
    assert s.rgb.shape == (720, 1280, 3) and s.rgb.dtype == np.uint8
    assert s.depth.shape == s.sensor_depth.shape == (720, 1280) and s.depth.dtype == np.float32
    np.testing.assert_array_equal(s.K, [[921, 0, 642], [0, 921, 359], [0, 0, 1]])
    assert s.label_type == "sensor"
    # metres: a tabletop at 0.4-1.3 m; unknown ground truth is NaN, never 0
    assert 0.3 < np.nanmedian(s.depth) < 1.3 and not (s.depth == 0).any()
    assert s.sensor_depth.min() == 0.0 and s.sensor_depth.max() < 2.0
    trans = s.masks["transparent"]
    # dataset README: frame 080 is 13.4% transparent; 45% of those (with ground truth)
    # have no return and the returns' median error is 48 mm
    assert abs(trans.mean() - 0.134) < 0.0005
    m = trans & s.valid
    assert abs((s.sensor_depth[m] == 0).mean() - 0.45) < 0.005
    ret = m & (s.sensor_depth > 0)
    assert abs(np.median(np.abs(s.sensor_depth - s.depth)[ret]) - 0.048) < 0.001


def test_moge_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    h, w = 48, 64
    depth = rng.uniform(0.5, 7.0, (h, w)).astype(np.float32)
    depth[0, :10] = np.nan
    depth[5, 5:9] = np.inf
    K = np.array([[50.0, 0, 33.0], [0, 51.0, 23.5], [0, 0, 1]])
    yy, xx = np.mgrid[:h, :w]
    rgb = np.stack([xx * 4, yy * 5, (xx + yy) * 2], -1).astype(np.uint8)  # smooth: JPEG-friendly
    s = Sample("x", rgb, depth, K, "sfm")
    back = read_moge(write_moge(tmp_path / "m", s))
    np.testing.assert_allclose(back.K, K, rtol=1e-12)
    assert back.label_type == "sfm"
    np.testing.assert_array_equal(np.isnan(back.depth), np.isnan(depth))
    np.testing.assert_array_equal(np.isposinf(back.depth), np.isposinf(depth))
    ok = np.isfinite(depth)
    rel = np.abs(back.depth[ok] / depth[ok] - 1)
    half_step = 0.5 * np.log(depth[ok].max() / depth[ok].min()) / 65533  # log-encoding quantum / 2
    assert rel.max() < 1.05 * half_step
    assert np.abs(back.rgb.astype(int) - s.rgb).mean() < 3  # JPEG quality 95
    assert detect_layout(tmp_path) == "moge" and len(SampleDataset(tmp_path)) == 1


def test_transcg_units(tmp_path):
    (tmp_path / "camera_intrinsics").mkdir()
    K = np.array([[910.0, 0, 640], [0, 910, 360], [0, 0, 1]])
    for name in ("D435", "L515"):
        np.save(tmp_path / "camera_intrinsics" / f"camIntrinsics-{name}.npy", K)
    view = tmp_path / "scene1" / "0"
    view.mkdir(parents=True)
    (tmp_path / "scene1" / "metadata.json").write_text(json.dumps(
        {"D435_valid_perspective_list": [0], "L515_valid_perspective_list": [0]}))
    for cam, per_m in ((1, 1000), (2, 4000)):
        cv2.imwrite(str(view / f"rgb{cam}.png"), np.zeros((8, 10, 3), np.uint8))
        cv2.imwrite(str(view / f"depth{cam}.png"), np.full((8, 10), 1.5 * per_m, np.uint16))
        cv2.imwrite(str(view / f"depth{cam}-gt.png"), np.full((8, 10), 1.25 * per_m, np.uint16))
        cv2.imwrite(str(view / f"depth{cam}-gt-mask.png"), np.eye(8, 10, dtype=np.uint8) * 255)
    ds = SampleDataset(tmp_path)
    assert ds.layout == "transcg" and ds.names == ["scene1/0/D435", "scene1/0/L515"]
    for s in (ds[0], ds[1]):
        np.testing.assert_allclose(s.sensor_depth, 1.5)
        np.testing.assert_allclose(s.depth, 1.25)
        assert s.masks["transparent"].sum() == 8


@pytest.mark.parametrize("flip", [False, True])
def test_resize_flip_keep_geometry(tmp_path, flip):
    s = SampleDataset(make_frames(tmp_path, 1))[0]
    t = resize_sample(s, 37, 53)
    if flip:
        t = flip_sample(t)
    # The same 3D plane (mirrored in x by a flip) must be seen through the new K.
    expect = plane_depth(37, 53, t.K, a=-0.3 if flip else 0.3)
    ok = np.isfinite(t.depth)
    # nearest-neighbour resampling moves a sample by < 1 source pixel
    assert np.abs(t.depth[ok] - expect[ok]).max() < 0.02
    item = sample_to_arrays(t)
    pts = item["points"][item["mask"]]
    uv = project_points(pts, item["K"])
    vv, uu = np.nonzero(item["mask"])
    np.testing.assert_allclose(uv, np.stack([uu + 0.5, vv + 0.5], -1), atol=1e-3)


def test_frames_dataset_items_and_determinism(tmp_path):
    pytest.importorskip("torch")
    root = make_frames(tmp_path)
    cfg = AugmentConfig(tokens=48, patch=8, aspect=4 / 3)
    ds = TorchDepthDataset(root, cfg, train=True, seed=5)
    h, w = size_for_tokens(48, 4 / 3, 8)
    item = ds[1]
    assert item["image"].shape == (3, h, w) and item["points"].shape == (h, w, 3)
    assert item["mask"].shape == (h, w) and item["K"].shape == (3, 3) and item["label_type"] == "synthetic"
    assert 0.0 <= float(item["image"].min()) and float(item["image"].max()) <= 1.0
    assert item["has_transparent"] and item["transparent"].any()
    assert not (item["sky"] & item["mask"]).any()
    a, b = ds.arrays(1), TorchDepthDataset(root, cfg, seed=5).arrays(1)
    for k in ("image", "points", "K", "transparent"):
        np.testing.assert_array_equal(a[k], b[k])
    c = TorchDepthDataset(root, cfg, seed=6).arrays(1)
    assert not np.array_equal(a["image"], c["image"])


def test_augment_is_seeded(tmp_path):
    s = SampleDataset(make_frames(tmp_path, 1))[0]
    cfg = AugmentConfig(tokens=30, patch=8)
    x = augment(s, cfg, np.random.default_rng(1))
    y = augment(s, cfg, np.random.default_rng(1))
    assert np.array_equal(x.rgb, y.rgb) and np.array_equal(x.K, y.K)
    with pytest.raises(ValueError, match="flip_prob"):
        AugmentConfig(flip_prob=2.0)


def test_mixture_sampler_deterministic_and_resumable():
    a = MixtureSampler([5, 7, 3], [1.0, 2.0, 0.0], seed=11)
    first = [k for _, k in zip(range(300), a)]
    again = [k for _, k in zip(range(300), MixtureSampler([5, 7, 3], [1.0, 2.0, 0.0], seed=11))]
    assert first == again
    ds_ids = np.array([d for d, _, _ in first])
    assert not (ds_ids == 2).any()  # weight 0 never drawn
    assert 0.55 < (ds_ids == 1).mean() < 0.78  # expected 2/3
    b = MixtureSampler([5, 7, 3], [1.0, 2.0, 0.0], seed=11)
    head = [k for _, k in zip(range(100), b)]
    c = MixtureSampler([5, 7, 3], [1.0, 2.0, 0.0], seed=11)
    c.load_state_dict(b.state_dict())
    assert head + [k for _, k in zip(range(200), c)] == first
    assert [k for _, k in zip(range(50), MixtureSampler([5, 7, 3], [1, 2, 0], seed=12))] != first[:50]
    with pytest.raises(ValueError, match="weights"):
        MixtureSampler([5], [-1.0])


def test_bad_dataset_errors(tmp_path):
    root = make_frames(tmp_path)
    (root / "f001" / "depth.npy").unlink()
    ds = SampleDataset(root)
    ds[0]
    with pytest.raises(FileNotFoundError, match="f001/depth.npy"):
        ds[1]
    meta = json.loads((root / "f000" / "meta.json").read_text())
    meta["K"][0][0] = float("nan")
    (root / "f000" / "meta.json").write_text(json.dumps(meta).replace("NaN", "NaN"))
    with pytest.raises(ValueError, match="f000/meta.json"):
        ds[0]
    with pytest.raises(ValueError, match="unknown dataset layout"):
        detect_layout(tmp_path / "f000")


def test_mixture_dataloader_batches(tmp_path):
    torch = pytest.importorskip("torch")
    from optigeo.data import MixtureDataset

    cfg = AugmentConfig(tokens=48, patch=8, aspect=4 / 3)
    a = TorchDepthDataset(make_frames(tmp_path / "a", 2), cfg, seed=1)
    b = TorchDepthDataset(make_frames(tmp_path / "b", 3), cfg, seed=2)
    mix = MixtureDataset([a, b], [1.0, 3.0])
    loader = torch.utils.data.DataLoader(mix, batch_size=4, sampler=mix.sampler(seed=7))
    batch = next(iter(loader))
    h, w = size_for_tokens(48, 4 / 3, 8)
    assert batch["image"].shape == (4, 3, h, w) and batch["points"].shape == (4, h, w, 3)
    assert batch["K"].shape == (4, 3, 3) and len(batch["label_type"]) == 4
    keys = [mix.sampler(seed=7).key(k) for k in range(4)]
    np.testing.assert_array_equal(batch["dataset"].numpy(), [d for d, _, _ in keys])
    np.testing.assert_array_equal(batch["image"][0].numpy(), mix.arrays(keys[0])["image"])


def test_label_holes_are_unknown_sky_is_negative(tmp_path):
    """A sensor label's 0.0 (no return) is neither geometry nor sky; a truth label's +inf is sky.
    (The mask loss scores `mask` as positives, `sky` as negatives, and nothing else.)"""
    K = np.array([[70.0, 0, 40.0], [0, 70.0, 30.0], [0, 0, 1]])
    truth = plane_depth(60, 80, K)
    truth[:4] = np.inf
    sensor = np.where(np.isinf(truth), 0.0, truth).astype(np.float32)
    sensor[30:40, 20:50] = 0.0  # dropout on glass
    rgb = np.zeros((60, 80, 3), np.uint8)
    frames.write_frame(tmp_path / "s", rgb, sensor, K, {"label_type": "sensor"}, sensor_depth=sensor,
                       depth_truth=truth)
    frames.write_frame(tmp_path / "t", rgb, truth, K, {"label_type": "synthetic"})
    (tmp_path / "index.txt").write_text("s\nt\n")
    ds = TorchDepthDataset(tmp_path)
    s, t = ds.arrays(0), ds.arrays(1)
    assert s["label_type"] == "sensor" and not s["sky"].any()
    assert not s["mask"][30:40, 20:50].any() and not s["mask"][:4].any() and s["mask"][10:20].all()
    np.testing.assert_array_equal(t["sky"], np.isinf(truth))
    assert t["mask"].sum() == np.isfinite(truth).sum()
    np.testing.assert_array_equal(frames.read_frame(tmp_path / "s").depth_truth, truth)
