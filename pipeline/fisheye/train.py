"""Training, checkpoints and evaluation of estimator B (lifting pre-training and the full model).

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
atomically. Every failure to read one raises :class:`CheckpointError` naming the file and what is
wrong (missing, truncated/corrupt, not a fisheye checkpoint, JSON/.pt disagreement, architecture
or state-dict mismatch with the requested model).
"""

from __future__ import annotations

import dataclasses
import math
import os
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from datagen.atomic import atomic_write, atomic_write_json
from datagen.mocap import load_target
from datagen.sampling import sample_seed
from pipeline.common.checkpoints import read_checkpoint_pair, reject_unknown_fields
from pipeline.fisheye.losses import LossWeights, project_with_calib, total_loss
from pipeline.fisheye.model import (
    CALIB_NAMES,
    MODEL_KINDS,
    FisheyeConfig,
    FisheyePoseNet,
    LiftingCalibrationNet,
    build_model,
    lifting_inputs,
    model_kind,
)

#: ``format`` field of fisheye checkpoints.
CHECKPOINT_FORMAT = "posesynth-fisheye-checkpoint"
CHECKPOINT_VERSION = 1

Batch = dict[str, Any]
BatchSource = Callable[[int], Batch] | Iterable[Batch]


class CheckpointError(ValueError):
    """A checkpoint cannot be used; the message names the file and the problem."""


# --------------------------------------------------------------------------- config


