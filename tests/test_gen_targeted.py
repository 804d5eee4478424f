"""gen-targeted: the orbit recipe, N scenes x 8 views, counts, clean glass depth,
resume (after deletions and after a kill), bad input."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from experiments.cli import main
from experiments.datagen.gen_targeted import TargetedConfig, generate_targeted
from optigeo.frames import read_frame, read_index
from sim.camera import CameraSpec, pixel_rays
from worlds.optics import CLASS_INDEX, geom_classes
from worlds.orbit import focal_px, fovy_deg
from worlds.tabletop import OBJECT_CENTRIC, tabletop_scene

ROOT = Path(__file__).resolve().parents[1]
# world seeds 14 and 15 each reject some candidate views (replaced to keep 8)
SMALL = dict(subset="object", scenes=2, width=64, height=48, renderer="mujoco", seed=14)
HAS_MITSUBA = (importlib.util.find_spec("mitsuba") is not None
               and importlib.util.find_spec("sim.mitsuba.render") is not None)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _frames_on_disk(root: Path) -> list[str]:
    # os.walk, not rglob: while a run is live its temporary folders vanish mid-walk
    # (renamed into place), which rglob raises on and os.walk skips.
    return sorted(str(Path(d).relative_to(root)) for d, _, files in os.walk(root) if "meta.json" in files)


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("targeted") / "set"
    info = generate_targeted(TargetedConfig(**SMALL), out, progress=False)
    return out, info


@pytest.mark.parametrize("seed", (0, 1, 15))
def test_orbit_views_follow_the_recipe(seed):
    w = tabletop_scene(seed, OBJECT_CENTRIC)
    lay = w.params["layout"]
    items, top, views = lay["glassware"], lay["table"]["top"], lay["views"]
    kinds = [p["kind"] for p in items]
    assert 3 <= kinds.count("cup") <= 6 and 3 <= kinds.count("wine_glass") <= 6 and "bottle" not in kinds
    classes = geom_classes(w.model)
    trans = {w.model.geom(g).name for g in range(w.model.ngeom) if classes[g] == CLASS_INDEX["transparent"]}
    assert trans == {p["name"] for p in items}  # all glassware is glass, nothing else is
    assert any(p.get("spot") for p in w.params["lights"])  # the focus light
    assert len(w.views) == len(views) == 8
    cx = (min(p["x"] for p in items) + max(p["x"] for p in items)) / 2
    cy = (min(p["y"] for p in items) + max(p["y"] for p in items)) / 2
    start = views[0]["start_deg"]
    assert 0.0 <= start <= 45.0
    for k, (T, v) in enumerate(zip(w.views, views)):
        eye = T[:3, 3]
        assert 1.2 <= math.hypot(eye[0] - cx, eye[1] - cy) <= 2.0
        assert 0.3 <= eye[2] - top <= 0.6
        az = math.degrees(math.atan2(eye[1] - cy, eye[0] - cx))
        slot = start + 45.0 * k
        off = (az - slot + 180.0) % 360.0 - 180.0
        assert abs(off) < 1e-6 if v["tries"] == 1 else abs(off) <= 11.25 + 1e-6
        assert 23.44 <= v["focal_mm"] <= 32.11
        assert 1000 <= focal_px(v["focal_mm"], 1024, 768) <= 1370.1  # the paper's ~1000-1370 px
        assert v["visible"] >= math.ceil(0.75 * len(items))
        assert T[2, 2] < 0  # looking down at the table


def test_focal_length_maps_to_camera_intrinsics():
    for w, h in ((64, 48), (512, 384), (960, 720)):
        for f_mm in (23.44, 32.11):
            K = CameraSpec(w, h, fovy_deg(f_mm, w, h)).K
            assert K[0, 0] == pytest.approx(f_mm / 24.0 * w, rel=1e-9)
    assert 62.5 <= focal_px(23.44, 64, 48) and focal_px(32.11, 64, 48) <= 85.7


def test_object_set_has_n_scenes_by_8_views_and_matching_counts(small_set):
    out, info = small_set
    assert _frames_on_disk(out) == sorted(str(p.relative_to(out)) for p in read_index(out))
    obj = info["subsets"]["object"]
    assert obj["scenes"] == 2 and obj["images"] == 16 == info["total"]["images"] == info["frames"]
    assert obj["views_rejected"] > 0 and obj["view_candidates"] == 16 + obj["views_rejected"]
    assert obj["main_content"] == "Tabletop glassware" and obj["purpose"]
    assert json.loads((out / "dataset.json").read_text()) == info
    for s in range(2):
        scene = json.loads((out / f"object/s{s:06d}/scene.json").read_text())
        assert [r["frame"] for r in scene["views"]] == [f"object/s{s:06d}/v{v}" for v in range(8)]
        assert scene["world_seed"] == 14 + s


def test_frames_carry_the_recipe_and_glass(small_set):
    out, _ = small_set
    for path in read_index(out):
        rec = read_frame(path)
        m = rec.meta
        assert (m["renderer"], m["label_type"], m["subset"], m["world"]) == ("mujoco", "synthetic", "object",
                                                                           "tabletop_orbit")
        assert m["K"][0][0] == pytest.approx(focal_px(m["view_params"]["focal_mm"], 64, 48), rel=1e-9)
        assert (path / "world.xml").is_file() and rec.depth.dtype == np.float32
        assert rec.masks["transparent"].any()
        assert np.isfinite(rec.depth).all()  # indoors every ray hits something


def _ray_depth(model, data, T, K, width, height, mask):
    """z-depth of the first surface (glass included) by mj_ray through the mask's pixel centres."""
    rows, cols = np.nonzero(mask)
    rays = pixel_rays(K, width, height)[rows, cols]
    out, gid = np.empty(len(rows)), np.zeros(1, np.int32)
    groups = np.array([1, 1, 1, 0, 1, 1], np.uint8)
    for i, r in enumerate(rays):
        d = T[:3, :3] @ r
        dist = mujoco.mj_ray(model, data, T[:3, 3], d / np.linalg.norm(d), groups, 1, -1, gid)
        out[i] = dist / np.linalg.norm(r) if dist >= 0 else np.inf
    return out


