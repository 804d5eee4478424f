"""One way to get and run any named sensor: the frame-based models (`DepthSensor`)
and the physically based ones that re-render the scene (`ActiveStereoSensor`) both
measure a view with `measure_in_scene(frame, model, data, camera, rng)`."""

from __future__ import annotations

from sim.sensors.active_stereo import ActiveStereoSensor
from sim.sensors.active_stereo_config import PBR_PRESETS, ActiveStereoConfig, pbr_config
from sim.sensors.config import SensorConfig
from sim.sensors.model import DepthSensor
from sim.sensors.presets import sensor_config


def any_sensor_config(preset: str, **overrides) -> SensorConfig | ActiveStereoConfig:
    """The config of any named preset with some fields replaced: an ActiveStereoConfig
    for the physically based ones (d435-pbr, ...), a SensorConfig otherwise.

    Raises:
        ValueError: as `sensor_config` / `pbr_config` (unknown preset or field, range).
    """
    return (pbr_config if preset in PBR_PRESETS else sensor_config)(preset, **overrides)


def make_sensor(cfg: SensorConfig | ActiveStereoConfig) -> DepthSensor | ActiveStereoSensor:
    """The sensor model of a config."""
    return ActiveStereoSensor(cfg) if isinstance(cfg, ActiveStereoConfig) else DepthSensor(cfg)