@dataclass
class TrainConfig:
    """Everything a training run needs besides its data (JSON-able).

    Attributes:
        kind: ``"lifting"`` (LiftingCalibrationNet on 2D joints, e.g. mocap pre-training) or
            ``"full"`` (FisheyePoseNet on images).
        model: the architecture.
        loss: loss weights (see :mod:`pipeline.fisheye.losses` for units).
        lr: Adam learning rate (paper: 5e-4).
        batch_size: samples per step (paper: 64).
        steps: total optimisation steps of the run (a resumed run continues up to it).
        fraction_3d: share of samples whose 3D label is used (paper's ablation: 0.8); chosen per
            sample id by a stable hash, so a sample keeps or lacks its 3D label for the whole run.
        input_noise_px: lifting only: std of Gaussian noise (pixels) added to the ground-truth 2D
            inputs (not to the L_ac targets), to mimic heatmap detections.
        seed: seeds the initial weights, dropout and the input noise.
        save_every: also checkpoint every n steps (0: only at the end).
    """

    kind: str = "lifting"
    model: FisheyeConfig = field(default_factory=FisheyeConfig)
    loss: LossWeights = field(default_factory=LossWeights)
    lr: float = 5e-4
    batch_size: int = 64
    steps: int = 10_000
    fraction_3d: float = 1.0
    input_noise_px: float = 0.0
    seed: int = 0
    save_every: int = 0

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"TrainConfig: kind={self.kind!r} must be one of {MODEL_KINDS}")
        if not 0.0 <= self.fraction_3d <= 1.0:
            raise ValueError(f"TrainConfig: fraction_3d={self.fraction_3d} must be in [0, 1]")
        if self.lr <= 0 or self.batch_size < 1 or self.steps < 0 or self.save_every < 0 or self.input_noise_px < 0:
            raise ValueError(f"TrainConfig: need lr > 0, batch_size >= 1, steps/save_every/input_noise_px >= 0 "
                             f"(got lr={self.lr}, batch_size={self.batch_size}, steps={self.steps}, "
                             f"save_every={self.save_every}, input_noise_px={self.input_noise_px})")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (nested ``model`` and ``loss``)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["model"] = self.model.to_dict()
        out["loss"] = self.loss.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError naming them."""
        reject_unknown_fields(cls, data)
        values = dict(data)
        if "model" in values:
            values["model"] = FisheyeConfig.from_dict(values["model"])
        if "loss" in values:
            values["loss"] = LossWeights.from_dict(values["loss"])
        return cls(**values)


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
        start = data.step
        if data.rng_state is not None:
            torch.set_rng_state(data.rng_state)
        cuda_states = data.cuda_rng_state or []
        if cuda_states and torch.cuda.is_available() and len(cuda_states) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(cuda_states)
    else:
        torch.manual_seed(config.seed)
        if model is None:
            model = build_model(config.kind, config.model)
        elif model_kind(model) != config.kind:
            raise ValueError(f"train: model is a {model_kind(model)!r} model, config.kind is {config.kind!r}")
        elif model.config != config.model:
            raise ValueError("train: model.config differs from config.model: "
                             + "; ".join(model.config.architecture_diff(config.model)))
        model.to(device)
        optimizer = make_optimizer(model, config)
    history: list[dict[str, float]] = []
    iterator = None if callable(batches) else iter(batches)
    first: Batch | None = None
    lifting = model.lifting if isinstance(model, FisheyePoseNet) else model
    if resume is None and not bool(lifting.out_stats_set) and start < config.steps:
        first = batches(start) if iterator is None else next(iterator)
        j3 = torch.as_tensor(first["joints_3d_cam"])
        keep = first.get("has_3d")
        if keep is None and config.fraction_3d < 1.0:
            keep = has_3d_mask(first["id"], config.fraction_3d, config.seed)
        if keep is not None:  # only samples whose 3D label the run may use
            j3 = j3[torch.as_tensor(keep, dtype=torch.bool).cpu()]
        if len(j3):
            lifting.set_output_stats(j3)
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


# --------------------------------------------------------------------------- checkpoints


def _json_path(path: Path) -> Path:
    if path.suffix == ".json":
        raise CheckpointError(f"{path}: give the checkpoint's .pt file; the .json sits next to it")
    return path.with_suffix(".json")


def save_checkpoint(path: str | Path, model: nn.Module, config: TrainConfig,
                    optimizer: torch.optim.Optimizer | None = None, step: int = 0,
                    metrics: dict[str, Any] | None = None) -> Path:
    """Write ``path`` (.pt state) and the JSON next to it, atomically; returns ``path``.

    ``config.kind`` / ``config.model`` must describe ``model``.
    """
    path = Path(path)
    kind = model_kind(model)
    if kind != config.kind:
        raise ValueError(f"save_checkpoint: model is {kind!r}, config.kind is {config.kind!r}")
    if model.config != config.model:
        raise ValueError("save_checkpoint: model.config differs from config.model: "
                         + "; ".join(model.config.architecture_diff(config.model)))
    cfg = config.to_dict()
    state = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "kind": kind,
        "config": cfg,
        "step": int(step),
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "rng_state": torch.get_rng_state(),
        "cuda_rng_state": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }
    atomic_write(path, lambda tmp: torch.save(state, tmp))
    meta = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "kind": kind,
        "weights": path.name,
        "step": int(step),
        "joint_names": list(load_target(config.model.joint_set).joint_names),
        "units": {"joints_3d": "metres, OpenCV camera frame", "joints_2d": "pixels of the network input",
                  "calib": list(CALIB_NAMES)},
        "config": cfg,
        "metrics": metrics or {},
        "torch_version": torch.__version__,
    }
    atomic_write_json(_json_path(path), meta)
    return path


@dataclass
class CheckpointData:
    """The validated contents of a checkpoint pair."""

    path: Path
    kind: str
    config: TrainConfig
    step: int
    model_state: dict[str, torch.Tensor]
    optimizer_state: dict[str, Any] | None
    rng_state: torch.Tensor | None
    meta: dict[str, Any]
    cuda_rng_state: list[torch.Tensor] | None = None


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> CheckpointData:
    """Read and validate ``path`` (.pt) and its JSON; raises :class:`CheckpointError` naming the file."""
    path = Path(path)
    jpath = _json_path(path)
    meta, state = read_checkpoint_pair(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
                                       ("format", "version", "kind", "config", "step", "model"), CheckpointError,
                                       "fisheye", map_location, jpath)
    for key in ("kind", "config"):
        if meta.get(key) != state[key]:
            diff = _dict_diff(meta.get(key), state[key]) if key == "config" else f"{meta.get(key)!r} vs {state[key]!r}"
            raise CheckpointError(f"{jpath} does not match {path.name}: {key} differs (JSON vs .pt): {diff}")
    try:
        config = TrainConfig.from_dict(state["config"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid config in the checkpoint: {exc}") from None
    if state["kind"] != config.kind:
        raise CheckpointError(f"{path}: kind {state['kind']!r} differs from config.kind {config.kind!r}")
    if not isinstance(state["model"], dict):
        raise CheckpointError(f"{path}: 'model' is not a state dict")
    return CheckpointData(path=path, kind=state["kind"], config=config, step=int(state["step"]),
                          model_state=state["model"], optimizer_state=state.get("optimizer"),
                          rng_state=state.get("rng_state"), meta=meta, cuda_rng_state=state.get("cuda_rng_state"))


def _dict_diff(a: Any, b: Any, prefix: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                out.append(_dict_diff(a.get(k), b.get(k), f"{prefix}{k}."))
        return "; ".join(out)
    return f"{prefix.rstrip('.')}: {a!r} vs {b!r}"


def _arch_diff(data: CheckpointData, kind: str | None, model: FisheyeConfig | None) -> list[str]:
    diff = []
    if kind is not None and data.kind != kind:
        diff.append(f"kind: {data.kind!r} != {kind!r}")
    if model is not None:
        diff += data.config.model.architecture_diff(model)
    return diff


def _apply_state(model: nn.Module, state: dict[str, torch.Tensor], path: Path, prefix: str = "") -> None:
    """Load ``state`` into ``model`` strictly, with an error naming keys and shapes that do not fit."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k} {tuple(state[k].shape)} in the file vs {tuple(own[k].shape)} in the model"
              for k in sorted(set(own) & set(state))
              if not isinstance(state[k], torch.Tensor) or state[k].shape != own[k].shape]
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"missing keys {missing[:8]}{' ...' if len(missing) > 8 else ''}")
        if unexpected:
            parts.append(f"unexpected keys {unexpected[:8]}{' ...' if len(unexpected) > 8 else ''}")
        if shapes:
            parts.append(f"shape mismatch: {'; '.join(shapes[:8])}{' ...' if len(shapes) > 8 else ''}")
        raise CheckpointError(f"{path}: weights do not fit the {prefix}{type(model).__name__}: " + "; ".join(parts))
    model.load_state_dict(state)


