"""`Builder`: a thin wrapper over `mujoco.MjSpec` that gives every geom exactly one
optical class (geom `userdata=[class_index]`, group from GROUP_OF_CLASS), a name
"<element>/<part>", and a material drawn from seeded appearance ranges.

All geoms go on the world body (the world is static); they keep the default
contype/conaffinity so the robot collides with every one of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import mujoco
import numpy as np

from worlds.geometry import yaw_quat
from worlds.optics import CLASS_INDEX, GROUP_OF_CLASS, class_index


def _check_range(owner: str, name: str, lo_hi: tuple[float, float], lo: float, hi: float) -> None:
    a, b = lo_hi
    if not (lo <= a <= b <= hi):
        raise ValueError(f"{owner}.{name}={lo_hi!r}: need {lo} <= min <= max <= {hi}")


@dataclass(frozen=True)
class Appearance:
    """Ranges the appearance randomisation draws from (uniform unless stated).

    glass_alpha: rgba alpha of transparent geoms, inside (0, 0.995).
    glass_tint: how far each RGB channel of glass may drop below 1 (slight tint).
    n_lights: number of scene lights, castshadow off.
    light_intensity: diffuse brightness of each light.
    """

    glass_alpha: tuple[float, float] = (0.12, 0.35)
    glass_tint: tuple[float, float] = (0.08, 0.3)
    n_lights: tuple[int, int] = (1, 3)
    light_intensity: tuple[float, float] = (0.35, 0.7)

    def __post_init__(self) -> None:
        _check_range("Appearance", "glass_alpha", self.glass_alpha, 0.01, 0.99)
        _check_range("Appearance", "glass_tint", self.glass_tint, 0.0, 0.5)
        _check_range("Appearance", "n_lights", self.n_lights, 1, 3)
        _check_range("Appearance", "light_intensity", self.light_intensity, 0.05, 1.0)


def _r(x: float) -> float:
    """Round a sampled value so params and XML agree to the printed precision."""
    return round(float(x), 4)


class Builder:
    """Accumulates one world's spec and the randomised values that made it.

    Args:
        rng: the world's only source of randomness.
        appearance: ranges for glass, lights.
    """

    def __init__(self, rng: np.random.Generator, appearance: Appearance = Appearance()) -> None:
        self.rng = rng
        self.appearance = appearance
        self.spec = mujoco.MjSpec()
        self.spec.nuser_geom = 1
        self.spec.visual.global_.offwidth = 1280
        self.spec.visual.global_.offheight = 720
        self.spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
        self.spec.visual.headlight.diffuse = [0.3, 0.3, 0.3]
        self.spec.visual.headlight.specular = [0.1, 0.1, 0.1]
        self.params: dict = {"materials": {}, "lights": []}
        self._names: set[str] = set()

    # -- sampling helpers -------------------------------------------------
    def uniform(self, lo: float, hi: float) -> float:
        """One uniform draw, rounded to 4 decimals (what the XML stores)."""
        return _r(self.rng.uniform(lo, hi))

    def colour(self, lo: float = 0.15, hi: float = 0.9) -> list[float]:
        """Random RGB colour, each channel in [lo, hi]."""
        return [_r(v) for v in self.rng.uniform(lo, hi, size=3)]

    # -- materials ----------------------------------------------------------
    def material(self, name: str, rgba: Sequence[float], specular: float = 0.3,
                 shininess: float = 0.3, reflectance: float = 0.0, texture: str | None = None,
                 texrepeat: Sequence[float] = (1.0, 1.0), metallic: float = 0.0,
                 roughness: float = 0.8) -> str:
        """Add a material; returns its name. Its values go into params["materials"]."""
        mat = self.spec.add_material(name=name, rgba=list(rgba), specular=specular, shininess=shininess,
                                     reflectance=reflectance, texrepeat=list(texrepeat),
                                     metallic=metallic, roughness=roughness)
        if texture is not None:
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
            mat.texuniform = True
        self.params["materials"][name] = {"rgba": list(rgba), "specular": specular,
                                          "shininess": shininess, "reflectance": reflectance,
                                          "texture": texture}
        return name

    def textured(self, name: str, kind: str = "checker", scale: float = 1.0) -> str:
        """Opaque material with a random builtin texture (checker or gradient with marks)."""
        builtin = {"checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                   "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                   "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT}[kind]
        c1 = self.colour(0.2, 0.85)
        c2 = [_r(min(1.0, max(0.0, v + self.rng.uniform(-0.2, 0.2)))) for v in c1]
        mark = [mujoco.mjtMark.mjMARK_NONE, mujoco.mjtMark.mjMARK_EDGE][int(self.rng.integers(2))]
        self.spec.add_texture(name=f"{name}_tex", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=builtin,
                              width=128, height=128, rgb1=c1, rgb2=c2, mark=mark,
                              markrgb=self.colour(0.1, 0.6))
        rep = self.uniform(0.5, 2.0) * scale
        return self.material(name, [1.0, 1.0, 1.0, 1.0], specular=self.uniform(0.05, 0.4),
                             shininess=self.uniform(0.05, 0.5), texture=f"{name}_tex",
                             texrepeat=(_r(rep), _r(rep)))

    def plain(self, name: str, rgb: Sequence[float] | None = None) -> str:
        """Opaque untextured material of a random (or given) colour."""
        rgb = list(rgb) if rgb is not None else self.colour()
        return self.material(name, rgb + [1.0], specular=self.uniform(0.05, 0.4),
                             shininess=self.uniform(0.05, 0.5))

    def glass(self, name: str) -> str:
        """Transparent material: slight random tint, alpha in Appearance.glass_alpha,
        high specular/shininess (reflectance is never drawn on transparent geoms)."""
        a = self.appearance
        tint = self.rng.uniform(*a.glass_tint, size=3) * np.array([1.0, 0.45, 0.35])  # greenish-blue
        rgba = [_r(1.0 - tint[0]), _r(1.0 - tint[1]), _r(1.0 - tint[2]), self.uniform(*a.glass_alpha)]
        return self.material(name, rgba, specular=self.uniform(0.8, 1.0),
                             shininess=self.uniform(0.85, 1.0), metallic=0.0, roughness=0.02)

    def mirror(self, name: str) -> str:
        """Mirror material: near-white, reflectance ~0.9."""
        rgba = [_r(v) for v in self.rng.uniform(0.85, 0.95, size=3)] + [1.0]
        return self.material(name, rgba, specular=1.0, shininess=1.0,
                             reflectance=self.uniform(0.85, 0.95), metallic=1.0, roughness=0.0)

    def metal(self, name: str) -> str:
        """Specular metal: grey-ish base, high specular and shininess."""
        base = self.uniform(0.55, 0.9)
        rgba = [_r(base * v) for v in self.rng.uniform(0.9, 1.0, size=3)] + [1.0]
        return self.material(name, rgba, specular=self.uniform(0.8, 1.0),
                             shininess=self.uniform(0.7, 1.0), metallic=1.0, roughness=0.15)

    # -- geoms ----------------------------------------------------------------
    def _geom(self, name: str, cls: str, material: str, **kw) -> mujoco.MjsGeom:
        if "/" not in name:
            raise ValueError(f"geom name {name!r} must look like '<element>/<part>'")
        if name in self._names:
            raise ValueError(f"duplicate geom name {name!r}")
        self._names.add(name)
        mat_rgba = self.params["materials"][material]["rgba"]
        return self.spec.worldbody.add_geom(name=name, material=material, rgba=list(mat_rgba),
                                            userdata=[float(class_index(cls))],
                                            group=GROUP_OF_CLASS[cls], **kw)

    def box(self, name: str, center: Sequence[float], half: Sequence[float], cls: str,
            material: str, yaw: float = 0.0, quat: Sequence[float] | None = None) -> mujoco.MjsGeom:
        """Oriented box; `half` are half-sizes (m); orientation by yaw or a full quaternion."""
        return self._geom(name, cls, material, type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(center),
                          size=list(half), quat=list(quat) if quat is not None else yaw_quat(yaw))

    def cylinder(self, name: str, center: Sequence[float], radius: float, half_height: float,
                 cls: str, material: str) -> mujoco.MjsGeom:
        """Vertical cylinder centred at `center`."""
        return self._geom(name, cls, material, type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=list(center),
                          size=[radius, half_height, 0.0])

    def mesh(self, name: str, verts: np.ndarray, faces: np.ndarray, pos: Sequence[float],
             cls: str, material: str, yaw: float = 0.0) -> mujoco.MjsGeom:
        """Mesh geom from (V, 3) vertices and (F, 3) outward-wound triangles."""
        mesh_name = name.replace("/", "__")
        self.spec.add_mesh(name=mesh_name, uservert=np.asarray(verts, float).ravel().tolist(),
                           userface=np.asarray(faces, int).ravel().tolist())
        return self._geom(name, cls, material, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name,
                          pos=list(pos), quat=yaw_quat(yaw))

    # -- lights and camera ---------------------------------------------------
    def lights(self, xmin: float, xmax: float, ymin: float, ymax: float, height: float,
               max_lights: int | None = None) -> None:
        """1-3 ceiling lights (no shadows) over the rectangle: the first directional
        and tilted (so glass shows highlights), the others point lights."""
        lo, hi = self.appearance.n_lights
        hi = min(hi, max_lights) if max_lights is not None else hi
        for i in range(int(self.rng.integers(lo, max(lo, hi) + 1))):
            pos = [self.uniform(xmin, xmax), self.uniform(ymin, ymax), _r(height - 0.1)]
            level = self.uniform(*self.appearance.light_intensity)
            warm = self.uniform(-0.08, 0.08)
            diffuse = [_r(level * (1 + warm)), _r(level), _r(level * (1 - warm))]
            tilt = [self.uniform(-0.6, 0.6), self.uniform(-0.6, 0.6), -1.0]
            self.spec.worldbody.add_light(name=f"light{i}", pos=pos, dir=tilt, diffuse=diffuse,
                                          specular=[0.5, 0.5, 0.5], castshadow=False,
                                          type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
                                          if i == 0 else mujoco.mjtLightType.mjLIGHT_POINT)
            self.params["lights"].append({"pos": pos, "dir": tilt, "diffuse": diffuse})

    def spot(self, name: str, pos: Sequence[float], target: Sequence[float]) -> None:
        """A focus spot light (no shadows) from `pos` toward `target`."""
        d = (np.asarray(target, float) - np.asarray(pos, float)).tolist()
        level = self.uniform(*self.appearance.light_intensity)
        self.spec.worldbody.add_light(name=name, pos=list(pos), dir=d, diffuse=[level] * 3,
                                      specular=[0.6, 0.6, 0.6], castshadow=False, cutoff=45.0,
                                      type=mujoco.mjtLightType.mjLIGHT_SPOT)
        self.params["lights"].append({"pos": list(pos), "dir": d, "diffuse": [level] * 3, "spot": True})

    def finish(self) -> tuple[mujoco.MjSpec, mujoco.MjModel, str]:
        """Add the `view` camera, compile, and return (spec, model, xml)."""
        self.spec.worldbody.add_camera(name="view", pos=[0.0, 0.0, 1.0], fovy=58.0)
        model = self.spec.compile()
        return self.spec, model, self.spec.to_xml()


__all__ = ["Appearance", "Builder", "CLASS_INDEX"]
