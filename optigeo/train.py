"""Training loop: `train(TrainConfig) -> TrainResult`, reading top to bottom.

AdamW with separate encoder / head learning rates halved every `lr_halve_every`
steps (paper: 1e-5 / 1e-4, halved every 20K), gradient clipping, optional bf16
autocast (CPU AMX or CUDA), DDP under `torchrun` (WORLD_SIZE > 1), atomic
checkpoints and exact resume: the data stream is a pure function of the step
(`MixtureSampler` keys strided by rank), and model, optimizer, scheduler, step
and the torch/numpy/python RNG states are all restored, so a resumed run
reproduces the loss curve of an uninterrupted one.

The loss is `optigeo.losses.total_loss` with the batch's `sky` as the mask
loss's negatives and, for metric models, the scale head's output for the
metric scale term (so the head learns metres, not only the relative geometry).

Outputs in `cfg.out`: config.json (resolved config), last.pt, losses.jsonl, tb/.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from optigeo import checkpoint
from optigeo.atomic import read_json_object
from optigeo.augment import AugmentConfig
from optigeo.data import MixtureDataset, TorchDepthDataset
from optigeo.models import MODEL_CONFIGS, build_model
from optigeo.onnx_import import batch_norms, import_onnx

AMP_MODES = ("bf16", "none")
DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    model: a key of MODEL_CONFIGS; model_overrides: ModelConfig field overrides.
    encoder_weights: optional local encoder weights file (DINOv3 in timm format).
    init: optional checkpoint whose model weights start this run (a fine-tune: same model
        and overrides; the optimizer, schedule and step count start fresh), or an ONNX file
        `optigeo export` wrote (`optigeo.onnx_import`; needs freeze_norm).
    freeze_norm: BatchNorm layers keep their running statistics (eval mode) while their
        scale and shift are learnt; required from an ONNX init, whose statistics are folded.
    data: dataset folders; data_weights: their sampling weights (default equal).
    augment: AugmentConfig fields (patch defaults to the model's), or None for none.
    out: output folder. steps: total optimizer steps. batch_size: per process.
    lr_encoder / lr_head: initial learning rates; lr_halve_every: steps per halving.
    weight_decay: AdamW decay. grad_clip: max global grad norm (0 = off).
    amp: "bf16" autocast (fp32 on a CPU without native bf16) or "none". device: "auto" | "cpu" | "cuda".
    ckpt_every / log_every: in steps. seed: the one seed. threads: torch CPU threads.
    num_workers: DataLoader workers. progress: tqdm bar.
    loss: LossConfig fields; "weights" {label type: {term: weight}} changes those terms of
        the default rows (`losses.override_weights`).
    """

    model: str
    data: tuple[str, ...]
    out: str
    steps: int = 1000
    batch_size: int = 8
    model_overrides: dict = field(default_factory=dict)
    encoder_weights: str | None = None
    init: str | None = None
    freeze_norm: bool = False
    data_weights: tuple[float, ...] | None = None
    augment: dict | None = None
    lr_encoder: float = 1e-5
    lr_head: float = 1e-4
    lr_halve_every: int = 20_000
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    amp: Literal["bf16", "none"] = "bf16"
    device: Literal["auto", "cpu", "cuda"] = "auto"
    ckpt_every: int = 500
    log_every: int = 10
    seed: int = 0
    threads: int = 2
    num_workers: int = 0
    loss: dict = field(default_factory=dict)
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", tuple(str(d) for d in ((self.data,) if isinstance(self.data, str)
                                                               else self.data)))
        if self.data_weights is not None:
            object.__setattr__(self, "data_weights", tuple(float(w) for w in self.data_weights))
        if self.model not in MODEL_CONFIGS:
            raise ValueError(f"TrainConfig.model={self.model!r} unknown; valid: {sorted(MODEL_CONFIGS)}")
        checks = {
            "data": (len(self.data) >= 1, "at least one dataset folder"),
            "data_weights": (self.data_weights is None or len(self.data_weights) == len(self.data),
                             f"None or {len(self.data)} weights"),
            "steps": (self.steps >= 1, ">= 1"), "batch_size": (self.batch_size >= 1, ">= 1"),
            "lr_encoder": (0 <= self.lr_encoder <= 1, "[0, 1]"), "lr_head": (0 < self.lr_head <= 1, "(0, 1]"),
            "lr_halve_every": (self.lr_halve_every >= 1, ">= 1"),
            "weight_decay": (0 <= self.weight_decay <= 1, "[0, 1]"),
            "grad_clip": (self.grad_clip >= 0, ">= 0 (0 = off)"),
            "amp": (self.amp in AMP_MODES, f"one of {AMP_MODES}"),
            "device": (self.device in DEVICES, f"one of {DEVICES}"),
            "ckpt_every": (self.ckpt_every >= 1, ">= 1"), "log_every": (self.log_every >= 1, ">= 1"),
            "threads": (1 <= self.threads <= 256, "1..256"), "num_workers": (0 <= self.num_workers <= 64, "0..64"),
        }
        for name, (ok, allowed) in checks.items():
            if not ok:
                raise ValueError(f"TrainConfig.{name}={getattr(self, name)!r} invalid; expected {allowed}")
        if self.init is not None and self.init.endswith(".onnx") and not self.freeze_norm:
            raise ValueError(f"TrainConfig.init={self.init!r} is an ONNX file, whose BatchNorm statistics the "
                             "export folded away; set freeze_norm=true to fine-tune it")
        loss_config(self.loss)  # a bad loss field fails here, before a run folder is made

    @classmethod
    def from_dict(cls, d: dict, where: str = "config") -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{where}: unknown TrainConfig fields {unknown}; valid: {sorted(known)}")
        missing = sorted(f.name for f in dataclasses.fields(cls)
                         if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
                         and f.name not in d)
        if missing:
            raise ValueError(f"{where}: missing required TrainConfig fields {missing}")
        return cls(**d)

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> "TrainConfig":
        path = Path(path)
        d = read_json_object(path, "train config")
        # relative data/out paths are relative to the working directory (as on the CLI)
        return cls.from_dict(d, where=str(path))


