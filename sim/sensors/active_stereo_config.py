"""Parameters of the physically based active-stereo sensors (`d435-pbr`, `d455-pbr`):
one frozen, validated dataclass and its named presets.

These sensors re-render the world (Mitsuba, IR dot projector, two IR cameras)
and match the pair, so they need the scene, not a `Frame`: see
`sim.sensors.active_stereo.ActiveStereoSensor`. The frame-based models are in
`sim.sensors.presets`; `sensor_config` there names these and points here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.sensors.config import Bound, ConfigFields


@dataclass(frozen=True)
class ActiveStereoConfig(ConfigFields):
    """A rendered active-stereo camera. Units: metres, degrees, pixels of the IR images.

    Attributes:
        preset: name this config was made from (meta.json provenance).
        baseline: distance between the two IR imagers along the left camera's +x (m).
        min_range: depths below this are dropped (m); also sets the disparity search range.
        max_range: depths above this are dropped (m).
        matching_width: width of the rendered IR images and of the matcher (px). The
            IR images are the frame's camera scaled by round(matching_width / frame
            width) (at least 1); depth comes back at the frame's resolution.
        spp: path-tracing samples per IR pixel.
        max_bounces: surfaces a camera path may meet: the specular ones (a pane takes 2,
            a cup 4, a mirror 1) plus the diffuse one it ends on.
        dots: dots in the projector's pattern. 30000 over the 90 x 63 deg pattern puts
            ~26000 in an 87 x 58 deg view, one per ~16 px at 848x480 (~3 in a 7x7
            window): D435-like, dense enough that windows on a textureless wall match.
        pattern_width: pattern cells across projector_hfov_deg; dots sit at uniform
            random positions, a cell is about matching_width / pattern_width IR px.
        dot_sigma: std of each Gaussian dot, in pattern cells (0.5: ~0.65 IR px).
        pattern_seed: seed of the dot layout (a fixed property of the device).
        projector_hfov_deg, projector_vfov_deg: field of the projected pattern.
        ambient: uniform, unshadowed ambient IR irradiance (room light; no pattern),
            relative to the projector's mean irradiance at 1 m.
        glass_scatter: the diffuse albedo of glass surfaces (dust, smudges, fine
            scratches): each glass interface a camera path meets scatters this share of
            the projector's irradiance there back as a Lambertian reflector, so a faint
            copy of the dot pattern sits on the glass itself. 0 = perfectly clean glass.
        ir_albedo_min, ir_albedo_max: the NIR albedo of opaque surfaces, mapped linearly
            from their visible luminance 0..1 (paints, wood and fabric reflect 0.3-0.9
            in NIR and vary less than in the visible).
        exposure_percentile, exposure_level: auto exposure: that percentile of the IR
            image maps to that 8-bit level (brighter pixels saturate).
        ir_noise_dn: std of the IR imagers' Gaussian read noise (8-bit levels).
        block_size: matcher window (odd, px).
        uniqueness: % by which the best match must beat the second best.
        texture_threshold_dn: pixels whose matching window has a grey-level std below
            this (8-bit levels) are dropped (RealSense's texture threshold; 0 = off).
        lr_max_diff: left-right consistency tolerance (px); < 0 disables the check.
        speckle_window: disparity blobs smaller than this are dropped (px, 0 = off).
        refine_iters: Lucas-Kanade subpixel refinement steps (0 = SGBM's parabola fit).
        depth_unit: output quantisation step (m, 0 = none; RealSense 0.001).
    """

    preset: str = "custom-pbr"
    baseline: float = 0.050
    min_range: float = 0.28
    max_range: float = 10.0
    matching_width: int = 848
    spp: int = 8
    max_bounces: int = 8
    dots: int = 30000
    pattern_width: int = 640
    dot_sigma: float = 0.5
    pattern_seed: int = 435
    projector_hfov_deg: float = 90.0
    projector_vfov_deg: float = 63.0
    ambient: float = 0.02
    glass_scatter: float = 0.0
    ir_albedo_min: float = 0.35
    ir_albedo_max: float = 0.8
    exposure_percentile: float = 99.0
    exposure_level: float = 230.0
    ir_noise_dn: float = 1.0
    block_size: int = 7
    uniqueness: int = 10
    texture_threshold_dn: float = 2.5
    lr_max_diff: float = 1.0
    speckle_window: int = 100
    refine_iters: int = 3
    depth_unit: float = 0.001

    def __post_init__(self) -> None:
        self._check_fields(_BOUNDS)
        if self.ir_albedo_min > self.ir_albedo_max:
            raise ValueError(f"ActiveStereoConfig.ir_albedo_min={self.ir_albedo_min!r} must not exceed "
                             f"ir_albedo_max={self.ir_albedo_max!r}")
        if self.block_size % 2 == 0:
            raise ValueError(f"ActiveStereoConfig.block_size={self.block_size!r}: expected an odd number")


_INF = math.inf
_BOUNDS: dict[str, Bound] = {  # every bound inclusive
    "baseline": Bound(0.001, 1.0),
    "min_range": Bound(0.01, 100.0),
    "max_range": Bound(0.02, _INF),
    "matching_width": Bound(8, 1280, integer=True),
    "spp": Bound(1, 4096, integer=True),
    "max_bounces": Bound(2, 64, integer=True),
    "dots": Bound(1, 10_000_000, integer=True),
    "pattern_width": Bound(8, 8192, integer=True),
    "pattern_seed": Bound(0, 2**63 - 1, integer=True),
    "dot_sigma": Bound(0.05, 5.0),
    "projector_hfov_deg": Bound(1.0, 170.0),
    "projector_vfov_deg": Bound(1.0, 170.0),
    "ambient": Bound(0.0, 100.0),
    "glass_scatter": Bound(0.0, 0.5),
    "ir_albedo_min": Bound(0.0, 1.0),
    "ir_albedo_max": Bound(0.0, 1.0),
    "exposure_percentile": Bound(50.0, 100.0),
    "exposure_level": Bound(1.0, 255.0),
    "ir_noise_dn": Bound(0.0, 64.0),
    "block_size": Bound(1, 31, integer=True),
    "uniqueness": Bound(0, 100, integer=True),
    "texture_threshold_dn": Bound(0.0, 255.0),
    "lr_max_diff": Bound(-1.0, 100.0),
    "speckle_window": Bound(0, 10_000, integer=True),
    "refine_iters": Bound(0, 20, integer=True),
    "depth_unit": Bound(0.0, 1.0),
}


PBR_PRESETS: dict[str, ActiveStereoConfig] = {
    # D435: 50 mm baseline, min-Z 0.28 m; matched at its 848x480 depth mode
    "d435-pbr": ActiveStereoConfig(preset="d435-pbr", baseline=0.050, min_range=0.28, max_range=10.0),
    # D455: 95 mm baseline, min-Z ~0.52 m, the same imagers and projector
    "d455-pbr": ActiveStereoConfig(preset="d455-pbr", baseline=0.095, min_range=0.52, max_range=20.0),
}


def pbr_config(preset: str, **overrides) -> ActiveStereoConfig:
    """The named physically based preset with some fields replaced.

    Raises:
        ValueError: unknown preset (lists them), unknown field (lists the fields), or
            an override outside its allowed range.
    """
    try:
        base = PBR_PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown physically based sensor preset {preset!r}; expected one of "
                         f"{sorted(PBR_PRESETS)}") from None
    return base.replaced(**overrides)