def load_model(path: str | Path, kind: str | None = None, expect: FisheyeConfig | None = None,
               map_location: str | torch.device = "cpu") -> tuple[nn.Module, CheckpointData]:
    """Build the checkpoint's model and load its weights (eval mode).

    ``kind`` / ``expect``: when given, the checkpoint must have this kind / architecture, else
    :class:`CheckpointError` lists the differing fields.
    """
    data = read_checkpoint(path, map_location)
    diff = _arch_diff(data, kind, expect)
    if diff:
        raise CheckpointError(f"{Path(path)}: architecture mismatch (checkpoint != requested): {'; '.join(diff)}")
    model = build_model(data.kind, data.config.model)
    _apply_state(model, data.model_state, Path(path))
    model.to(map_location).eval()
    return model, data


def load_lifting_weights(model: FisheyePoseNet, path: str | Path) -> CheckpointData:
    """Load a lifting (or full) checkpoint's lifting + calibration weights into ``model.lifting``.

    Its lifting architecture (joint set and count, hidden, blocks, confidence input, calibration
    ranges and image size) must equal the model's.
    """
    data = read_checkpoint(path)
    keys = ("joint_set", "num_joints", "hidden", "num_blocks", "use_confidence", "calib_hidden", "image_size",
            "fov_deg", "f_scale_range", "principal_range", "k1_range", "k2_range")
    a, b = data.config.model.to_dict(), model.config.to_dict()
    diff = [f"{k}: {a[k]!r} != {b[k]!r}" for k in keys if a[k] != b[k]]
    if diff:
        raise CheckpointError(f"{Path(path)}: lifting architecture mismatch (checkpoint != model): {'; '.join(diff)}")
    state = data.model_state
    if data.kind == "full":
        state = {k[len("lifting."):]: v for k, v in state.items() if k.startswith("lifting.")}
    _apply_state(model.lifting, state, Path(path), prefix="lifting part of the ")
    return data


