"""Estimator B's checkpoints: the training config, NAME.pt + NAME.json pairs, loading a model or its lifting part."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from datagen.core.files import atomic_write, atomic_write_json
from datagen.mocap import load_target
from pipeline.common.checkpoints import checkpoint_json_path, read_checkpoint_pair, reject_unknown_fields
from pipeline.fisheye.losses import LossWeights
from pipeline.fisheye.model import (
    CALIB_NAMES,
    MODEL_KINDS,
    FisheyeConfig,
    FisheyePoseNet,
    build_model,
    model_kind,
)

#: ``format`` field of fisheye checkpoints.
CHECKPOINT_FORMAT = "posesynth-fisheye-checkpoint"
CHECKPOINT_VERSION = 1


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
        lr_final: learning rate at the last step, reached by a cosine decay from ``lr`` (None: constant
            ``lr``, the paper's schedule).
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
    lr_final: float | None = None

    def lr_at(self, step: int) -> float:
        """The learning rate of optimisation step ``step`` (cosine from ``lr`` to ``lr_final``)."""
        if self.lr_final is None or self.steps <= 1:
            return self.lr
        t = min(max(step, 0), self.steps - 1) / (self.steps - 1)
        return self.lr_final + 0.5 * (self.lr - self.lr_final) * (1.0 + math.cos(math.pi * t))

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"TrainConfig: kind={self.kind!r} must be one of {MODEL_KINDS}")
        if self.lr_final is not None and not 0 < self.lr_final <= self.lr:
            raise ValueError(f"TrainConfig: lr_final={self.lr_final} must be in (0, lr={self.lr}]")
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


# --------------------------------------------------------------------------- checkpoints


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
    atomic_write_json(checkpoint_json_path(path, CheckpointError), meta)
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
    jpath = checkpoint_json_path(path, CheckpointError)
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


__all__ = [
    "CHECKPOINT_FORMAT", "CheckpointData", "CheckpointError", "TrainConfig", "load_lifting_weights", "load_model",
    "read_checkpoint", "save_checkpoint"
]
