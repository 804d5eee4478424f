"""MoGe-style multi-scale convolutional head: encoder features -> point map + mask.

The head fuses a list of same-resolution encoder features (ViT intermediate
layers, or CNN levels resized to the base grid) by 1x1 projections summed
together, refines them with residual blocks, and upsamples by transposed
convolutions (x2 per stage) while optional higher-resolution CNN skip features
are added at matching strides. Normalised UV coordinates are concatenated at
every stage (as in MoGe) so the head can express the xy field of a point map.
Everything uses static shapes and standard ops, so it exports to ONNX.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def uv_grid(batch: int, height: int, width: int, aspect: float, like: torch.Tensor) -> torch.Tensor:
    """Normalised image-plane coordinates, (B, 2, h, w), u in [-s, s] with s set by the aspect."""
    span_u = aspect / (1 + aspect * aspect) ** 0.5
    span_v = 1 / (1 + aspect * aspect) ** 0.5
    u = torch.linspace(-span_u * (width - 1) / width, span_u * (width - 1) / width, width,
                       dtype=like.dtype, device=like.device)
    v = torch.linspace(-span_v * (height - 1) / height, span_v * (height - 1) / height, height,
                       dtype=like.dtype, device=like.device)
    grid = torch.stack([u[None, :].expand(height, width), v[:, None].expand(height, width)], dim=0)
    return grid[None].expand(batch, 2, height, width)


def _norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // 32), channels)


class ResBlock(nn.Module):
    """Pre-activation residual block: (GN, ReLU, conv3x3) x 2 plus identity."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            _norm(channels), nn.ReLU(), nn.Conv2d(channels, channels, 3, padding=1),
            _norm(channels), nn.ReLU(), nn.Conv2d(channels, channels, 3, padding=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class UpStage(nn.Module):
    """x2 transposed-conv upsampling of [features, uv], then residual blocks."""

    def __init__(self, cin: int, cout: int, res_blocks: int) -> None:
        super().__init__()
        self.up = nn.ConvTranspose2d(cin + 2, cout, kernel_size=2, stride=2)
        self.blocks = nn.Sequential(*[ResBlock(cout) for _ in range(res_blocks)])

    def forward(self, x: torch.Tensor, uv: torch.Tensor, skip: torch.Tensor | None) -> torch.Tensor:
        x = self.up(torch.cat([x, uv], dim=1))
        if skip is not None:
            x = x + skip
        return self.blocks(x)


class OutputBranch(nn.Module):
    """conv3x3([x, uv]) -> ReLU -> conv1x1 to `channels` outputs."""

    def __init__(self, cin: int, hidden: int, channels: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(cin + 2, hidden, 3, padding=1), nn.ReLU(),
                                 nn.Conv2d(hidden, channels, 1))

    def forward(self, x: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x, uv], dim=1))


class MultiScaleHead(nn.Module):
    """Fuse base-grid features, upsample, predict raw point channels (3) and mask logits (1).

    Args:
        in_dims: channel count of each base-grid feature map (all at stride `stride`).
        skip_dims: {stride: channels} of optional higher-resolution skip features.
        dim_proj: fused width at the base grid.
        widths: output width of each x2 upsampling stage.
        res_blocks: residual blocks after the fusion and in every stage.
        out_hidden: hidden width of the output branches.
        metric: also predict a global log-scale (B,) from the pooled fused features.
    """

    def __init__(self, in_dims: list[int], skip_dims: dict[int, int], stride: int, dim_proj: int,
                 widths: tuple[int, ...], res_blocks: int, out_hidden: int, metric: bool = False) -> None:
        super().__init__()
        self.stride = stride
        self.projs = nn.ModuleList([nn.Conv2d(c, dim_proj, 1) for c in in_dims])
        self.fuse = nn.Conv2d(dim_proj + 2, dim_proj, 1)
        self.fuse_blocks = nn.Sequential(*[ResBlock(dim_proj) for _ in range(res_blocks)])
        stages, skips = [], {}
        cin, s = dim_proj, stride
        for w in widths:
            stages.append(UpStage(cin, w, res_blocks))
            s //= 2
            if s in skip_dims:
                skips[str(s)] = nn.Conv2d(skip_dims[s], w, 1)
            cin = w
        self.stages = nn.ModuleList(stages)
        self.skips = nn.ModuleDict(skips)
        self.points_out = OutputBranch(cin, out_hidden, 3)
        self.mask_out = OutputBranch(cin, out_hidden, 1)
        self.scale_out = nn.Linear(dim_proj, 1) if metric else None

    def forward(self, feats: list[torch.Tensor], skips: dict[int, torch.Tensor],
                out_hw: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """feats: list of (B, C_i, h, w); returns raw (B, 3, H, W), logits (B, 1, H, W), log-scale (B,)|None."""
        b, _, h, w = feats[0].shape
        aspect = out_hw[1] / out_hw[0]
        x = sum(p(f) for p, f in zip(self.projs, feats))
        x = self.fuse_blocks(self.fuse(torch.cat([x, uv_grid(b, h, w, aspect, x)], dim=1)))
        log_scale = self.scale_out(x.mean(dim=(2, 3)))[:, 0] if self.scale_out is not None else None
        s = self.stride
        for stage in self.stages:
            uv = uv_grid(b, x.shape[2], x.shape[3], aspect, x)
            s //= 2
            proj = self.skips[str(s)] if str(s) in self.skips else None
            x = stage(x, uv, proj(skips[s]) if proj is not None and s in skips else None)
        uv = uv_grid(b, x.shape[2], x.shape[3], aspect, x)
        raw, logits = self.points_out(x, uv), self.mask_out(x, uv)
        if raw.shape[-2:] != tuple(out_hw):
            raw = F.interpolate(raw, size=out_hw, mode="bilinear", align_corners=False)
            logits = F.interpolate(logits, size=out_hw, mode="bilinear", align_corners=False)
        return raw, logits, log_scale
