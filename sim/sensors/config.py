"""Every parameter of a depth-sensor model in one frozen, validated dataclass.

Angles are incidence angles between the pixel ray and the surface normal
(0 = the surface faces the camera, 90 deg = grazing). Probabilities are per
pixel; glass, mirror and specular outcomes are drawn from a spatially smooth
random field so failures come in blobs (`blob_px`), as on real sensors.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, fields
from typing import Literal, NamedTuple

SensorKind = Literal["stereo", "tof", "ideal"]
SENSOR_KINDS: tuple[str, ...] = ("stereo", "tof", "ideal")


class Bound(NamedTuple):
    """A numeric field's allowed range: lo..hi, lo excluded when lo_open; integer fields
    must hold an int."""

    lo: float
    hi: float
    lo_open: bool = False
    integer: bool = False


class ConfigFields:
    """What every sensor config dataclass shares: its parameters as JSON, its field
    names, copies with fields replaced, and the checks of its preset name and bounds."""

    def _check_fields(self, bounds: dict[str, Bound]) -> None:
        """ValueError naming the first bad field: an empty preset name, a value that is
        not a number (an int for integer fields) or outside its bound, or
        min_range >= max_range."""
        name = type(self).__name__
        if not isinstance(self.preset, str) or not self.preset:
            raise ValueError(f"{name}.preset must be a non-empty string, got {self.preset!r}")
        for field, (lo, hi, lo_open, integer) in bounds.items():
            value = getattr(self, field)
            kind = int if integer else (int, float)
            if isinstance(value, bool) or not isinstance(value, kind) or (not integer and math.isnan(value)):
                raise ValueError(f"{name}.{field}={value!r} is not {'an integer' if integer else 'a number'}")
            if (value <= lo if lo_open else value < lo) or value > hi:
                raise ValueError(f"{name}.{field}={value!r} outside the allowed range "
                                 f"{'(' if lo_open else '['}{lo}, {hi}]")
        if self.min_range >= self.max_range:
            raise ValueError(f"{name}.min_range={self.min_range!r} must be below max_range={self.max_range!r}")

    def to_dict(self) -> dict:
        """Every parameter, JSON-serialisable (inf written as the string "inf")."""
        return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in asdict(self).items()}

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def replaced(self, **overrides):
        """A copy with some fields replaced (validated again); ValueError listing the
        valid fields when one is unknown."""
        name = type(self).__name__
        unknown = sorted(set(overrides) - set(self.field_names()))
        if unknown:
            raise ValueError(f"unknown {name} field(s) {unknown}; valid fields: {list(self.field_names())}")
        return dataclasses.replace(self, **{k: _like(getattr(self, k), v) for k, v in overrides.items()})


def _like(current, value):
    """`value` as the field's number type where that loses nothing: CLI overrides
    arrive as floats (`--set spp=8`) and integer fields want ints; 0 for a float field
    is stored as 0.0."""
    if isinstance(value, bool) or isinstance(current, bool):
        return value
    if isinstance(current, int) and isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(current, float) and isinstance(value, int):
        return float(value)
    return value


@dataclass(frozen=True)
class SensorConfig(ConfigFields):
    """A depth sensor. Units: metres, pixels (of the rendered frame), degrees.

    Attributes:
        preset: name this config was made from (meta.json provenance).
        kind: "stereo" (active IR stereo, RealSense), "tof" (AMCW time of flight,
            Azure Kinect) or "ideal" (ground truth: first-surface depth, +inf -> 0).
        min_range: measured depths below this are dropped (m; D435 min-Z 0.28).
        max_range: measured depths above this are dropped (m; may be inf).
        baseline: stereo baseline B (m); sets noise, quantisation and occlusion.
        subpixel_std: stereo disparity noise s (px at the matching resolution);
            sigma_z = z^2 s / (f_match B).
        disparity_step: stereo disparity quantisation step (px at the matching
            resolution, 0 = none).
        matching_width: image width (px) at which the stereo matcher runs (the
            native depth mode, e.g. 848 or 1280 on a D435); its focal
            f_match = fx * matching_width / frame width sets noise and
            quantisation. 0 = the rendered frame's width.
        match_window_px: correlation window of the matcher (px at the matching
            resolution). Disparity noise is correlated over half a window, and
            glass pixels within half a window of a glass edge see that edge.
        occlusion_holes: drop pixels the second (right) imager cannot see and
            the left band where the disparity runs off the image (stereo).
        tof_noise_a: ToF axial noise constant term (m), Nguyen et al. 2012 law
            sigma = a + b (z - z0)^2 + c / sqrt(z) * theta^2 / (pi/2 - theta)^2.
        tof_noise_b: ToF axial noise quadratic term (m^-1).
        tof_noise_z0: depth of least ToF noise z0 (m).
        grazing_noise: the angle term c of that law (m^1.5), used by both kinds.
        depth_unit: output quantisation step (m, 0 = none; RealSense 0.001).
        lateral_jitter_px: std of the lateral position noise of depth edges (px).
        edge_jump_rel: a neighbour depth jump above this fraction of the depth
            is a discontinuity (flying pixels, jitter, multipath).
        flying_prob: chance a pixel at a discontinuity reports a depth between
            the foreground and background surfaces.
        multipath_gain: ToF multipath bias per metre of local concavity
            (z - local mean depth), positive = measured too far.
        multipath_max: cap of the multipath bias (m).
        signal_range: depth at which a fronto-parallel surface's return is weak
            enough to be dropped with chance 1/e; p_drop = exp(-(cos(theta)
            (signal_range / z)^2)^2). inf disables low-signal dropout.
        opaque_dropout_prob: chance an opaque pixel has no return regardless of
            texture or angle (absorbing material, matcher failure), in blobs.
        opaque_textureless_prob: extra dropout chance on an opaque surface with no
            passive texture (white wall, satin sheet: the projected pattern alone
            is washed out), falling as exp(-(c / texture_contrast)^2) with the
            local grey-level std c of the RGB frame inside the matching window.
        texture_contrast: grey-level std (0-1) at which that extra chance has
            fallen to 1/e.
        projector_range: depth (m) beyond which the projected pattern no longer
            textures a surface; the textureless chance scales as min(1, (z / it)^2).
        opaque_grazing_deg: opaque surfaces beyond this incidence lose their
            return progressively (all of it at 90 deg): stretched pattern, weak
            signal. 90 disables.
        blob_px: correlation length of the smooth random field (px).
        glass_ior: refractive index of glass for the Fresnel reflectance.
        glass_surface_prob: chance of a return from the glass surface itself at
            normal incidence; scaled by R(theta)/R(0) and the specular lobe.
        glass_specular_lobe_deg: width of that specular lobe (deg, Gaussian).
        glass_leak_prob: chance the return comes from the surface behind the
            glass at normal incidence; scaled by the two-interface Fresnel
            transmission T(theta)^2 / T(0)^2. The remainder is dropout.
        glass_edge_prob: chance a glass pixel within half a correlation window of
            a glass edge (silhouette, rim, a depth jump inside the glass) returns
            the glass surface: the window holds the edge's texture, which wins
            the match over the background seen through the glass.
        glass_edge_contrast: texture weight kappa of a glass edge, relative to the
            background seen through the glass, in the matcher's window. A leak
            return at distance d from an edge gets the disparity blend
            (1 - b) disp_glass + b disp_behind, b = 1 / (1 + kappa max(0, 1 - d / (W/2))),
            W the window in rendered px. 0 = pure leakage.
        glass_edge_range: glass depth (m) beyond which both edge terms fade: the
            edge's weak IR return (projector light scattered by the rim or the
            pane's border) falls with distance until the background seen through
            the glass wins the match. glass_edge_prob and glass_edge_contrast are
            scaled by min(1, (glass_edge_range / z) ** glass_edge_falloff) at glass
            depth z. inf = no fading.
        glass_edge_falloff: the exponent of that fading.
        glass_grazing_deg: above this incidence the glass silhouette returns
            nothing (the pattern is refracted away).
        mirror_virtual_prob: chance a mirror pixel returns the virtual depth
            behind the mirror (the rest is dropout).
        specular_lobe_deg: specular metal pixels inside this incidence angle are
            saturated by the projector highlight and dropped.
        specular_grazing_deg: specular metal pixels beyond this angle are dropped.
        specular_dropout_prob: chance a specular pixel between the two is dropped.
    """

    preset: str = "custom"
    kind: SensorKind = "stereo"
    min_range: float = 0.28
    max_range: float = 10.0
    baseline: float = 0.05
    subpixel_std: float = 0.08
    disparity_step: float = 1.0 / 32.0
    matching_width: float = 0.0
    match_window_px: float = 9.0
    occlusion_holes: bool = True
    tof_noise_a: float = 0.0012
    tof_noise_b: float = 0.0019
    tof_noise_z0: float = 0.4
    grazing_noise: float = 0.0001
    depth_unit: float = 0.001
    lateral_jitter_px: float = 0.5
    edge_jump_rel: float = 0.05
    flying_prob: float = 0.1
    multipath_gain: float = 0.0
    multipath_max: float = 0.05
    signal_range: float = math.inf
    opaque_dropout_prob: float = 0.02
    opaque_textureless_prob: float = 0.0
    texture_contrast: float = 0.03
    projector_range: float = 3.0
    opaque_grazing_deg: float = 90.0
    blob_px: float = 12.0
    glass_ior: float = 1.5
    glass_surface_prob: float = 0.3
    glass_specular_lobe_deg: float = 10.0
    glass_leak_prob: float = 0.6
    glass_edge_prob: float = 0.0
    glass_edge_contrast: float = 0.0
    glass_edge_range: float = math.inf
    glass_edge_falloff: float = 2.0
    glass_grazing_deg: float = 75.0
    mirror_virtual_prob: float = 0.9
    specular_lobe_deg: float = 8.0
    specular_grazing_deg: float = 75.0
    specular_dropout_prob: float = 0.2

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_KINDS:
            raise ValueError(f"SensorConfig.kind={self.kind!r}; expected one of {SENSOR_KINDS}")
        if not isinstance(self.occlusion_holes, bool):
            raise ValueError(f"SensorConfig.occlusion_holes={self.occlusion_holes!r}; expected True or False")
        self._check_fields(_BOUNDS)
        if self.specular_lobe_deg >= self.specular_grazing_deg:
            raise ValueError(
                f"SensorConfig.specular_lobe_deg={self.specular_lobe_deg!r} must be below "
                f"specular_grazing_deg={self.specular_grazing_deg!r}")



_INF = math.inf
_BOUNDS: dict[str, Bound] = {
    "min_range": Bound(0.0, _INF),
    "max_range": Bound(0.0, _INF, lo_open=True),
    "baseline": Bound(0.0, 1.0, lo_open=True),
    "subpixel_std": Bound(0.0, 10.0),
    "disparity_step": Bound(0.0, 1.0),
    "matching_width": Bound(0.0, 8192.0),
    "match_window_px": Bound(1.0, 64.0),
    "tof_noise_a": Bound(0.0, 1.0),
    "tof_noise_b": Bound(0.0, 1.0),
    "tof_noise_z0": Bound(0.0, 10.0),
    "grazing_noise": Bound(0.0, 1.0),
    "depth_unit": Bound(0.0, 1.0),
    "lateral_jitter_px": Bound(0.0, 10.0),
    "edge_jump_rel": Bound(0.0, 10.0, lo_open=True),
    "flying_prob": Bound(0.0, 1.0),
    "multipath_gain": Bound(0.0, 10.0),
    "multipath_max": Bound(0.0, 10.0),
    "signal_range": Bound(0.0, _INF, lo_open=True),
    "opaque_dropout_prob": Bound(0.0, 1.0),
    "opaque_textureless_prob": Bound(0.0, 1.0),
    "texture_contrast": Bound(0.0, 1.0, lo_open=True),
    "projector_range": Bound(0.0, 100.0, lo_open=True),
    "opaque_grazing_deg": Bound(0.0, 90.0, lo_open=True),
    "blob_px": Bound(1.0, 1000.0),
    "glass_ior": Bound(1.0, 4.0, lo_open=True),
    "glass_surface_prob": Bound(0.0, 1.0),
    "glass_specular_lobe_deg": Bound(0.0, 90.0, lo_open=True),
    "glass_leak_prob": Bound(0.0, 1.0),
    "glass_edge_prob": Bound(0.0, 1.0),
    "glass_edge_contrast": Bound(0.0, 100.0),
    "glass_edge_range": Bound(0.0, _INF, lo_open=True),
    "glass_edge_falloff": Bound(0.0, 20.0),
    "glass_grazing_deg": Bound(0.0, 90.0, lo_open=True),
    "mirror_virtual_prob": Bound(0.0, 1.0),
    "specular_lobe_deg": Bound(0.0, 90.0),
    "specular_grazing_deg": Bound(0.0, 90.0, lo_open=True),
    "specular_dropout_prob": Bound(0.0, 1.0),
}
