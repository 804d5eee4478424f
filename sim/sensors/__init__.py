"""Depth-sensor failure models (RealSense-like active stereo, Azure-Kinect-like
ToF, ideal): `DepthSensor(sensor_config("d435")).measure(frame, rng)`."""

from sim.sensors.config import SENSOR_KINDS, SensorConfig
from sim.sensors.model import DROPOUT, FLYING, KIND_NAMES, LEAK, MIRROR_VIRTUAL, SURFACE, DepthSensor
from sim.sensors.presets import PRESETS, sensor_config

__all__ = ["SensorConfig", "SENSOR_KINDS", "PRESETS", "sensor_config", "DepthSensor", "KIND_NAMES",
           "DROPOUT", "SURFACE", "LEAK", "MIRROR_VIRTUAL", "FLYING"]
