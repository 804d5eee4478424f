"""Depth-sensor failure models (RealSense-like active stereo, Azure-Kinect-like
ToF, ideal): `DepthSensor(sensor_config("d435")).measure(frame, rng)`; and the
physically based active stereo that re-renders the scene:
`ActiveStereoSensor(pbr_config("d435-pbr")).measure_scene(model, data, T_world_cam, camera, rng)`."""

from sim.sensors.active_stereo import ActiveStereoSensor
from sim.sensors.active_stereo_config import PBR_PRESETS, ActiveStereoConfig, pbr_config
from sim.sensors.config import SENSOR_KINDS, SensorConfig
from sim.sensors.factory import any_sensor_config, make_sensor
from sim.sensors.model import DROPOUT, FLYING, KIND_NAMES, LEAK, MIRROR_VIRTUAL, SURFACE, DepthSensor
from sim.sensors.presets import PRESETS, sensor_config

__all__ = ["SensorConfig", "SENSOR_KINDS", "PRESETS", "sensor_config", "DepthSensor", "KIND_NAMES",
           "DROPOUT", "SURFACE", "LEAK", "MIRROR_VIRTUAL", "FLYING",
           "ActiveStereoSensor", "ActiveStereoConfig", "PBR_PRESETS", "pbr_config",
           "any_sensor_config", "make_sensor"]