@dataclass
class TrainResult:
    """What a run did: losses[i] is the total loss at step steps_run[i] (1-based), terms[i] its parts."""

    out: Path
    start_step: int
    final_step: int
    steps_run: list[int]
    losses: list[float]
    terms: list[dict[str, float]]
    checkpoint: Path
    seconds: float
    sec_per_step: float
    bf16: bool  # whether autocast ran in bf16 (cfg.amp, unless the CPU has no native bf16)


def seed_everything(seed: int) -> None:
    """The one seeding function: python, numpy (legacy global) and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_state() -> dict:
    """RNG states as checkpoint-safe builtins/tensors."""
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    state = {"torch": torch.get_rng_state(), "python": random.getstate(),
             "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(gauss)]}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    name, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


class _StepKeys(torch.utils.data.Sampler):
    """Infinite keys for this rank from step `start`: draw k = (step*world + rank)*B + j.

    The rank-strided mixture stream plays the role of a DistributedSampler while
    keeping every sample a pure function of (seed, step), hence exact resume.
    """

    def __init__(self, mixture_sampler, batch: int, rank: int, world: int, start: int) -> None:
        self.ms, self.batch, self.rank, self.world, self.start = mixture_sampler, batch, rank, world, start

    def __iter__(self):
        step = self.start
        while True:
            for j in range(self.batch):
                yield self.ms.key((step * self.world + self.rank) * self.batch + j)
            step += 1


def _dist_env() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return world, int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))


def native_cpu_bf16() -> bool:
    """Whether this CPU computes bf16 natively (AVX512-BF16 or AMX tiles); elsewhere torch emulates it."""
    cpu = torch.cpu
    return any(getattr(cpu, name, lambda: False)() for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))


def _use_bf16(cfg: TrainConfig, device: torch.device, rank: int) -> bool:
    """cfg.amp == "bf16" autocasts, except on a CPU that would emulate bf16: there (AVX2 only) a step
    runs an order of magnitude slower than in fp32 (docs/training.md), so the run trains in fp32 and says so."""
    if cfg.amp != "bf16":
        return False
    if device.type == "cpu" and not native_cpu_bf16():
        if rank == 0:
            print("train: amp='bf16' but this CPU has no native bf16 (AVX512-BF16 or AMX), where torch "
                  "emulates it far slower than fp32; training in fp32", file=sys.stderr)
        return False
    return True


def _device(cfg: TrainConfig, local_rank: int) -> torch.device:
    if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise ValueError("TrainConfig.device='cuda' but no CUDA device is available")
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def loss_config(loss: dict):
    """`TrainConfig.loss` as a `losses.LossConfig`; ValueError naming the bad field."""
    from optigeo import losses
    kw = dict(loss)
    try:
        if "weights" in kw:
            kw["weights"] = losses.override_weights(kw["weights"])
        return losses.LossConfig(**kw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"TrainConfig.loss: {exc}") from None


def _loss_fn(cfg: TrainConfig):
    """(points, logits, batch, step) -> (loss, terms); patch sampling seeded by (seed, step)."""
    from optigeo import losses
    loss_cfg = loss_config(cfg.loss)

    def fn(pts, logits, batch, step, log_scale=None):
        gen = torch.Generator(device=pts.device).manual_seed(cfg.seed * 1_000_003 + step)
        return losses.total_loss(pts, logits, batch["points"], batch["mask"], batch["label_type"],
                                 batch["K"], loss_cfg, generator=gen, gt_sky=batch["sky"], log_scale=log_scale,
                                 gt_transparent=batch["transparent"])
    return fn


class _ScaleTap:
    """Keeps the scale head's log-scale (B,) of the last forward (metric models; else None).

    `forward()` returns only the scaled points (it is the exported graph), so the
    metric scale loss reads the head's third output through a forward hook.
    """

    def __init__(self, model) -> None:
        self.log_scale = None
        if getattr(model.head, "scale_out", None) is not None:
            model.head.register_forward_hook(self._keep)

    def _keep(self, module, inputs, outputs) -> None:
        self.log_scale = outputs[2]

    def take(self):
        value, self.log_scale = self.log_scale, None
        return None if value is None else value.float()


def _data(cfg: TrainConfig, patch: int):
    aug = None if cfg.augment is None else AugmentConfig(**{"patch": patch, **cfg.augment})
    sets = [TorchDepthDataset(d, aug, train=True, seed=cfg.seed) for d in cfg.data]
    return MixtureDataset(sets, cfg.data_weights or [1.0] * len(sets))


def _load_init(cfg: TrainConfig, model) -> None:
    """The init weights into `model`: a checkpoint's, or an exported ONNX file's."""
    if not cfg.init.endswith(".onnx"):
        checkpoint.load_into(cfg.init, model)
        return
    with torch.random.fork_rng(devices=[]):  # building the import's probe draws weights: not the run's RNG
        imported = import_onnx(cfg.init, cfg.model, cfg.model_overrides)
    model.load_state_dict(imported.state_dict(), strict=True)


def _check_resume(cfg: TrainConfig, saved: dict, where: Path) -> None:
    mine = json.loads(json.dumps(dataclasses.asdict(cfg)))
    diff = sorted(k for k in set(mine) | set(saved) if k not in ("steps", "progress") and mine.get(k) != saved.get(k))
    if diff:
        raise ValueError(f"{where}: cannot resume, config fields differ from the saved run: {diff}")


def train(cfg: TrainConfig, resume: bool = False) -> TrainResult:
    """Train `cfg.model` on `cfg.data`; with resume=True continue from cfg.out/last.pt."""
    world, rank, local_rank = _dist_env()
    if world > 1:
        import torch.distributed as dist
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    torch.set_num_threads(cfg.threads)
    torch.set_flush_denormal(True)  # denormal Adam moments can slow CPU steps by >10x
    device = _device(cfg, local_rank)
    bf16 = _use_bf16(cfg, device, rank)
    out = Path(cfg.out)
    last = out / "last.pt"
    if resume and not last.is_file():
        raise FileNotFoundError(f"--resume: no checkpoint at {last}")
    if not resume and last.is_file():
        raise FileExistsError(f"{last} exists; pass resume=True (--resume) or choose another out folder")

    seed_everything(cfg.seed + rank)
    model = build_model(cfg.model, weights=cfg.encoder_weights, **cfg.model_overrides).to(device)
    enc_ids = {id(p) for p in model.encoder.parameters()}
    head_params = [p for p in model.parameters() if id(p) not in enc_ids]
    opt = torch.optim.AdamW([{"params": list(model.encoder.parameters()), "lr": cfg.lr_encoder, "name": "encoder"},
                             {"params": head_params, "lr": cfg.lr_head, "name": "head"}],
                            weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 ** (s // cfg.lr_halve_every))
    start = 0
    if cfg.init is not None and not resume:  # on resume the run's own checkpoint holds the weights
        try:
            _load_init(cfg, model)
        except ValueError as exc:
            raise ValueError(f"TrainConfig.init: {exc}") from None
    if resume:
        _check_resume(cfg, json.loads((out / "config.json").read_text()), out / "config.json")
        ckpt = checkpoint.load_into(last, model, opt)
        start = int(ckpt["step"])
        sched.load_state_dict(ckpt["extra"]["scheduler"])
        set_rng_state(ckpt["extra"]["rng"][rank] if rank < len(ckpt["extra"]["rng"]) else ckpt["extra"]["rng"][0])
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        _truncate_log(out / "losses.jsonl", start)  # drop steps logged after the checkpoint
        (out / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=2) + "\n")
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[local_rank] if device.type == "cuda" else None)

    loss_fn = _loss_fn(cfg)
    scale_tap = _ScaleTap(model)
    mix = _data(cfg, model.config.patch_size)
    loader = torch.utils.data.DataLoader(
        mix, batch_size=cfg.batch_size, num_workers=cfg.num_workers,
        sampler=_StepKeys(mix.sampler(cfg.seed), cfg.batch_size, rank, world, start),
        generator=torch.Generator().manual_seed(cfg.seed))
    writer = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter
        writer = SummaryWriter(str(out / "tb"), purge_step=start + 1)
    bar = tqdm(total=cfg.steps, initial=start, disable=rank != 0 or not cfg.progress, desc=f"train {cfg.model}")
    steps_run, losses, term_log = [], [], []
    t0 = time.perf_counter()
    log = open(out / "losses.jsonl", "a") if rank == 0 else None
    step = start
    try:
        batches = iter(loader)
        net.train()
        if cfg.freeze_norm:
            for m in batch_norms(model):
                m.eval()
        while step < cfg.steps:
            batch = next(batches)
            batch = {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                points, logits = net(batch["image"])
            loss, terms = loss_fn(points.float(), logits.float(), batch, step, scale_tap.take())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = (torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip) if cfg.grad_clip > 0
                     else torch.zeros(()))
            opt.step()
            sched.step()
            step += 1
            value = float(loss.detach())
            terms = {k: float(v) for k, v in terms.items()}
            steps_run.append(step)
            losses.append(value)
            term_log.append(terms)
            bar.update(1)
            if rank == 0:
                log.write(json.dumps({"step": step, "loss": value, "terms": terms}) + "\n")
                log.flush()
                if step % cfg.log_every == 0 or step == cfg.steps:
                    bar.set_postfix(loss=f"{value:.4f}")
                    writer.add_scalar("loss/total", value, step)
                    for k, v in terms.items():
                        writer.add_scalar(f"loss/{k}", v, step)
                    writer.add_scalar("optim/grad_norm", float(gnorm), step)
                    for g in opt.param_groups:
                        writer.add_scalar(f"lr/{g['name']}", g["lr"], step)
            if step % cfg.ckpt_every == 0 or step == cfg.steps:
                _save(last, model, opt, sched, step, cfg, world, rank)
    finally:
        bar.close()
        if writer is not None:
            writer.close()
        if log is not None:
            log.close()
        if world > 1:
            import torch.distributed as dist
            dist.destroy_process_group()
    seconds = time.perf_counter() - t0
    return TrainResult(out, start, step, steps_run, losses, term_log, last, seconds, seconds / max(1, len(steps_run)),
                       bf16)


def _truncate_log(path: Path, step: int) -> None:
    if path.is_file():
        keep = [line for line in path.read_text().splitlines() if line and json.loads(line)["step"] <= step]
        tmp = path.with_suffix(".tmp")
        tmp.write_text("".join(line + "\n" for line in keep))
        os.replace(tmp, path)


def _save(path: Path, model, opt, sched, step: int, cfg: TrainConfig, world: int, rank: int) -> None:
    rngs = [rng_state()]
    if world > 1:
        import torch.distributed as dist
        gathered = [None] * world
        dist.all_gather_object(gathered, rngs[0])
        rngs = gathered
    if rank == 0:
        checkpoint.save(path, model, opt, step,
                        extra={"scheduler": sched.state_dict(), "rng": rngs, "train_config": dataclasses.asdict(cfg)})
    if world > 1:
        import torch.distributed as dist
        dist.barrier()
