"""Training of estimator B (lifting pre-training and the full model); checkpoints are
:mod:`pipeline.fisheye.checkpoint`, evaluation :mod:`pipeline.fisheye.evaluate`.

    cfg = TrainConfig(kind="lifting", model=FisheyeConfig(), steps=20_000)
    pairs = MocapPairs("train", length=cfg.steps * cfg.batch_size)
    result = train(cfg, lambda step: pairs.batch(range(step * 64, step * 64 + 64)), out="runs/lift.pt")
    model, ckpt = load_model("runs/lift.pt")
    print(evaluate(model, MocapPairs("test", length=4096).batches(256))["mpjpe_mm"])

A batch is a dict like :class:`pipeline.common.dataset.PoseDataset`'s collated samples: ``joints_2d`` (B, J, 2)
pixels of the network input image, ``visibility`` (B, J), ``joints_3d_cam`` (B, J, 3) metres (OpenCV
camera frame), ``intrinsics`` (B, 8), ``image_size`` (B, 2) (W, H), ``id`` (B strings), plus ``image``
(B, 3, H, W) in [0, 1] for the full model and optionally ``has_3d`` (B,) bools.

Checkpoints are two files: ``NAME.pt`` (``torch.save`` of a dict of plain types and tensors: the model
and optimizer state dicts, the step, RNG state and the config; read back with
``torch.load(..., weights_only=True)``) and ``NAME.json`` next to it (format, kind, config, step,
joint names, metrics: human-readable, and checked against the ``.pt`` on load). Both are written
atomically. Every failure to read one raises :class:`~pipeline.fisheye.checkpoint.CheckpointError`
naming the file and what is
wrong (missing, truncated/corrupt, not a fisheye checkpoint, JSON/.pt disagreement, architecture
or state-dict mismatch with the requested model).
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from datagen.dataset.sampling import sample_seed
from pipeline.fisheye.checkpoint import (
    CheckpointError,
    TrainConfig,
    _apply_state,
    _arch_diff,
    read_checkpoint,
    save_checkpoint,
)
from pipeline.fisheye.losses import total_loss
from pipeline.fisheye.model import (
    FisheyeConfig,
    FisheyePoseNet,
    LiftingCalibrationNet,
    build_model,
    lifting_inputs,
    model_kind,
)

Batch = dict[str, Any]
BatchSource = Callable[[int], Batch] | Iterable[Batch]


# --------------------------------------------------------------------------- data parallel (torchrun)


def world_size() -> int:
    """Number of data-parallel processes: ``WORLD_SIZE`` as set by ``torchrun`` (1 without it)."""
    return max(1, int(os.environ.get("WORLD_SIZE", "1")))


def _init_distributed(device: torch.device) -> tuple[int, int, torch.device]:
    """Join the ``torchrun`` process group (NCCL on GPUs, Gloo on CPUs); returns (rank, world, device)."""
    world = world_size()
    if world == 1:
        return 0, 1, device
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    rank = dist.get_rank()
    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    return rank, world, device


def _average_gradients(model: nn.Module, world: int) -> None:
    """All-reduce every gradient and divide by the world size (what DistributedDataParallel does)."""
    import torch.distributed as dist

    for p in model.parameters():
        if p.grad is not None:
            dist.all_reduce(p.grad)
            p.grad.div_(world)


def _rank_slice(batch: Batch, rank: int, world: int) -> Batch:
    """Rank ``rank``'s share of a global batch: rows rank, rank + world, ..."""
    n = len(batch["joints_2d"])
    if n < world:
        raise ValueError(f"data parallel: a batch of {n} cannot be split over {world} processes")
    return subset_batch(batch, list(range(rank, n, world)))


# --------------------------------------------------------------------------- batches


def has_3d_mask(ids: Sequence[str], fraction: float, seed: int = 0) -> torch.Tensor:
    """(B,) bools: True for the ~``fraction`` of sample ids that keep their 3D label (stable hash of seed, id)."""
    if fraction >= 1.0:
        return torch.ones(len(ids), dtype=torch.bool)
    limit = fraction * 2**32
    return torch.tensor([zlib.crc32(f"{seed}:{i}".encode()) < limit for i in ids], dtype=torch.bool)


def subset_batch(batch: Batch, index: torch.Tensor | Sequence[int]) -> Batch:
    """Rows ``index`` of a batch dict (tensors indexed on dim 0, lists picked element-wise)."""
    idx = torch.as_tensor(index, dtype=torch.long)
    out: Batch = {}
    for k, v in batch.items():
        if isinstance(v, torch.Tensor):
            out[k] = v[idx]
        elif isinstance(v, (list, tuple)):
            out[k] = [v[int(i)] for i in idx]
        else:
            out[k] = v
    return out