# --------------------------------------------------------------------------- evaluation


@torch.no_grad()
def evaluate(model: nn.Module, batches: Iterable[Batch], joint_names: Sequence[str] | None = None,
             max_batches: int | None = None) -> dict[str, Any]:
    """MPJPE in mm (camera frame, no alignment, as in paper B) overall and per joint, plus 2D/calibration errors.

    Returns a dict: ``mpjpe_mm`` (mean over samples and joints of the 3D Euclidean error),
    ``per_joint_mm`` ({joint name: mm}), ``samples``, ``reproj_px`` (mean L2 pixel error of the
    prediction projected with its own calibration, over joints with visibility > 0) and
    ``calib_abs_error`` ({f, cx, cy: pixels; k1, k2}) when the batches carry ``intrinsics``, and
    ``per_clip_mm`` (the motion clip's file stem, e.g. "09_06-run", -> mm: the per-motion-category
    breakdown) when they carry ``clip``.
    """
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    names = list(joint_names) if joint_names is not None else list(load_target(model.config.joint_set).joint_names)
    sum_joint = torch.zeros(len(names), dtype=torch.float64)
    n = 0
    reproj_sum, reproj_n = 0.0, 0
    calib_sum = torch.zeros(len(CALIB_NAMES), dtype=torch.float64)
    calib_n = 0
    clip_sum: dict[str, float] = {}
    clip_n: dict[str, int] = {}
    for b, batch in enumerate(batches):
        if max_batches is not None and b >= max_batches:
            break
        batch = _to(batch, device)
        out = forward_batch(model, batch)
        err = (out["joints_3d"] - batch["joints_3d_cam"].to(out["joints_3d"].dtype)).norm(dim=-1) * 1000.0
        sum_joint += err.double().sum(dim=0).cpu()
        n += err.shape[0]
        for clip, e in zip(batch.get("clip") or [], err.double().mean(dim=1).cpu().tolist(), strict=False):
            key = Path(str(clip)).stem or "unknown"
            clip_sum[key] = clip_sum.get(key, 0.0) + e
            clip_n[key] = clip_n.get(key, 0) + 1
        vis = batch["visibility"] > 0
        uv = project_with_calib(out["joints_3d"], out["calib"])
        d = (uv - batch["joints_2d"].to(uv.dtype)).norm(dim=-1)
        reproj_sum += float(d[vis].double().sum())
        reproj_n += int(vis.sum())
        if "intrinsics" in batch:
            gt = batch["intrinsics"][:, [0, 2, 3, 4, 5]].to(out["calib"].dtype)
            calib_sum += (out["calib"] - gt).abs().double().sum(dim=0).cpu()
            calib_n += gt.shape[0]
    if was_training:
        model.train()
    if n == 0:
        raise ValueError("evaluate: no samples")
    per_joint = (sum_joint / n).tolist()
    result: dict[str, Any] = {
        "mpjpe_mm": float(sum_joint.sum() / (n * len(names))),
        "per_joint_mm": {name: float(v) for name, v in zip(names, per_joint, strict=True)},
        "samples": n,
        "reproj_px": reproj_sum / reproj_n if reproj_n else math.nan,
    }
    if clip_n:
        result["per_clip_mm"] = {k: clip_sum[k] / clip_n[k] for k in sorted(clip_n)}
    if calib_n:
        result["calib_abs_error"] = {k: float(v) for k, v in zip(CALIB_NAMES, (calib_sum / calib_n).tolist(),
                                                                   strict=True)}
    return result


__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointData",
    "CheckpointError",
    "PooledBatches",
    "StepLoader",
    "TrainConfig",
    "TrainResult",
    "evaluate",
    "forward_batch",
    "has_3d_mask",
    "load_lifting_weights",
    "load_model",
    "make_optimizer",
    "read_checkpoint",
    "save_checkpoint",
    "subset_batch",
    "train",
    "train_step",
]
