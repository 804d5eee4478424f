"""Optical class of every geom: the one fact the renderer, the sensor models and
the known static map all need.

A geom's class is stored in the compiled model itself, as `geom_user[:, 0]`
(MJCF `user="k"` with `<size nuser_geom="1"/>`), so a `world.xml` written next
to a frame reloads with its classes intact.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

OpticalClass = Literal["opaque", "transparent", "mirror", "specular"]
OPTICAL_CLASSES: tuple[OpticalClass, ...] = ("opaque", "transparent", "mirror", "specular")
CLASS_INDEX: dict[str, int] = {name: i for i, name in enumerate(OPTICAL_CLASSES)}

# MuJoCo geom groups. Transparent geoms get their own group so a render pass can
# hide them; the robot's hull is in a group the robot camera never draws.
GROUP_STATIC = 0
GROUP_TRANSPARENT = 1
GROUP_MIRROR = 2
GROUP_ROBOT = 3
GROUP_OF_CLASS: dict[str, int] = {
    "opaque": GROUP_STATIC,
    "transparent": GROUP_TRANSPARENT,
    "mirror": GROUP_MIRROR,
    "specular": GROUP_STATIC,
}


def class_index(name: str) -> int:
    """Index of an optical class name; ValueError listing the valid names."""
    try:
        return CLASS_INDEX[name]
    except KeyError:
        raise ValueError(f"unknown optical class {name!r}; expected one of {OPTICAL_CLASSES}") from None


def geom_classes(model) -> np.ndarray:
    """Optical class index of every geom of a compiled MjModel, shape (ngeom,) int8.

    Raises:
        ValueError: if the model carries no optical classes (nuser_geom < 1) or a
            value outside 0..3.
    """
    if model.nuser_geom < 1:
        raise ValueError(
            "model has no optical classes: build it with worlds (nuser_geom >= 1, "
            "geom user[0] = class index 0..3)"
        )
    classes = model.geom_user[:, 0]
    if model.ngeom and (classes.min() < 0 or classes.max() >= len(OPTICAL_CLASSES)
                        or not np.all(classes == np.round(classes))):
        raise ValueError(f"geom optical class outside 0..{len(OPTICAL_CLASSES) - 1}: {np.unique(classes)}")
    return classes.astype(np.int8)
