"""Tabletop glassware as revolved meshes: cups, wine glasses, bottles.

Each object is a closed, watertight, outward-wound solid with real wall
thickness (outer skin, rim, inner skin, solid bottom), so a path tracer can
render it as a dielectric. Profiles are (r, z) polylines in metres that start
and end on the axis (r = 0); z = 0 is the object's base.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

GlassKind = Literal["cup", "wine_glass", "bottle"]


def revolve(profile: np.ndarray, n_seg: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Revolve a closed (r, z) profile about +z.

    Args:
        profile: (P, 2) points; the first and last have r == 0; traversed so the
            solid lies to its left (bottom centre -> outside -> rim -> inside).
        n_seg: segments around the axis.

    Returns:
        verts (V, 3) float64 metres, faces (F, 3) int, outward winding.
    """
    profile = np.asarray(profile, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or profile[0, 0] != 0 or profile[-1, 0] != 0:
        raise ValueError("revolve: profile must be (P, 2) starting and ending on the axis (r = 0)")
    theta = 2 * math.pi * np.arange(n_seg) / n_seg
    verts, index = [], []
    for r, z in profile:
        if r <= 0.0:
            index.append([len(verts)] * n_seg)
            verts.append((0.0, 0.0, z))
        else:
            index.append(list(range(len(verts), len(verts) + n_seg)))
            verts.extend((r * math.cos(t), r * math.sin(t), z) for t in theta)
    faces = []
    for i in range(len(profile) - 1):
        for j in range(n_seg):
            k = (j + 1) % n_seg
            a, b, c, d = index[i][j], index[i + 1][j], index[i + 1][k], index[i][k]
            for tri in ((a, c, b), (a, d, c)):
                if len(set(tri)) == 3:
                    faces.append(tri)
    return np.array(verts), np.array(faces, dtype=np.int64)


def signed_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a triangle mesh (positive for outward winding), m^3."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def cup_profile(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Tapered tumbler: radius 3.5-4.5 cm, height 8-12 cm, wall 2-4 mm."""
    R, H = rng.uniform(0.035, 0.045), rng.uniform(0.08, 0.12)
    t, tb = rng.uniform(0.002, 0.004), rng.uniform(0.006, 0.012)
    Rb = R * rng.uniform(0.78, 0.95)
    prof = [(0, 0), (Rb - 0.003, 0), (Rb, 0.003), (R, H), (R - t, H), (Rb - t, tb), (0, tb)]
    return np.array(prof), {"radius": R, "height": H, "wall": t}


def wine_glass_profile(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Foot, stem and bowl: bowl radius 3.5-4.5 cm, total height ~15-21 cm, wall 1.5-2.5 mm."""
    Rf, tf = rng.uniform(0.03, 0.04), 0.004
    rs, hs = rng.uniform(0.0035, 0.005), rng.uniform(0.06, 0.09)
    Rb, hb = rng.uniform(0.035, 0.045), rng.uniform(0.08, 0.11)
    Rr, t = Rb * rng.uniform(0.75, 0.92), rng.uniform(0.0015, 0.0025)
    u = np.linspace(0.0, 1.0, 14)
    belly = 0.65
    r_out = np.where(u <= belly, Rb * np.sin(0.5 * math.pi * u / belly), Rb + (Rr - Rb) * (u - belly) / (1 - belly))
    r_out = np.maximum(r_out, rs)
    z_out = hs + hb * u
    outer = [(0, 0), (Rf, 0), (Rf, tf), (rs, tf + 0.008)] + list(zip(r_out, z_out))
    inner_u = u[::-1]
    inner_u = inner_u[hb * inner_u >= 0.014]
    r_in = np.interp(inner_u, u, r_out) - t
    inner = [(max(r, 0.001), hs + hb * v) for r, v in zip(r_in, inner_u)] + [(0, hs + 0.010)]
    return np.array(outer + inner), {"radius": max(Rb, Rf), "height": hs + hb, "wall": t}


def bottle_profile(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Bottle with shoulder and open neck: radius 3-4 cm, height ~22-34 cm, wall 3 mm."""
    R, Hb = rng.uniform(0.03, 0.04), rng.uniform(0.15, 0.22)
    hs, rn, hn = rng.uniform(0.03, 0.05), rng.uniform(0.011, 0.014), rng.uniform(0.04, 0.07)
    t, tb = 0.003, 0.008
    s = np.linspace(0, 1, 6)[1:]
    shoulder = [(R + (rn - R) * (1 - math.cos(math.pi * v)) / 2, Hb + hs * v) for v in s]
    top = Hb + hs + hn
    outer = [(0, 0), (R - 0.004, 0), (R, 0.004), (R, Hb)] + shoulder + [(rn, top)]
    inner = [(rn - t, top)] + [(r - t, z) for r, z in shoulder[::-1]] + [(R - t, tb + 0.004), (R - t - 0.004, tb), (0, tb)]
    return np.array(outer + inner), {"radius": R, "height": top, "wall": t}


PROFILES = {"cup": cup_profile, "wine_glass": wine_glass_profile, "bottle": bottle_profile}


def make_glassware(kind: GlassKind, rng: np.random.Generator,
                   n_seg: int = 24) -> tuple[np.ndarray, np.ndarray, dict]:
    """Random glassware mesh of `kind`; returns (verts, faces, dims in metres)."""
    try:
        profile_fn = PROFILES[kind]
    except KeyError:
        raise ValueError(f"unknown glassware kind {kind!r}; expected one of {sorted(PROFILES)}") from None
    profile, dims = profile_fn(rng)
    verts, faces = revolve(profile, n_seg)
    return verts, faces, {k: round(float(v), 4) for k, v in dims.items()}


def place_glassware(b, prefix: str, center: tuple[float, float], half: tuple[float, float],
                    top_z: float, counts: dict[str, int], spacing: float = 0.12,
                    max_tries: int = 2000) -> list[dict]:
    """Scatter glassware on a horizontal surface with centre spacing >= `spacing`.

    Args:
        b: the worlds.builder.Builder.
        prefix: element name prefix; object k is named f"{prefix}{k}/body".
        center, half: surface rectangle centre and half-extent (m); objects stay inside.
        top_z: surface height (m); objects stand on it.
        counts: {"cup": n, "wine_glass": n, "bottle": n}.

    Returns:
        One dict per object: name, kind, x, y, radius, height.

    Raises:
        ValueError: if the objects do not fit.
    """
    rng = b.rng
    kinds = [k for k in ("cup", "wine_glass", "bottle") for _ in range(counts.get(k, 0))]
    placed: list[dict] = []
    for i, kind in enumerate(kinds):
        verts, faces, dims = make_glassware(kind, rng)
        r = dims["radius"]
        for _ in range(max_tries):
            x = center[0] + rng.uniform(-half[0] + r + 0.01, half[0] - r - 0.01)
            y = center[1] + rng.uniform(-half[1] + r + 0.01, half[1] - r - 0.01)
            if all(math.hypot(x - p["x"], y - p["y"]) >= max(spacing, r + p["radius"] + 0.01) for p in placed):
                break
        else:
            raise ValueError(f"place_glassware: {len(kinds)} objects do not fit on a "
                             f"{2 * half[0]:.2f} x {2 * half[1]:.2f} m surface")
        name = f"{prefix}{i}/body"
        mat = b.glass(f"{prefix}{i}_glass")
        b.mesh(name, verts, faces, (round(x, 4), round(y, 4), round(top_z + 0.0005, 4)), "transparent", mat)
        placed.append({"name": name, "kind": kind, "x": round(float(x), 4), "y": round(float(y), 4), **dims})
    return placed
