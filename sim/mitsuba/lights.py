"""Mitsuba 3 emitters for a MuJoCo world's lights (`light_dicts`).

MuJoCo lights are unshadowed and unattenuated, Mitsuba's physical. A light of
diffuse level c gives the irradiance of MuJoCo's level c at LIGHT_REFERENCE_M;
under a roof, directional and point lights become wide downward spots; outdoors
a directional light is a sun. The emitters' scene keys start with EMITTER_KEYS.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sim.mitsuba.materials import rgb_dict
from sim.mitsuba.variant import import_mitsuba
from worlds.optics import GROUP_ROBOT

EMITTER_KEYS = ("environment", "headlight", "light")
LIGHT_REFERENCE_M = 2.0  # a MuJoCo light's level is matched at this distance
ENVIRONMENT_RADIANCE = 0.03  # dim constant emitter, so open scenes are never black
HEADLIGHT_GAIN = 0.5  # the path tracer adds indirect light MuJoCo lacks; half keeps exposure close to MuJoCo
CEILING_SPOT_DEG = 80.0  # cutoff of the downward spot standing in for a light under a roof


def _look_at(origin: np.ndarray, direction: np.ndarray):
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    mi = import_mitsuba()
    return mi.ScalarTransform4f().look_at(origin=origin.tolist(), target=(origin + d).tolist(), up=up.tolist())


def _under_roof(model: mujoco.MjModel, data: mujoco.MjData, pos: np.ndarray) -> bool:
    """True when a geom (a ceiling) is straight above `pos`."""
    groups = np.ones(6, np.uint8)
    groups[GROUP_ROBOT] = 0
    gid = np.empty(1, np.int32)
    return mujoco.mj_ray(model, data, np.asarray(pos, float), np.array([0.0, 0.0, 1.0]), groups, 1, -1, gid) >= 0


def _view_distance(model: mujoco.MjModel, data: mujoco.MjData, T_world_cam: np.ndarray) -> float:
    """Median distance (m) to what a 7x5 fan of rays around the optical axis hits, in 0.3..10."""
    T = np.asarray(T_world_cam, float)
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, 7), np.linspace(-0.3, 0.3, 5))
    dirs = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1) @ T[:3, :3].T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    groups = np.ones(6, np.uint8)
    groups[GROUP_ROBOT] = 0
    gid = np.empty(len(dirs), np.int32)
    dist = np.empty(len(dirs))
    mujoco.mj_multiRay(model, data, T[:3, 3].copy(), dirs.ravel(), groups, 1, -1, gid, dist, None, len(dirs), 1e3)
    hits = dist[gid >= 0]
    return float(np.clip(np.median(hits), 0.3, 10.0)) if hits.size else LIGHT_REFERENCE_M


def _spot(pos: np.ndarray, direction: np.ndarray, cutoff_deg: float, intensity) -> dict:
    return {"type": "spot", "to_world": _look_at(pos, direction), "cutoff_angle": cutoff_deg,
            "beam_width": 0.75 * cutoff_deg, "intensity": rgb_dict(intensity)}


def light_dicts(model: mujoco.MjModel, data: mujoco.MjData, T_world_cam: np.ndarray) -> dict[str, dict]:
    """Emitters for the MuJoCo lights, the headlight and a dim environment.

    Point and spot lights become `point` and `spot` emitters whose irradiance at
    `LIGHT_REFERENCE_M` equals pi x the MuJoCo diffuse level (MuJoCo's shading at
    normal incidence). The headlight (ambient + diffuse) is a point light at the
    camera matched at the view's median distance. Under a roof, directional and point lights become a wide
    downward spot (`CEILING_SPOT_DEG`) instead: a Mitsuba sun would be blocked by
    the ceiling, and an omnidirectional light just under a ceiling paints a hot
    spot on it that turns every indirect bounce into a firefly. Outdoors a
    directional light is a `directional` sun with irradiance pi x level.
    """
    point_scale = math.pi * LIGHT_REFERENCE_M ** 2
    out: dict[str, dict] = {"environment": {"type": "constant", "radiance": rgb_dict([ENVIRONMENT_RADIANCE] * 3)}}
    head = model.vis.headlight
    if head.active:
        # matched at the view's typical distance, so close-up views are not blown out
        level = HEADLIGHT_GAIN * (np.asarray(head.diffuse) + np.asarray(head.ambient))
        reach = _view_distance(model, data, T_world_cam)
        out["headlight"] = {"type": "point", "position": np.asarray(T_world_cam)[:3, 3].tolist(),
                            "intensity": rgb_dict(level * math.pi * reach ** 2)}
    L = mujoco.mjtLightType
    for i in range(model.nlight):
        if not model.light_active[i]:
            continue
        pos, direction = np.array(data.light_xpos[i]), np.array(data.light_xdir[i])
        level = np.asarray(model.light_diffuse[i], float)
        kind = int(model.light_type[i])
        if kind == L.mjLIGHT_SPOT:
            cutoff = float(np.clip(model.light_cutoff[i], 1.0, 89.0))
            out[f"light{i}"] = _spot(pos, direction, cutoff, level * point_scale)
        elif kind in (L.mjLIGHT_POINT, L.mjLIGHT_DIRECTIONAL) and _under_roof(model, data, pos):
            out[f"light{i}"] = _spot(pos, direction, CEILING_SPOT_DEG, level * point_scale)
        elif kind == L.mjLIGHT_POINT:
            out[f"light{i}"] = {"type": "point", "position": pos.tolist(), "intensity": rgb_dict(level * point_scale)}
        elif kind == L.mjLIGHT_DIRECTIONAL:
            d = direction / np.linalg.norm(direction)
            out[f"light{i}"] = {"type": "directional", "direction": d.tolist(), "irradiance": rgb_dict(level * math.pi)}
        # image lights (mjLIGHT_IMAGE) have no counterpart here and are skipped
    return out
