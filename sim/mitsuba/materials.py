"""MuJoCo materials as Mitsuba 3 BSDFs and textures, and colour conversions.

Materials by optical class (`geom_bsdf`): transparent -> `dielectric` (IOR 1.5)
for refracting solids (spheres, cylinders, glassware meshes, thick boxes) or
`thindielectric` for sheets (planes, boxes thinner than THIN_RATIO of their
next size: panes, table tops; decided in `sim.mitsuba.shapes`); mirror ->
`conductor`; specular -> `roughconductor`; opaque -> `diffuse`, or `roughplastic`
when the MuJoCo material is shiny. MuJoCo colours are display (sRGB) values and
are linearised; a 2D texture (the first face of a cube texture) becomes a linear
float bitmap (texture x rgba, `raw`) tiled by texrepeat (`Albedo`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim.mitsuba.variant import import_mitsuba
from worlds.optics import OPTICAL_CLASSES, geom_classes

GLASS_IOR = 1.5
SHINY = 0.25  # opaque materials with specular and shininess >= this become roughplastic
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)  # MuJoCo's geom rgba default


def srgb_to_linear(c) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c) -> np.ndarray:
    """Linear values -> sRGB-encoded in [0, 1] (clipped)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1.0 / 2.4) - 0.055)


def rgb_dict(value) -> dict:
    """A Mitsuba `rgb` texture / spectrum dict of the (linear) values."""
    return {"type": "rgb", "value": [float(v) for v in value]}


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Display rgba of a geom: its own rgba unless it is MuJoCo's default, then its material's."""
    rgba = np.asarray(model.geom_rgba[g], np.float32)
    mat = model.geom_matid[g]
    if mat >= 0 and np.array_equal(rgba, _DEFAULT_RGBA):
        rgba = np.asarray(model.mat_rgba[mat], np.float32)
    return rgba


def texture_id(model: mujoco.MjModel, g: int) -> int:
    """The 2D/cube colour texture a geom's material shows, -1 for none (or a skybox)."""
    mat = model.geom_matid[g]
    if mat < 0:
        return -1
    tex = int(model.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB])
    if tex >= 0 and model.tex_type[tex] == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
        return -1
    return tex


def texture_image(model: mujoco.MjModel, tex: int) -> np.ndarray:
    """(H, W, 3) float display colours in [0, 1] of a 2D texture (the first face of a cube one)."""
    w, h, nc = int(model.tex_width[tex]), int(model.tex_height[tex]), int(model.tex_nchannel[tex])
    data = model.tex_data[model.tex_adr[tex]:model.tex_adr[tex] + w * h * nc].reshape(h, w, nc)
    if model.tex_type[tex] == mujoco.mjtTexture.mjTEXTURE_CUBE and h >= 6 * w:
        data = data[:w]
    data = data[..., :3] if nc >= 3 else np.repeat(data[..., :1], 3, axis=2)
    return data.astype(np.float32) / 255.0


class Albedo:
    """Linear albedo of one geom: a constant rgb, or a bitmap texture with a UV scale."""

    def __init__(self, model: mujoco.MjModel, g: int, cache: dict):
        self.rgba = geom_rgba(model, g)
        self.tex = texture_id(model, g)
        mat = model.geom_matid[g]
        self.repeat = np.asarray(model.mat_texrepeat[mat], float) if mat >= 0 else np.ones(2)
        self.uniform = bool(model.mat_texuniform[mat]) if mat >= 0 else False
        self._model, self._cache = model, cache

    @property
    def textured(self) -> bool:
        return self.tex >= 0

    def texture(self, uv_scale=(1.0, 1.0)) -> dict:
        """Albedo as a Mitsuba texture dict (`rgb` or `bitmap`, `uv_scale` x texrepeat)."""
        if not self.textured:
            return rgb_dict(srgb_to_linear(self.rgba[:3]))
        mi = import_mitsuba()
        key = (self.tex, tuple(self.rgba[:3]))
        if key not in self._cache:
            image = srgb_to_linear(texture_image(self._model, self.tex) * self.rgba[:3])
            self._cache[key] = mi.Bitmap(np.ascontiguousarray(image, dtype=np.float32))
        scale = [float(self.repeat[0] * uv_scale[0]), float(self.repeat[1] * uv_scale[1])]
        return {"type": "bitmap", "bitmap": self._cache[key], "raw": True, "filter_type": "bilinear",
                "wrap_mode": "repeat", "to_uv": mi.ScalarTransform3f().scale(scale)}


def geom_bsdf(model: mujoco.MjModel, g: int, albedo: dict, sheet: bool = False) -> dict:
    """The Mitsuba BSDF of geom `g` by its optical class (see the module docstring).

    Args:
        albedo: the geom's linear albedo texture dict (`rgb` or `bitmap`).
        sheet: the shape is thin glass (`thindielectric`: no displacement, and the
            `volpath` integrator lets light through it), else a refracting solid.
    """
    cls = OPTICAL_CLASSES[int(geom_classes(model)[g])]
    rgba = geom_rgba(model, g)
    mat = model.geom_matid[g]
    specular = float(model.mat_specular[mat]) if mat >= 0 else 0.5
    shininess = float(model.mat_shininess[mat]) if mat >= 0 else 0.5
    roughness = float(model.mat_roughness[mat]) if mat >= 0 else 0.5
    if cls == "transparent":
        # MuJoCo blends glass colour over the background with its alpha, so the colour
        # a pane passes is 1 - alpha (1 - rgb); it is met twice (front and back face)
        passed = 1.0 - float(rgba[3]) * (1.0 - srgb_to_linear(rgba[:3]))
        tint = rgb_dict(np.sqrt(passed))
        if not sheet:
            return {"type": "dielectric", "int_ior": GLASS_IOR, "ext_ior": 1.0, "specular_transmittance": tint}
        return {"type": "thindielectric", "int_ior": GLASS_IOR, "ext_ior": 1.0, "specular_transmittance": tint}
    if cls == "mirror":
        return {"type": "conductor", "material": "none", "specular_reflectance": albedo}
    if cls == "specular":
        return {"type": "roughconductor", "material": "none", "distribution": "ggx",
                "alpha": float(np.clip(roughness, 0.02, 1.0)), "specular_reflectance": albedo}
    if specular >= SHINY and shininess >= SHINY:
        return {"type": "roughplastic", "distribution": "ggx", "alpha": 0.05 + 0.45 * (1.0 - shininess),
                "diffuse_reflectance": albedo, "specular_reflectance": specular}
    return {"type": "diffuse", "reflectance": albedo}


def set_bsdf(scene: dict, key: str, bsdf: dict) -> None:
    """Replace the BSDF of shape `key` (a plugin dict or an `mi.Mesh`) in a scene dict."""
    shape = scene[key]
    if isinstance(shape, dict):
        shape["bsdf"] = bsdf
    else:
        shape.set_bsdf(import_mitsuba().load_dict(bsdf))

