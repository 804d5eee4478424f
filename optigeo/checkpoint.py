"""Atomic checkpoints that carry their own ModelConfig.

Layout of a checkpoint file (torch.save of a dict, loaded with weights_only=True):
    format "optigeo-checkpoint", version 1, model_config (asdict of ModelConfig),
    model (state dict), optimizer (state dict | None), step (int), extra (dict | None)
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import torch
from torch import nn

from optigeo.atomic import atomic_write
from optigeo.models import PointMapModel, build_from_config

FORMAT = "optigeo-checkpoint"
VERSION = 1


def _unwrap(model: nn.Module) -> PointMapModel:
    model = getattr(model, "module", model)  # DDP
    if not isinstance(model, PointMapModel):
        raise TypeError(f"save: expected a PointMapModel, got {type(model).__name__}")
    return model


def save(path: str | os.PathLike, model: nn.Module, optimizer: torch.optim.Optimizer | None = None,
         step: int = 0, extra: dict | None = None) -> Path:
    """Write a checkpoint atomically (temporary sibling file + os.replace); returns the path."""
    path = Path(path)
    model = _unwrap(model)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model_config": dataclasses.asdict(model.config),
        "model": model.state_dict(),
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "step": int(step),
        "extra": extra,
    }
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load(path: str | os.PathLike, expect: str | None = None) -> dict:
    """Read and validate a checkpoint dict (on CPU).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a readable optigeo checkpoint, or its model name differs from `expect`.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for truncated / foreign files
        raise ValueError(f"{path}: not a readable checkpoint ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"{path}: not an {FORMAT} file (no 'format' marker); "
                         "was it written by optigeo.checkpoint.save?")
    if ckpt.get("version") != VERSION:
        raise ValueError(f"{path}: checkpoint version {ckpt.get('version')!r}, this code reads {VERSION}")
    name = ckpt["model_config"].get("name")
    if expect is not None and name != expect:
        raise ValueError(f"{path}: checkpoint holds model {name!r}, expected {expect!r}")
    return ckpt


def load_model(path: str | os.PathLike, expect: str | None = None,
               device: str | torch.device = "cpu") -> PointMapModel:
    """Rebuild the model from the stored ModelConfig and load its weights (eval mode)."""
    ckpt = load(path, expect)
    try:
        model = build_from_config(ckpt["model_config"])
        model.load_state_dict(ckpt["model"], strict=True)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"{path}: weights do not fit model {ckpt['model_config'].get('name')!r} "
                         f"({str(exc).splitlines()[0]})") from None
    return model.to(device).eval()


def load_into(path: str | os.PathLike, model: nn.Module, optimizer: torch.optim.Optimizer | None = None) -> dict:
    """Load weights (and optimizer state) into existing objects; the architecture must match.

    Returns the checkpoint dict (for step / extra). Raises ValueError on a mismatch.
    """
    target = _unwrap(model)
    ckpt = load(path, expect=target.config.name)
    if ckpt["model_config"] != dataclasses.asdict(target.config):
        raise ValueError(f"{path}: checkpoint config differs from the model being trained "
                         f"({target.config.name}); start a new output folder or match the config")
    target.load_state_dict(ckpt["model"], strict=True)
    if optimizer is not None:
        if ckpt["optimizer"] is None:
            raise ValueError(f"{path}: has no optimizer state to resume from")
        optimizer.load_state_dict(ckpt["optimizer"])
    return ckpt
