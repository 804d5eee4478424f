"""Point-map models: a timm encoder (DINOv3 ViT or CNN) plus the MoGe-style head.

`forward(image)` is tensors only and ONNX-exportable: RGB in [0, 1] (B, 3, H, W)
-> (points (B, H, W, 3), mask_logits (B, H, W)). Points are a relative
(affine-invariant) point map in OpenCV camera axes with z = exp(raw_z) > 0 and
x, y = raw_xy * z. `infer()` wraps it with resizing / token control.

Encoders are always built with `pretrained=False`; real DINOv3 weights come only
from a local file (`weights=PATH`), never from a hub.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from optigeo.augment import size_for_tokens
from optigeo.heads import MultiScaleHead

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # belt and braces: timm may never reach a hub

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of a PointMapModel (serialised into every checkpoint).

    name: preset name. encoder: timm architecture. kind: "vit" (intermediate
    layers at the patch grid) or "cnn" (features_only pyramid). patch_size:
    input H and W must be multiples of it (ViT patch, or CNN total stride).
    head_stride: stride of the head's base grid. encoder_kwargs: timm overrides.
    num_features: ViT intermediate layers fused by the head (last n blocks
    spread evenly). dim_proj / head_widths / res_blocks / out_hidden: head sizes.
    output: "affine" (relative point map) or "metric" (plus a global scale).
    """

    name: str
    encoder: str
    kind: Literal["vit", "cnn"] = "vit"
    patch_size: int = 16
    head_stride: int = 16
    encoder_kwargs: dict = field(default_factory=dict)
    num_features: int = 4
    dim_proj: int = 512
    head_widths: tuple[int, ...] = (256, 128, 128)
    res_blocks: int = 1
    out_hidden: int = 32
    output: Literal["affine", "metric"] = "affine"
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD

    def __post_init__(self) -> None:
        checks = {
            "kind": (self.kind in ("vit", "cnn"), "'vit' or 'cnn'"),
            "output": (self.output in ("affine", "metric"), "'affine' or 'metric'"),
            "patch_size": (self.patch_size >= 1 and self.patch_size % self.head_stride == 0
                           if self.kind == "cnn" else self.patch_size == self.head_stride,
                           "a positive multiple of head_stride (equal for a ViT)"),
            "head_stride": (self.head_stride in (2, 4, 8, 16, 32), "a power of two in 2..32"),
            "num_features": (1 <= self.num_features <= 8, "1..8"),
            "dim_proj": (self.dim_proj >= 8, ">= 8"),
            "head_widths": (len(self.head_widths) >= 1 and all(w >= 8 for w in self.head_widths)
                            and 2 ** len(self.head_widths) <= 2 * self.head_stride,
                            "1..log2(head_stride)+1 widths, each >= 8"),
            "res_blocks": (0 <= self.res_blocks <= 4, "0..4"),
            "out_hidden": (self.out_hidden >= 4, ">= 4"),
        }
        for name, (ok, allowed) in checks.items():
            if not ok:
                raise ValueError(f"ModelConfig.{name}={getattr(self, name)!r} invalid; expected {allowed}")
        object.__setattr__(self, "head_widths", tuple(int(w) for w in self.head_widths))
        object.__setattr__(self, "mean", tuple(float(v) for v in self.mean))
        object.__setattr__(self, "std", tuple(float(v) for v in self.std))

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """Inverse of dataclasses.asdict; unknown keys raise ValueError."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"ModelConfig: unknown fields {unknown}; valid: {sorted(known)}")
        return cls(**d)


_DINOV3 = dict(kind="vit", patch_size=16, head_stride=16)
_CNN = dict(kind="cnn", patch_size=32, head_stride=16, dim_proj=256, head_widths=(128, 64, 32, 32))

MODEL_CONFIGS: dict[str, ModelConfig] = {
    # paper configs (encoder sizes as in timm; head shared)
    "optigeo-s": ModelConfig("optigeo-s", "vit_small_patch16_dinov3", **_DINOV3),
    "optigeo-l": ModelConfig("optigeo-l", "vit_large_patch16_dinov3", **_DINOV3),
    "optigeo-hplus": ModelConfig("optigeo-hplus", "vit_huge_plus_patch16_dinov3", **_DINOV3),
    # CPU configs: same head design, narrower; CNN pyramid levels above stride 16
    # are fused at the base grid, finer levels enter the upsampling stages as skips
    "optigeo-r18": ModelConfig("optigeo-r18", "resnet18", **_CNN),
    "optigeo-r34": ModelConfig("optigeo-r34", "resnet34", **_CNN),
    # the fast student (docs/benchmarks.md, `optigeo bench model`): MobileNetV3 pyramid, a
    # narrow head whose last stage is at stride 2 (bilinear to full size)
    "optigeo-m3": ModelConfig("optigeo-m3", "mobilenetv3_large_100", kind="cnn", patch_size=32, head_stride=16,
                              dim_proj=128, head_widths=(64, 32, 16)),
    "optigeo-ti8": ModelConfig("optigeo-ti8", "vit_small_patch16_dinov3", kind="vit", patch_size=8,
                               head_stride=8, encoder_kwargs=dict(patch_size=8, embed_dim=192, depth=6,
                                                                  num_heads=3),
                               dim_proj=256, head_widths=(64, 32, 32)),
}


def _resolve(name: str) -> ModelConfig:
    try:
        return MODEL_CONFIGS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; valid: {sorted(MODEL_CONFIGS)}") from None


def _load_state(path: str) -> dict:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"encoder weights not found: {path}")
    if path.endswith(".safetensors"):
        from safetensors.torch import load_file
        return load_file(path)
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
        state = state["model"]
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a state dict")
    return state


class PointMapModel(nn.Module):
    """Encoder + MultiScaleHead predicting a relative point map and mask logits."""

    def __init__(self, config: ModelConfig, weights: str | None = None) -> None:
        super().__init__()
        import timm

        self.config = config
        kwargs = dict(pretrained=False, **config.encoder_kwargs)
        if config.kind == "vit":
            self.encoder = timm.create_model(config.encoder, num_classes=0, **kwargs)
            n = len(self.encoder.blocks)
            step = max(1, n // config.num_features)
            self.layer_ids = [n - 1 - i * step for i in reversed(range(config.num_features))]
            in_dims, skip_dims = [self.encoder.embed_dim] * config.num_features, {}
        else:
            self.encoder = timm.create_model(config.encoder, features_only=True, **kwargs)
            info = self.encoder.feature_info
            strides, chans = info.reduction(), info.channels()
            self.layer_ids = [i for i, s in enumerate(strides) if s >= config.head_stride]
            in_dims = [chans[i] for i in self.layer_ids]
            skip_dims = {s: c for s, c in zip(strides, chans) if s < config.head_stride}
        if weights is not None:
            self.load_encoder_weights(weights)
        self.head = MultiScaleHead(in_dims, skip_dims, config.head_stride, config.dim_proj,
                                   config.head_widths, config.res_blocks, config.out_hidden,
                                   metric=config.output == "metric")
        self.register_buffer("mean", torch.tensor(config.mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(config.std).view(1, 3, 1, 1), persistent=False)

    def load_encoder_weights(self, path: str) -> None:
        """Load encoder weights (timm key names) from a local .safetensors/.pth file."""
        state = {k.removeprefix("encoder."): v for k, v in _load_state(path).items()}
        if self.config.kind == "vit" and not set(self.encoder.state_dict()) <= set(state):
            from timm.models.eva import checkpoint_filter_fn  # Meta's DINOv3 key names -> timm
            state = checkpoint_filter_fn(state, self.encoder)
        result = self.encoder.load_state_dict(state, strict=False)
        missing = [k for k in result.missing_keys]
        if missing:
            raise ValueError(f"{path}: {len(missing)} encoder weights missing (e.g. {missing[:3]}); "
                             f"is it a {self.config.encoder} checkpoint?")

    def _features(self, x: torch.Tensor) -> tuple[list[torch.Tensor], dict[int, torch.Tensor]]:
        if self.config.kind == "vit":
            feats = self.encoder.forward_intermediates(x, indices=self.layer_ids, output_fmt="NCHW",
                                                       intermediates_only=True)
            return list(feats), {}
        levels = self.encoder(x)
        strides = self.encoder.feature_info.reduction()
        h, w = x.shape[2] // self.config.head_stride, x.shape[3] // self.config.head_stride
        base = [levels[i] if levels[i].shape[-2:] == (h, w) else
                F.interpolate(levels[i], size=(h, w), mode="bilinear", align_corners=False)
                for i in self.layer_ids]
        skips = {s: f for s, f in zip(strides, levels) if s < self.config.head_stride}
        return base, skips

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """image (B, 3, H, W) RGB in [0, 1] -> points (B, H, W, 3), mask_logits (B, H, W)."""
        h, w = image.shape[-2:]
        x = (image - self.mean) / self.std
        feats, skips = self._features(x)
        raw, logits, log_scale = self.head(feats, skips, (h, w))
        raw = raw.float()
        z = torch.exp(raw[:, 2:3].clamp(max=15.0))  # clamp keeps bf16/fp16 exp finite
        points = torch.cat([raw[:, 0:2] * z, z], dim=1)
        if log_scale is not None:
            points = points * torch.exp(log_scale.float())[:, None, None, None]
        return points.permute(0, 2, 3, 1), logits[:, 0].float()

    @torch.inference_mode()
    def infer(self, rgb: np.ndarray | torch.Tensor, num_tokens: int | None = None,
              size: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
        """Run on one image at its own resolution (or a token budget) and resize back.

        Args:
            rgb: (H, W, 3) uint8 or float in [0, 1]. num_tokens: token budget (e.g. 1000,
                3600); size: explicit (H', W') network input; default: nearest multiple
                of the patch size of the input resolution.
        Returns: {"points": (H, W, 3), "depth": (H, W) relative z, "mask": (H, W) bool,
                  "mask_prob": (H, W)} float32 numpy.
        """
        img = torch.as_tensor(np.asarray(rgb))
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"infer: rgb must be (H, W, 3), got {tuple(img.shape)}")
        img = img.float() / 255.0 if img.dtype == torch.uint8 else img.float()
        H, W = img.shape[:2]
        p = self.config.patch_size
        if size is None:
            size = (size_for_tokens(num_tokens, W / H, p) if num_tokens
                    else (max(p, round(H / p) * p), max(p, round(W / p) * p)))
        dev = self.mean.device
        x = F.interpolate(img.permute(2, 0, 1)[None].to(dev), size=size, mode="bilinear",
                          align_corners=False, antialias=True)
        points, logits = self.forward(x)
        points = F.interpolate(points.permute(0, 3, 1, 2), size=(H, W), mode="bilinear",
                               align_corners=False)[0].permute(1, 2, 0)
        prob = torch.sigmoid(F.interpolate(logits[:, None], size=(H, W), mode="bilinear",
                                           align_corners=False)[0, 0])
        points = points.float().cpu().numpy()
        prob = prob.float().cpu().numpy()
        return {"points": points, "depth": points[..., 2].copy(), "mask": prob > 0.5, "mask_prob": prob}


def build_model(name: str, weights: str | None = None, **overrides) -> PointMapModel:
    """Build a preset (see MODEL_CONFIGS) with optional ModelConfig field overrides.

    Raises: ValueError for an unknown name or field.
    """
    base = _resolve(name)
    if overrides:
        d = dataclasses.asdict(base)
        d.update(overrides)
        base = ModelConfig.from_dict(d)
    return PointMapModel(base, weights=weights)


def build_from_config(config: ModelConfig | dict) -> PointMapModel:
    """Rebuild a model from a (serialised) ModelConfig, e.g. read from a checkpoint."""
    if isinstance(config, dict):
        config = ModelConfig.from_dict(config)
    return PointMapModel(config)


def count_parameters(model: nn.Module) -> dict[str, int]:
    """{"encoder", "head", "total"} parameter counts (works on the meta device)."""
    enc = sum(p.numel() for p in model.encoder.parameters())
    head = sum(p.numel() for p in model.head.parameters())
    return {"encoder": enc, "head": head, "total": enc + head}