def _check_glass_depth(frame_dir: Path, tol: float = 0.005, share: float = 0.9):
    rec = read_frame(frame_dir)
    model = mujoco.MjModel.from_xml_string((frame_dir / "world.xml").read_text())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    glass = rec.masks["transparent"]
    truth = _ray_depth(model, data, np.array(rec.meta["T_world_cam"]), rec.K, rec.depth.shape[1],
                       rec.depth.shape[0], glass)
    err = np.abs(rec.depth[glass] - truth)
    assert np.mean(err < tol) >= share, f"{frame_dir}: glass depth off, median error {np.median(err):.4f} m"


def test_depth_on_glassware_is_first_surface(small_set):
    out, _ = small_set
    for path in read_index(out)[::3]:
        _check_glass_depth(path)


def test_rerun_after_deleting_frames_is_identical(small_set, tmp_path):
    out, _ = small_set
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = _files(copy)
    for name in ("object/s000000/v3", "object/s000001/v0", "object/s000001/v7"):
        shutil.rmtree(copy / name)
    (copy / "object/s000001/scene.json").unlink()
    (copy / "dataset.json").unlink()
    generate_targeted(TargetedConfig(**SMALL), copy, progress=False)
    assert _files(copy) == before


def test_killed_run_resumes_to_the_same_files(small_set, tmp_path):
    out, _ = small_set
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "experiments.cli", "gen-targeted", "--subset", "object", "--scenes", "2",
           "--size", "64x48", "--renderer", "mujoco", "--seed", "14", "--out", str(tmp_path / "k")]
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(_frames_on_disk(tmp_path / "k")) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 3 <= len(_frames_on_disk(tmp_path / "k")) < 16, "kill the run midway"
    assert subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True).returncode == 0
    assert _files(tmp_path / "k") == _files(out)


def test_general_subset_views_glass_or_mirrors(tmp_path):
    info = generate_targeted(TargetedConfig(subset="general", scenes=1, width=64, height=48, renderer="mujoco"),
                             tmp_path / "g", progress=False)
    assert info["subsets"]["general"]["images"] == 8 and "object" not in info["subsets"]
    frames = [read_frame(p) for p in read_index(tmp_path / "g")]
    assert len(frames) == 8 and all(f.meta["world"] == "indoor_random" for f in frames)
    assert sum(f.masks["transparent"].any() or f.masks["mirror"].any() for f in frames) >= 6
    for f in frames:
        assert 23.44 <= f.meta["view_params"]["focal_mm"] <= 32.11


@pytest.mark.parametrize("argv, message", [
    (["--scenes", "0"], "scenes"),
    (["--subset", "tabletop"], "subset"),
    (["--renderer", "blender"], "renderer"),
    (["--size", "64x64"], "4:3"),
    (["--size", "1024x768"], "height"),
    (["--spp", "0"], "spp"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, message):
    code = main(["gen-targeted", "--renderer", "mujoco", "--out", str(tmp_path / "t")] + argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "t").exists()


def test_unwritable_out_and_other_config(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    for bad in (blocker, blocker / "set"):
        assert main(["gen-targeted", "--renderer", "mujoco", "--out", str(bad)]) == 2
        assert "not a directory" in capsys.readouterr().err.lower() and blocker.read_text() == "keep me"
    out = tmp_path / "set"
    generate_targeted(TargetedConfig(subset="object", scenes=1, views=1, width=64, height=48, renderer="mujoco"),
                      out, progress=False)
    assert main(["gen-targeted", "--renderer", "mujoco", "--scenes", "1", "--views", "1", "--size", "128x96",
                 "--out", str(out)]) == 2
    assert "another config" in capsys.readouterr().err


@pytest.mark.skipif(not HAS_MITSUBA, reason="needs mitsuba and sim/mitsuba_render.py")
def test_mitsuba_object_scene_has_clean_glass_depth(tmp_path):
    cfg = TargetedConfig(subset="object", scenes=1, width=64, height=48, spp=2, seed=3)
    info = generate_targeted(cfg, tmp_path / "m", progress=False)
    assert info["subsets"]["object"]["images"] == 8 == len(read_index(tmp_path / "m"))
    for path in read_index(tmp_path / "m"):
        rec = read_frame(path)
        assert rec.meta["renderer"] == "mitsuba" and rec.meta["spp"] == 2 and rec.masks["transparent"].any()
    for path in read_index(tmp_path / "m")[::4]:
        _check_glass_depth(path)
    before = _files(tmp_path / "m")  # a re-rendered view is bit-identical
    shutil.rmtree(tmp_path / "m/object/s000000/v5")
    generate_targeted(cfg, tmp_path / "m", progress=False)
    assert _files(tmp_path / "m") == before
