"""One rendered observation: what every renderer returns and every sensor model reads."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worlds.optics import CLASS_INDEX


@dataclass
class Frame:
    """A rendered view. Depths are planar z-depth in metres (OpenCV camera axes).

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32, first surface along each pixel ray, glass included;
            +inf where the ray hits nothing.
        depth_behind: (H, W) float32, first non-transparent surface (what a
            sensor sees through glass); +inf where nothing is behind.
        depth_mirror: (H, W) float32, virtual z-depth of what a mirror pixel shows
            (camera -> mirror -> first surface path length, expressed as z along the
            pixel ray); NaN on non-mirror pixels, +inf where the reflection hits nothing.
        geom: (H, W) int32 geom id of the first surface, -1 where none.
        classes: (H, W) int8 optical class index of the first surface, -1 where none.
        K: (3, 3) float64 intrinsics in pixels (pixel centres at integer + 0.5).
        T_world_cam: (4, 4) float64 camera-to-world transform, OpenCV axes.
    """

    rgb: np.ndarray
    depth: np.ndarray
    depth_behind: np.ndarray
    depth_mirror: np.ndarray
    geom: np.ndarray
    classes: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray

    @property
    def height(self) -> int:
        return self.depth.shape[0]

    @property
    def width(self) -> int:
        return self.depth.shape[1]

    def mask(self, optical_class: str) -> np.ndarray:
        """Boolean (H, W) mask of pixels whose first surface has that class."""
        return self.classes == CLASS_INDEX[optical_class]

    def masks(self) -> dict[str, np.ndarray]:
        """The frame-format masks: transparent, mirror, specular."""
        return {name: self.mask(name) for name in ("transparent", "mirror", "specular")}
