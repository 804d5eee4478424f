"""Video panels: RGB | sensor depth | depth used | costmap with path."""

from __future__ import annotations

import cv2
import numpy as np


def _colour_depth(depth: np.ndarray | None, shape, vmax: float = 6.0) -> np.ndarray:
    if depth is None:
        return np.zeros((*shape, 3), np.uint8)
    d = np.clip(np.nan_to_num(depth, posinf=0.0) / vmax, 0, 1)
    img = cv2.applyColorMap((255 * (1 - d)).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1].copy()
    img[~(depth > 0) | ~np.isfinite(depth)] = 0
    return img


def video_panel(rgb, sensor_depth, depth_used, debug, pose) -> np.ndarray:
    """One (H, 4W, 3) uint8 video frame."""
    h, w = rgb.shape[:2]
    cost = np.asarray(debug.costs, np.float32)
    img = np.full((*cost.shape, 3), 255, np.uint8)
    img[cost > 0] = (255 - 0.8 * cost[cost > 0, None]).astype(np.uint8)
    img[cost >= 253] = (200, 40, 40)
    img[cost == 255] = (200, 200, 200)
    res, (x0, y0) = debug.resolution, debug.origin

    def to_px(x, y):
        return int((x - x0) / res), int((y - y0) / res)

    if len(debug.path):
        pts = np.array([to_px(x, y) for x, y in debug.path], np.int32)
        cv2.polylines(img, [pts], False, (30, 120, 255), 1)
    cx, cy = to_px(pose[0], pose[1])
    cv2.circle(img, (cx, cy), 3, (0, 160, 0), -1)
    cv2.line(img, (cx, cy), (int(cx + 8 * np.cos(pose[2])), int(cy + 8 * np.sin(pose[2]))), (0, 160, 0), 1)
    img = np.flipud(img)  # rows run along +y; draw north up
    img = cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_NEAREST)
    return np.concatenate([rgb, _colour_depth(sensor_depth, (h, w)), _colour_depth(depth_used, (h, w)), img], 1)
