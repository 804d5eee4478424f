"""The IR world an active-stereo camera sees, rendered with Mitsuba.

Starting from the converted world (`sim.mitsuba.scene.scene_dict`, no lights):
- every opaque geom becomes a grey diffuse reflector with its NIR albedo
  (`ir_albedo`: a compressed map of the visible luminance. NIR reflectance is not
  the visible colour - most dyes are transparent in NIR, so indoor paints, wood
  and fabric reflect 0.3-0.9 and differ less than in the visible; a map of the
  luminance keeps dark things somewhat darker without inventing a random value);
  glass keeps its dielectric (thin sheets for planes), mirrors their conductor,
  specular metal its rough conductor;
- the dot projector (a Mitsuba `projector` emitter midway between the imagers, as
  on a D435, looking along the left imager's axis) lights the scene, plus a weak,
  uniform ambient IR irradiance added by the integrator;
- `ir_direct` (`sim.sensors.ir_integrator`) renders it: specular chains, then the
  direct light at the first diffuse surface, shadow rays passing glass.
"""

from __future__ import annotations

import math

import numpy as np

from sim.mitsuba.scene import (geom_rgba, load_scene, mitsuba_camera_to_world, scene_dict, sensor_dict, set_bsdf,
                               srgb_to_linear, texture_id, texture_image)
from worlds.optics import CLASS_INDEX, geom_classes

_OPAQUE = CLASS_INDEX["opaque"]


def ir_albedo(model, lo: float, hi: float) -> np.ndarray:
    """(ngeom,) NIR albedo lo + (hi - lo) * Y, Y the linear (Rec. 709) luminance of each
    geom's visible colour (rgba times its texture's mean, when it has one)."""
    lum_w = np.array([0.2126, 0.7152, 0.0722])
    textures: dict[int, float] = {}
    out = np.empty(model.ngeom)
    for g in range(model.ngeom):
        y = float(srgb_to_linear(geom_rgba(model, g)[:3]) @ lum_w)
        tex = texture_id(model, g)
        if tex >= 0:
            if tex not in textures:
                textures[tex] = float(np.mean(srgb_to_linear(texture_image(model, tex)) @ lum_w))
            y *= textures[tex]
        out[g] = lo + (hi - lo) * min(max(y, 0.0), 1.0)
    return out


def projector_dict(baseline: float, hfov_deg: float, T_world_cam: np.ndarray, pattern: np.ndarray,
                   power: float) -> dict:
    """The dot projector: a Mitsuba `projector` at baseline / 2 along the left imager's
    +x, looking along its optical axis, the smooth dot bitmap filtered bilinearly.
    Measured: a texel of value v gives irradiance pi * power * v at 1 m on its axis."""
    import mitsuba as mi

    T = np.array(T_world_cam, dtype=np.float64)
    T[:3, 3] = T[:3, 3] + 0.5 * baseline * T[:3, 0]
    rgb = np.repeat(np.ascontiguousarray(pattern, dtype=np.float32)[..., None], 3, axis=2)
    return {"type": "projector", "to_world": mi.ScalarTransform4f(mitsuba_camera_to_world(T).tolist()),
            "fov": float(hfov_deg), "scale": float(power),
            "irradiance": {"type": "bitmap", "bitmap": mi.Bitmap(rgb), "raw": True, "filter_type": "bilinear"}}


def ir_sensor(T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int, spp: int) -> dict:
    """An IR imager: the converter's exact-K camera with stratified (multi-jitter) samples,
    which integrate the dots' pixel coverage with less noise than independent ones."""
    sensor = sensor_dict(T_world_cam, K, width, height, spp=spp)
    sensor["sampler"] = {"type": "multijitter", "sample_count": int(spp)}
    return sensor


def ir_scene(model, data, cfg, T_left: np.ndarray, T_right: np.ndarray, K: np.ndarray, width: int,
             height: int, pattern: np.ndarray):
    """Load the IR scene with both imagers.

    Args:
        model, data: the compiled world and its state.
        cfg: an `ActiveStereoConfig`.
        T_left, T_right: (4, 4) OpenCV poses of the imagers; K, width, height: theirs.
        pattern: (H, W) float32 dot bitmap in [0, 1].
    Returns:
        (mitsuba Scene, left Sensor, right Sensor).
    """
    from sim.sensors.ir_integrator import register  # imports mitsuba and drjit

    converted = scene_dict(model, data, T_left, K, width, height, spp=cfg.spp, max_depth=cfg.max_bounces,
                           lights=False)
    scene = converted.scene
    classes = geom_classes(model)
    albedo = ir_albedo(model, cfg.ir_albedo_min, cfg.ir_albedo_max)
    keys = [k for k in scene if k.startswith("geom")]
    for key, g in zip(keys, converted.shape_geoms):
        if classes[g] == _OPAQUE:
            set_bsdf(scene, key, {"type": "diffuse", "reflectance": {"type": "rgb", "value": float(albedo[g])}})

    power = 1.0
    projector = projector_dict(cfg.baseline, cfg.projector_hfov_deg, T_left, pattern, power)
    # ambient: `cfg.ambient` x the projector's mean irradiance at 1 m (pi * power * mean texel)
    ambient = cfg.ambient * math.pi * power * float(pattern.mean())
    scene["integrator"] = {"type": register(), "max_depth": cfg.max_bounces, "ambient": ambient,
                           "glass_scatter": cfg.glass_scatter}
    scene["sensor"] = ir_sensor(T_left, K, width, height, cfg.spp)
    scene["sensor_right"] = ir_sensor(T_right, K, width, height, cfg.spp)
    scene["ir_projector"] = projector
    loaded = load_scene(converted)
    sensors = {s.id(): s for s in loaded.sensors()}
    return loaded, sensors["sensor"], sensors["sensor_right"]