class PooledBatches:
    """Step -> batch over a fixed pool of samples (one batch dict), reshuffled every epoch.

    ``PooledBatches(pairs.batch(range(20_000)), 64, seed)(step)`` is deterministic in ``step``,
    so a resumed run sees exactly the batches the uninterrupted one would have.
    """

    def __init__(self, pool: Batch, batch_size: int, seed: int = 0) -> None:
        self.pool = pool
        self.n = len(pool["joints_2d"])
        if self.n < 1 or batch_size < 1:
            raise ValueError(f"PooledBatches: need a non-empty pool and batch_size >= 1 (pool {self.n})")
        self.batch_size, self.seed = batch_size, seed
        self._perms: dict[int, np.ndarray] = {}

    def _perm(self, epoch: int) -> np.ndarray:
        if epoch not in self._perms:
            if len(self._perms) > 4:
                self._perms.clear()
            self._perms[epoch] = np.random.default_rng(sample_seed(self.seed, epoch)).permutation(self.n)
        return self._perms[epoch]

    def __call__(self, step: int) -> Batch:
        """The batch of optimisation step ``step``."""
        pos = np.arange(step * self.batch_size, (step + 1) * self.batch_size)
        epoch, rest = np.divmod(pos, self.n)
        idx = [int(self._perm(int(e))[r]) for e, r in zip(epoch, rest, strict=True)]
        return subset_batch(self.pool, idx)


class _FromPosition(torch.utils.data.Sampler[int]):
    """Indices from position ``start`` of the endless sequence epoch 0, epoch 1, ... (each a permutation or range)."""

    def __init__(self, n: int, start: int, shuffle: bool, seed: int) -> None:
        self.n, self.start, self.shuffle, self.seed = n, start, shuffle, seed

    def __iter__(self) -> Iterator[int]:
        epoch, pos = divmod(self.start, self.n)
        while True:
            order = (np.random.default_rng(sample_seed(self.seed, epoch)).permutation(self.n) if self.shuffle
                     else np.arange(self.n))
            for i in order[pos:]:
                yield int(i)
            epoch, pos = epoch + 1, 0


class StepLoader:
    """Step -> batch over a map-style dataset through a ``DataLoader`` (worker processes, default collate).

    Step ``s`` holds positions [s B, (s + 1) B) of the sequence epoch 0, epoch 1, ... where an
    epoch is ``range(len(dataset))`` or, with ``shuffle``, its permutation seeded by (seed, epoch).
    Asking for consecutive steps streams from one loader; any other step (a resume) starts a new
    one there, so the batches of a step never depend on where a run started. Use it for
    :class:`~pipeline.fisheye.mocap_pretrain.MocapPairs` (``shuffle=False``: every index is already
    an independent draw) and for :class:`pipeline.common.dataset.PoseDataset` (``shuffle=True``).
    """

    def __init__(self, dataset: torch.utils.data.Dataset, batch_size: int, num_workers: int = 0,
                 shuffle: bool = False, seed: int = 0) -> None:
        self.dataset, self.batch_size, self.num_workers = dataset, batch_size, num_workers
        self.shuffle, self.seed = shuffle, seed
        self._iter: Iterator[Batch] | None = None
        self._next = -1

    def __call__(self, step: int) -> Batch:
        """The batch of optimisation step ``step``."""
        if self._iter is None or step != self._next:
            sampler = _FromPosition(len(self.dataset), step * self.batch_size, self.shuffle, self.seed)
            loader = torch.utils.data.DataLoader(self.dataset, batch_size=self.batch_size, sampler=sampler,
                                                 num_workers=self.num_workers,
                                                 persistent_workers=False, drop_last=True)
            self._iter = iter(loader)
        self._next = step + 1
        return next(self._iter)


def _check_image_size(batch: Batch, config: FisheyeConfig) -> None:
    size = batch.get("image_size")
    if size is None:
        return
    size = torch.as_tensor(size).reshape(-1, 2).cpu()
    want = torch.tensor(config.image_size)
    if not bool((size == want).all()):
        bad = size[(size != want).any(dim=1)][0].tolist()
        raise ValueError(f"batch pixels refer to a {bad[0]}x{bad[1]} image, the model's input is "
                         f"{config.image_size[0]}x{config.image_size[1]}; resize the images and scale "
                         "joints_2d / intrinsics to the network input")


