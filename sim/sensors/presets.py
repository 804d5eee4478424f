"""Named sensor presets and `sensor_config(preset, **overrides)`.

Values follow the manufacturers' data sheets and the literature (docs/sensors.md):
D435 baseline 50 mm, min-Z 0.28 m; D455 baseline 95 mm, min-Z ~0.52 m;
subpixel accuracy ~0.08 px; Azure-Kinect-like ToF with the Nguyen et al. (2012)
noise law, multipath at concave corners and low-signal dropout at range.

The `d435` glass/opaque rates are calibrated against four real ClearGrasp D435
frames on every view of tabletop_glassware seeds 0-9 (`optigeo calibrate-real`):
- matching_width 1280: the ClearGrasp frames were captured in the 1280x720 mode;
  stereo noise and quantisation live at that focal (f_match ~ 3x the 424 focal).
- match_window_px 9: the ASIC's correlation window (7-11 px at 1280x720). It sets
  the noise correlation and how far a glass edge reaches into the glass (1.5 px
  of a 424x240 frame).
- glass_edge_prob 0.3, glass_edge_contrast 6: a glass edge (silhouette, rim)
  inside the window wins the match over the background seen through the glass
  (T^2 ~ 0.92 but refracted and blurred), giving the real 11-47% of returns
  within 1 cm and median errors of 11-49 mm that pure leakage cannot.
- glass_edge_range 1.3, glass_edge_falloff 2: beyond the real frames' 1.3 m both
  edge terms fade as (1.3 / z)^2, the fall of the projector's irradiance on the edge.
  Without it the parametric door edges returned the glass depth more often the
  farther they were (11% at 1.3-1.6 m to 20% at 3-4 m, far-background pixels), where
  `d435-pbr` falls from 9% to 3.5%; with it they follow `d435-pbr` (8.6-3.8%;
  `optigeo calibrate-range`). On partitions and glassware `d435-pbr` returns almost
  no edges at any range, the real frames' 0.3-1.3 m included, so it cannot inform the
  exponent there. The real-frame statistics are unchanged (glass nearer than 1.3 m).
- glass_surface_prob 0 (stereo presets): clean glass has no texture of its own, and
  what it reflects is imaged at the mirror-image depth, not on the pane: the
  projector's glare at twice the glass distance, the room's reflection beyond it.
  So a stereo camera gets no returns from the pane's interior; it sees the pane
  only at its edges (glass_edge_prob, calibrated) and where it carries stickers or
  fittings (real geometry). The tabletop statistics do not constrain this term (the
  same at 0, 0.05 and 0.2), and `d435-pbr`, which path-traces the IR pair and
  matches it, gives 0.03% of interior door pixels at the glass depth seen from
  2 m, against 1.21% with the earlier 0.04 (a Fresnel R/(R+T^2) guess that placed
  the reflected pattern on the pane; `optigeo calibrate-sensor` prints both). ToF
  keeps its surface term: its own light reflected at normal incidence does come
  back with the glass's path length.
- opaque dropout: 1% unconditional; up to 30% more on surfaces with no passive
  texture once the projected pattern fades (min(1, (z / 6 m)^2)); a ramp from
  80 deg incidence to grazing. Occlusion holes come from the geometry.
"""

from __future__ import annotations

import math

from sim.sensors.active_stereo_config import PBR_PRESETS
from sim.sensors.config import SensorConfig

PRESETS: dict[str, SensorConfig] = {
    "d435": SensorConfig(
        preset="d435", kind="stereo", min_range=0.28, max_range=10.0, baseline=0.050,
        subpixel_std=0.08, disparity_step=1.0 / 32.0, matching_width=1280.0, match_window_px=9.0,
        opaque_dropout_prob=0.01, opaque_textureless_prob=0.3, texture_contrast=0.02, projector_range=6.0,
        opaque_grazing_deg=80.0,
        glass_surface_prob=0.0, glass_specular_lobe_deg=10.0, glass_leak_prob=0.75,
        glass_edge_prob=0.3, glass_edge_contrast=6.0, glass_edge_range=1.3, glass_edge_falloff=2.0,
        glass_grazing_deg=75.0, flying_prob=0.1, lateral_jitter_px=0.5,
    ),
    "d455": SensorConfig(
        preset="d455", kind="stereo", min_range=0.52, max_range=20.0, baseline=0.095,
        subpixel_std=0.08, disparity_step=1.0 / 32.0, matching_width=1280.0, opaque_dropout_prob=0.03,
        glass_surface_prob=0.0, glass_specular_lobe_deg=10.0, glass_leak_prob=0.75,
        glass_grazing_deg=75.0, flying_prob=0.1, lateral_jitter_px=0.5,
    ),
    "tof": SensorConfig(
        preset="tof", kind="tof", min_range=0.25, max_range=5.46, occlusion_holes=False,
        tof_noise_a=0.0012, tof_noise_b=0.0019, tof_noise_z0=0.4, grazing_noise=0.0001,
        signal_range=6.0, multipath_gain=0.5, multipath_max=0.05, flying_prob=0.5,
        lateral_jitter_px=0.3, opaque_dropout_prob=0.01,
        # AMCW light is reflected by glass (returns near normal) or passes through.
        glass_surface_prob=0.5, glass_specular_lobe_deg=15.0, glass_leak_prob=0.7,
        glass_grazing_deg=70.0, specular_lobe_deg=10.0,
    ),
    "ideal": SensorConfig(
        preset="ideal", kind="ideal", min_range=0.0, max_range=math.inf, subpixel_std=0.0,
        disparity_step=0.0, occlusion_holes=False, tof_noise_a=0.0, tof_noise_b=0.0,
        grazing_noise=0.0, depth_unit=0.0, lateral_jitter_px=0.0, flying_prob=0.0,
        opaque_dropout_prob=0.0, glass_surface_prob=1.0, glass_leak_prob=0.0,
        mirror_virtual_prob=0.0, specular_dropout_prob=0.0, specular_lobe_deg=0.0,
    ),
}


def sensor_config(preset: str, **overrides) -> SensorConfig:
    """The named preset with some fields replaced.

    The physically based presets (`PBR_PRESETS`: d435-pbr, d455-pbr) re-render the
    scene, so they have their own config: `pbr_config` in sim.sensors.active_stereo_config.

    Raises:
        ValueError: unknown preset (lists the presets), a physically based preset
            (says where it lives), unknown field (lists the fields), or an override
            outside its allowed range.
    """
    if preset in PBR_PRESETS:
        raise ValueError(f"sensor preset {preset!r} is physically based: it re-renders the scene with Mitsuba "
                         "and needs the world, not a frame; use sim.sensors.ActiveStereoSensor(pbr_config("
                         f"{preset!r})).measure_scene(...). Frame-based presets: {sorted(PRESETS)}")
    try:
        base = PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown sensor preset {preset!r}; expected one of {sorted(PRESETS)} "
                         f"(physically based, via pbr_config: {sorted(PBR_PRESETS)})") from None
    return base.replaced(**overrides)
