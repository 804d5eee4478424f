"""Training data: torch Datasets over `optigeo.readers` and a seeded mixture sampler.

The readers (`optigeo.readers`) and augmentations (`optigeo.augment`) are numpy
only; torch is imported lazily here so `import optigeo.data` works without it
(only `TorchDepthDataset`/`MixtureDataset` items need torch).

An item is a dict:
    image        (3, H, W) float32 RGB in [0, 1]
    points       (H, W, 3) float32 ground-truth point map (OpenCV camera frame,
                 metres) from depth and K; 0 where `mask` is False
    mask         (H, W) bool, valid ground truth (finite depth > 0)
    sky          (H, W) bool, ground truth says "no surface" (+inf); neither this
                 nor `mask` = unknown
    K            (3, 3) float32 intrinsics in pixels at the output resolution
    label_type   str
    transparent  (H, W) bool transparent-object mask (all False when the
                 dataset has none; `has_transparent` says which)
    has_transparent  bool
    sensor_depth (H, W) float32 (0 = no return; all 0 when the dataset has none)
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence

import numpy as np

from optigeo.augment import AugmentConfig, augment, fit_to_tokens
from optigeo.geometry import depth_to_points
from optigeo.readers import Sample, SampleDataset


def sample_to_arrays(s: Sample) -> dict:
    """Numpy version of a training item (see module docstring)."""
    valid = s.valid
    points = depth_to_points(np.where(valid, s.depth, 0.0).astype(np.float32), s.K)
    points[~valid] = 0.0
    h, w = valid.shape
    return {
        "image": np.ascontiguousarray(s.rgb.transpose(2, 0, 1), dtype=np.float32) / 255.0,
        "points": points.astype(np.float32),
        "mask": valid,
        "sky": np.isposinf(s.depth),
        "K": s.K.astype(np.float32),
        "label_type": s.label_type,
        "transparent": s.masks.get("transparent", np.zeros((h, w), bool)),
        "has_transparent": "transparent" in s.masks,
        "sensor_depth": (np.zeros((h, w), np.float32) if s.sensor_depth is None
                         else s.sensor_depth.astype(np.float32)),
    }


def _to_torch(item: dict) -> dict:
    import torch

    return {k: torch.from_numpy(np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v
            for k, v in item.items()}


class TorchDepthDataset:
    """A torch-compatible map-style dataset over one dataset folder.

    Args:
        root: dataset folder (any layout of `optigeo.readers.LAYOUTS`).
        augment_cfg: augmentation; None -> no augmentation and no resize.
        train: random augmentation if True, else only a centre fit to the token budget.
        seed: base seed; item `i` draws from Generator([seed, i]) unless a draw id is given.
    """

    def __init__(self, root: str | os.PathLike, augment_cfg: AugmentConfig | None = None,
                 train: bool = True, seed: int = 0, layout: str = "auto"):
        self.samples = SampleDataset(root, layout)
        self.cfg = augment_cfg
        self.train = train
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.samples)

    def arrays(self, i: int, draw: int | None = None) -> dict:
        """The item as numpy arrays; `draw` seeds the augmentation (default: i)."""
        s = self.samples[i]
        if self.cfg is not None:
            rng = np.random.default_rng([self.seed, i if draw is None else draw])
            s = augment(s, self.cfg, rng) if self.train else fit_to_tokens(s, self.cfg, None)
        item = sample_to_arrays(s)
        item["name"] = s.name
        return item

    def __getitem__(self, i: int) -> dict:
        return _to_torch(self.arrays(i))


class MixtureSampler:
    """Infinite seeded stream of (dataset, index, draw) keys with per-dataset weights.

    Draw k depends only on (seed, k), so the stream is deterministic and resumes
    exactly from `position` (save `state_dict()`, restore with `load_state_dict`).

    Args:
        sizes: number of samples per dataset (each >= 1).
        weights: relative sampling weight per dataset (>= 0, not all 0).
        seed: integer seed. start: position of the first draw.
    """

    def __init__(self, sizes: Sequence[int], weights: Sequence[float], seed: int = 0, start: int = 0):
        if len(sizes) != len(weights) or not sizes:
            raise ValueError(f"MixtureSampler: sizes {list(sizes)} and weights {list(weights)} must be "
                             "non-empty and of equal length")
        if any(n < 1 for n in sizes):
            raise ValueError(f"MixtureSampler.sizes={list(sizes)}: every dataset needs >= 1 sample")
        w = np.asarray(weights, dtype=np.float64)
        if not np.all(np.isfinite(w)) or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"MixtureSampler.weights={list(weights)}: need finite values >= 0, not all 0")
        self.sizes = [int(n) for n in sizes]
        self.cum = np.cumsum(w / w.sum())
        self.seed = int(seed)
        self.position = int(start)

    def key(self, k: int) -> tuple[int, int, int]:
        """The k-th draw: (dataset id, sample index, draw id)."""
        rng = np.random.default_rng([self.seed, k])
        d = int(np.searchsorted(self.cum, rng.random(), side="right"))
        d = min(d, len(self.sizes) - 1)
        return d, int(rng.integers(self.sizes[d])), k

    def __iter__(self) -> Iterator[tuple[int, int, int]]:
        while True:
            k = self.position
            self.position += 1
            yield self.key(k)

    def state_dict(self) -> dict:
        return {"seed": self.seed, "position": self.position}

    def load_state_dict(self, state: dict) -> None:
        if state.get("seed", self.seed) != self.seed:
            raise ValueError(f"MixtureSampler state has seed {state['seed']}, sampler has {self.seed}")
        self.position = int(state["position"])


class MixtureDataset:
    """Several `TorchDepthDataset`s addressed by `MixtureSampler` keys.

    Use with `torch.utils.data.DataLoader(ds, batch_size=B, sampler=ds.sampler(seed))`;
    every dataset must produce the same output size for batching (set
    `AugmentConfig.tokens` and `aspect`).
    """

    def __init__(self, datasets: Sequence[TorchDepthDataset], weights: Sequence[float]):
        if len(datasets) != len(weights):
            raise ValueError(f"MixtureDataset: {len(datasets)} datasets but {len(weights)} weights")
        self.datasets = list(datasets)
        self.weights = [float(x) for x in weights]

    def sampler(self, seed: int = 0, start: int = 0) -> MixtureSampler:
        return MixtureSampler([len(d) for d in self.datasets], self.weights, seed, start)

    def arrays(self, key: tuple[int, int, int]) -> dict:
        d, i, draw = key
        item = self.datasets[d].arrays(i, draw)
        item["dataset"] = d
        return item

    def __getitem__(self, key: tuple[int, int, int]) -> dict:
        return _to_torch(self.arrays(key))

    def __len__(self) -> int:
        return sum(len(d) for d in self.datasets)