def _to(batch: Batch, device: torch.device) -> Batch:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def forward_batch(model: nn.Module, batch: Batch, input_noise_px: float = 0.0,
                  generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """Run a fisheye model on a batch (see the module docstring); returns the model's output dict.

    A :class:`LiftingCalibrationNet` gets :func:`~pipeline.fisheye.model.lifting_inputs` of the
    batch's ground-truth 2D (plus ``input_noise_px`` Gaussian noise); a :class:`FisheyePoseNet`
    gets ``batch["image"]``.
    """
    config: FisheyeConfig = model.config
    _check_image_size(batch, config)
    if isinstance(model, FisheyePoseNet):
        if "image" not in batch:
            raise ValueError("forward_batch: the full model needs batch['image'] (B, 3, H, W)")
        return model(batch["image"])
    if isinstance(model, LiftingCalibrationNet):
        uv = batch["joints_2d"]
        if input_noise_px > 0:
            noise = torch.randn(uv.shape, generator=generator, dtype=uv.dtype).to(uv.device)
            uv = uv + input_noise_px * noise
        xy, conf = lifting_inputs(uv, batch["visibility"], config.image_size)
        return model(xy, conf)
    raise TypeError(f"forward_batch: not a fisheye model: {type(model).__name__}")


def train_step(model: nn.Module, optimizer: torch.optim.Optimizer, batch: Batch, config: TrainConfig,
               step: int = 0, world: int = 1) -> dict[str, float]:
    """One optimisation step; returns the loss parts (unweighted) and ``total`` as floats.

    ``world > 1`` (under ``torchrun``): ``batch`` is this process's share and the gradients are
    averaged over the processes before the update, so every process keeps identical weights.
    """
    model.train()
    device = next(model.parameters()).device
    batch = _to(batch, device)
    gen = torch.Generator().manual_seed(sample_seed(config.seed, step) & 0x7FFF_FFFF_FFFF_FFFF)
    outputs = forward_batch(model, batch, config.input_noise_px, gen)
    has_3d = batch.get("has_3d")
    if has_3d is None and config.fraction_3d < 1.0:
        has_3d = has_3d_mask(batch["id"], config.fraction_3d, config.seed).to(device)
    calib_param = model.lifting.calib_param if isinstance(model, FisheyePoseNet) else model.calib_param
    loss, parts = total_loss(outputs, batch, config.loss, config.model.image_size, has_3d, calib_param)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if world > 1:
        _average_gradients(model, world)
    optimizer.step()
    if has_3d is not None:
        parts["frac_3d"] = float(torch.as_tensor(has_3d).float().mean())
    return parts


@dataclass
class TrainResult:
    """What :func:`train` returns: the model, its optimizer, the last step and per-step losses."""

    model: nn.Module
    optimizer: torch.optim.Optimizer
    step: int
    history: list[dict[str, float]]
    checkpoint: Path | None


def make_optimizer(model: nn.Module, config: TrainConfig) -> torch.optim.Optimizer:
    """Adam with the config's learning rate (paper: 5e-4)."""
    return torch.optim.Adam(model.parameters(), lr=config.lr)


def _resume_from(resume: str | Path, config: TrainConfig,
                 device: torch.device) -> tuple[nn.Module, torch.optim.Optimizer, int]:
    """Model, optimizer and step of checkpoint ``resume`` for :func:`train`; restores its RNG states."""
    data = read_checkpoint(resume)
    diff = _arch_diff(data, config.kind, config.model)
    if diff:
        raise CheckpointError(f"{Path(resume)}: cannot resume: architecture differs from the run's config "
                              f"(checkpoint vs run): {'; '.join(diff)}")
    model = build_model(config.kind, config.model)
    _apply_state(model, data.model_state, Path(resume))
    model.to(device)
    optimizer = make_optimizer(model, config)
    if data.optimizer_state is not None:
        try:
            optimizer.load_state_dict(data.optimizer_state)
        except (ValueError, KeyError, RuntimeError) as exc:
            raise CheckpointError(f"{Path(resume)}: optimizer state does not fit the model: {exc}") from None
    if data.rng_state is not None:
        torch.set_rng_state(data.rng_state)
    cuda_states = data.cuda_rng_state or []
    if cuda_states and torch.cuda.is_available() and len(cuda_states) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda_states)
    return model, optimizer, data.step


def _fresh_start(config: TrainConfig, model: nn.Module | None,
                 device: torch.device) -> tuple[nn.Module, torch.optim.Optimizer]:
    """Seed torch's RNG with ``config.seed``; ``model`` (checked against the config) or fresh weights, and Adam."""
    torch.manual_seed(config.seed)
    if model is None:
        model = build_model(config.kind, config.model)
    elif model_kind(model) != config.kind:
        raise ValueError(f"train: model is a {model_kind(model)!r} model, config.kind is {config.kind!r}")
    elif model.config != config.model:
        raise ValueError("train: model.config differs from config.model: "
                         + "; ".join(model.config.architecture_diff(config.model)))
    model.to(device)
    return model, make_optimizer(model, config)


