"""Geometry: intrinsics, depth <-> points round trip, normals, focal/shift recovery (numpy + torch)."""

import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from optigeo import geometry as G
from optigeo import torch_geometry as TG


def _scene_depth(h: int = 48, w: int = 64) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    d = 2.0 + 0.4 * np.sin(xx / 9.0) + 0.02 * yy
    d[10:25, 20:40] = 1.1
    return d.astype(np.float32)


def test_intrinsics_from_fov():
    K = G.intrinsics_from_fov(640, 480, fov_x_deg=90.0)
    assert K[0, 0] == pytest.approx(320.0) and K[1, 1] == pytest.approx(320.0)
    assert (K[0, 2], K[1, 2]) == (320.0, 240.0)
    fx, fy = G.fov_from_intrinsics(K, 640, 480)
    assert fx == pytest.approx(90.0)
    assert fy == pytest.approx(math.degrees(2 * math.atan(240 / 320)))
    with pytest.raises(ValueError, match="fov"):
        G.intrinsics_from_fov(640, 480, fov_x_deg=180.0)
    with pytest.raises(ValueError, match="exactly one"):
        G.intrinsics_from_fov(640, 480)


def test_depth_points_depth_round_trip_exact_and_invalid_is_inf():
    d = _scene_depth()
    d[0, 0], d[0, 1], d[0, 2] = 0.0, np.inf, np.nan
    K = G.intrinsics_from_fov(64, 48, fov_x_deg=70)
    P = G.depth_to_points(d, K)
    back = G.points_to_depth(P)
    ok = np.isfinite(d) & (d > 0)
    assert np.array_equal(back[ok], d[ok])
    assert np.isinf(P[~ok]).all() and np.isinf(back[~ok]).all()
    assert P.dtype == np.float32


def test_pixel_centres_project_to_half_integers():
    K = G.intrinsics_from_fov(8, 6, fov_y_deg=50)
    P = G.depth_to_points(np.full((6, 8), 3.0), K)
    uv = G.project_points(P, K)
    assert np.allclose(uv[2, 5], [5.5, 2.5])
    assert np.allclose(P[..., 0][:, 3], -P[..., 0][:, 4])  # cx = 4.0 sits between columns 3 and 4


def test_torch_depth_to_points_matches_numpy():
    d = _scene_depth()
    d[3, 3] = 0
    K = G.intrinsics_from_fov(64, 48, fov_x_deg=70)
    Pn = G.depth_to_points(d, K)
    Pt = TG.depth_to_points(torch.tensor(d)[None], torch.tensor(K, dtype=torch.float32))[0].numpy()
    assert np.array_equal(np.isinf(Pn), np.isinf(Pt))
    fin = np.isfinite(Pn)
    assert np.allclose(Pn[fin], Pt[fin], rtol=1e-6, atol=1e-6)
    assert np.array_equal(TG.points_to_depth(torch.tensor(Pt)[None])[0].numpy()[fin[..., 2]], d[fin[..., 2]])


def test_normals_of_tilted_plane():
    K = G.intrinsics_from_fov(40, 30, fov_x_deg=60)
    n_true = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    u, v = G.pixel_grid(30, 40)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    depth = -2.0 / (rays @ n_true)          # plane n . X = 2 (facing the camera)
    n, valid = G.normals_from_points(G.depth_to_points(depth, K))
    assert valid[1:-1, 1:-1].all() and not valid[0].any()
    assert np.allclose(n[valid], n_true, atol=1e-9)


@pytest.mark.parametrize("fov", [40.0, 60.0, 90.0])
def test_focal_shift_recovery_from_affine_points(fov):
    h, w = 48, 64
    K = G.intrinsics_from_fov(w, h, fov_x_deg=fov)
    P = G.depth_to_points(_scene_depth(h, w), K).astype(np.float64)
    rng = np.random.default_rng(0)
    affine = 0.37 * P + np.array([0.0, 0.0, 1.9])
    affine = affine + rng.normal(0, 1e-4, affine.shape)
    f, shift = G.recover_focal_shift(affine)
    assert abs(f / K[0, 0] - 1) < 0.01 and shift == pytest.approx(-1.9, abs=0.02)
    ft, st = TG.recover_focal_shift(torch.tensor(affine)[None])
    assert abs(float(ft[0]) / K[0, 0] - 1) < 0.01 and float(st[0]) == pytest.approx(-1.9, abs=0.02)


def test_focal_recovery_needs_points():
    with pytest.raises(ValueError, match="valid points"):
        G.recover_focal_shift(np.full((4, 4, 3), np.inf))


def test_numpy_modules_import_without_torch():
    code = ("import sys; sys.modules['torch'] = None\n"
            "import optigeo.geometry, optigeo.alignment, optigeo.metrics\n"
            "assert 'torch' not in [m for m in sys.modules if sys.modules[m] is not None]")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=str(__import__('pathlib').Path(__file__).parents[1]))