def _set_output_stats(lifting: nn.Module, first: Batch, config: TrainConfig) -> None:
    """Set a fresh lifting network's 3D output statistics from the first batch's usable 3D labels."""
    j3 = torch.as_tensor(first["joints_3d_cam"])
    keep = first.get("has_3d")
    if keep is None and config.fraction_3d < 1.0:
        keep = has_3d_mask(first["id"], config.fraction_3d, config.seed)
    if keep is not None:  # only samples whose 3D label the run may use
        j3 = j3[torch.as_tensor(keep, dtype=torch.bool).cpu()]
    if len(j3):
        lifting.set_output_stats(j3)


def train(config: TrainConfig, batches: BatchSource, out: str | Path | None = None,
          resume: str | Path | None = None, model: nn.Module | None = None, device: str | torch.device = "cpu",
          progress: bool = True, metrics: Callable[[nn.Module], dict[str, Any]] | None = None) -> TrainResult:
    """Train from step 0 (or a checkpoint's step) up to ``config.steps``.

    A fresh run seeds torch's global RNG with ``config.seed`` (initial weights, dropout); a resumed
    one restores the checkpoint's RNG state.

    Args:
        config: the run.
        batches: ``step -> batch`` (deterministic: a resumed run repeats the uninterrupted one
            exactly) or an iterable of batches (consumed from its start, also on resume).
        out: checkpoint path (``NAME.pt``; ``NAME.json`` goes next to it), written every
            ``config.save_every`` steps and at the end; None = no checkpoint.
        resume: checkpoint to continue from (model, optimizer, step, RNG); its architecture must
            equal ``config.model`` / ``config.kind`` (else :class:`CheckpointError`).
        model: start from this model instead of fresh weights (e.g. a full model whose lifting part
            was loaded with :func:`load_lifting_weights`); ignored with ``resume``. A model whose 3D
            output statistics are not set yet (fresh) takes them from the first batch's samples
            with usable 3D labels (:meth:`~pipeline.fisheye.model.LiftingCalibrationNet.set_output_stats`).
        device: where to train.
        progress: show a tqdm bar.
        metrics: optional ``model -> dict`` stored in the final checkpoint's JSON (e.g. evaluate).

    Under ``torchrun`` (``WORLD_SIZE`` > 1) every process runs this with the same arguments: the
    same seed gives every process the same initial weights, each step's global batch is split
    over the processes (rows ``rank::world``), gradients are averaged before each update, and only
    rank 0 writes checkpoints and shows progress. Batch norm statistics stay per process (as with
    ``DistributedDataParallel`` without SyncBatchNorm).
    """
    device = torch.device(device)
    rank, world, device = _init_distributed(device)
    if world > 1:
        progress = progress and rank == 0
        out = out if rank == 0 else None
    start = 0
    if resume is not None:
        model, optimizer, start = _resume_from(resume, config, device)
    else:
        model, optimizer = _fresh_start(config, model, device)
    history: list[dict[str, float]] = []
    iterator = None if callable(batches) else iter(batches)
    first: Batch | None = None
    lifting = model.lifting if isinstance(model, FisheyePoseNet) else model
    if resume is None and not bool(lifting.out_stats_set) and start < config.steps:
        first = batches(start) if iterator is None else next(iterator)
        _set_output_stats(lifting, first, config)
    ckpt = Path(out) if out is not None else None
    bar = tqdm(range(start, config.steps), initial=start, total=config.steps, disable=not progress,
               desc=f"fisheye {config.kind}", dynamic_ncols=True)
    final_step = start
    for step in bar:
        if first is not None:
            batch, first = first, None
        else:
            batch = batches(step) if iterator is None else next(iterator)
        if world > 1:
            batch = _rank_slice(batch, rank, world)
        if config.lr_final is not None:
            for group in optimizer.param_groups:
                group["lr"] = config.lr_at(step)
        parts = train_step(model, optimizer, batch, config, step, world)
        parts["step"] = step
        history.append(parts)
        final_step = step + 1
        bar.set_postfix(loss=f"{parts['total']:.4g}", refresh=False)
        if ckpt is not None and config.save_every and final_step % config.save_every == 0 and final_step < config.steps:
            save_checkpoint(ckpt, model, config, optimizer, final_step)
    bar.close()
    if ckpt is not None:
        extra = metrics(model) if metrics is not None else None
        save_checkpoint(ckpt, model, config, optimizer, final_step, metrics=extra)
    return TrainResult(model=model, optimizer=optimizer, step=final_step, history=history, checkpoint=ckpt)


__all__ = [
    "PooledBatches", "StepLoader", "TrainResult", "forward_batch", "has_3d_mask", "make_optimizer", "subset_batch",
    "train", "train_step"
]
