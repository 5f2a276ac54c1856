"""Training of estimator A's part detector on PoseSynth renders, and the pictorial model fitted on the same joints."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from datagen.core.files import atomic_write
from datagen.mocap import load_target
from pipeline.common.checkpoints import checkpoint_json_path
from pipeline.common.heatmaps import heatmap_loss, heatmap_targets
from pipeline.common.mirror import mirror_permutation
from pipeline.selfocc.front_end.crops import apply_affine, box_from_joints, crop_to_cells, crop_transform, warp_crop
from pipeline.selfocc.front_end.part_detector import (
    CHECKPOINT_FORMAT,
    MIN_TRAIN_JOINTS,
    PartDetector,
    PartDetectorCheckpointError,
    PartDetectorConfig,
    _optim_path,
    read_part_detector,
    save_part_detector,
)

# --------------------------------------------------------------------------- training data


@dataclass
class _Pool:
    images: list[np.ndarray]  # (H, W, 3) uint8
    joints: np.ndarray  # (N, J, 2) pixels
    visibility: np.ndarray  # (N, J) int
    ids: list[str]
    roots: list[str]
    skipped: int


def _load_pool(dataset_dirs: Sequence[str | Path], joint_set: str) -> _Pool:
    from pipeline.common.dataset import PoseDataset

    images, joints, vis, ids, roots = [], [], [], [], []
    skipped = 0
    for root in dataset_dirs:
        ds = PoseDataset(root, joint_set=joint_set, load_images=True)
        if len(ds) == 0:
            raise ValueError(f"train_part_detector: {root} holds no labelled samples")
        roots.append(str(root))
        for i in range(len(ds)):
            s = ds[i]
            v = s["visibility"].numpy()
            if int((v > 0).sum()) < MIN_TRAIN_JOINTS:
                skipped += 1
                continue
            img = (s["image"].numpy().transpose(1, 2, 0) * 255.0).round().astype(np.uint8)
            images.append(np.ascontiguousarray(img))
            joints.append(s["joints_2d"].numpy().astype(np.float64))
            vis.append(v)
            ids.append(f"{Path(root).name}/{s['id']}")
    if not images:
        raise ValueError(f"train_part_detector: no sample of {list(map(str, dataset_dirs))} has "
                         f">= {MIN_TRAIN_JOINTS} joints inside the image")
    return _Pool(images, np.stack(joints), np.stack(vis), ids, roots, skipped)


@dataclass
class Augment:
    """Training augmentation ranges (JSON-able).

    Attributes:
        flip: probability of a horizontal flip (with the left/right joints swapped).
        scale: box side jitter factor range (log-uniform).
        shift: box centre jitter, fraction of the box's longer side (uniform per axis).
        rotation_deg: rotation range (uniform in [-r, r]).
        brightness, contrast: multiplicative factor ranges; ``channel``: per-channel gain range.
        noise: std of additive Gaussian noise (intensity in [0, 1]).
    """

    flip: float = 0.5
    scale: tuple[float, float] = (0.8, 1.25)
    shift: float = 0.1
    rotation_deg: float = 20.0
    brightness: tuple[float, float] = (0.7, 1.3)
    contrast: tuple[float, float] = (0.7, 1.3)
    channel: tuple[float, float] = (0.9, 1.1)
    noise: float = 0.02

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


NO_AUGMENT = Augment(flip=0.0, scale=(1.0, 1.0), shift=0.0, rotation_deg=0.0, brightness=(1.0, 1.0),
                     contrast=(1.0, 1.0), channel=(1.0, 1.0), noise=0.0)


def make_crop(image: np.ndarray, joints: np.ndarray, visibility: np.ndarray, config: PartDetectorConfig,
              rng: np.random.Generator, aug: Augment, flip_perm: Sequence[int]) -> tuple[np.ndarray, np.ndarray,
                                                                                        np.ndarray]:
    """One (augmented) training crop: (crop uint8 (S, S, 3), joints in crop pixels (J, 2), visibility (J,)).

    The box is :func:`box_from_joints` of the joints inside the image, jittered in scale and
    position; then rotation, flip (joints re-indexed left <-> right) and colour jitter.
    """
    x0, y0, x1, y1 = box_from_joints(joints, visibility > 0)
    side = max(x1 - x0, y1 - y0)
    k = math.exp(rng.uniform(math.log(aug.scale[0]), math.log(aug.scale[1])))
    dx, dy = rng.uniform(-aug.shift, aug.shift, 2) * side
    cx, cy = (x0 + x1) / 2 + dx, (y0 + y1) / 2 + dy
    hw, hh = (x1 - x0) / 2 * k, (y1 - y0) / 2 * k
    rot = float(rng.uniform(-aug.rotation_deg, aug.rotation_deg)) if aug.rotation_deg > 0 else 0.0
    flip = bool(rng.random() < aug.flip)
    S = config.input_size
    M = crop_transform((cx - hw, cy - hh, cx + hw, cy + hh), S, config.margin, rot, flip)
    crop = warp_crop(image, M, S)
    j = apply_affine(M, joints)
    v = np.asarray(visibility).copy()
    if flip:
        j, v = j[flip_perm], v[flip_perm]
    if aug != NO_AUGMENT:
        f = crop.astype(np.float32) / 255.0
        mean = f.mean()
        f = (f - mean) * rng.uniform(*aug.contrast) + mean
        f = f * rng.uniform(*aug.brightness) * rng.uniform(*aug.channel, size=3).astype(np.float32)
        if aug.noise > 0:
            f = f + rng.normal(0.0, aug.noise, f.shape).astype(np.float32)
        crop = (np.clip(f, 0.0, 1.0) * 255.0).round().astype(np.uint8)
    return crop, j, v


def _batch(pool: _Pool, index: np.ndarray, config: PartDetectorConfig, rng: np.random.Generator, aug: Augment,
           flip_perm: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    crops, joints, vis = [], [], []
    for i in index:
        c, j, v = make_crop(pool.images[i], pool.joints[i], pool.visibility[i], config, rng, aug, flip_perm)
        crops.append(c)
        joints.append(j)
        vis.append(v)
    x = torch.from_numpy(np.stack(crops).transpose(0, 3, 1, 2).copy()).float().div_(255.0)
    return x, torch.from_numpy(np.stack(joints)).float(), torch.from_numpy(np.stack(vis))


def crop_loss(model: PartDetector, crops: torch.Tensor, joints: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Heatmap MSE (``heatmap_loss``) of ``model`` on crops (B, 3, S, S) with joints (B, J, 2) crop pixels."""
    c = model.config
    hm = model(crops)
    target, w = heatmap_targets(joints, vis, (c.input_size, c.input_size), (c.heatmap_size, c.heatmap_size),
                                c.sigma, c.window)
    return heatmap_loss(hm, target, w)


# --------------------------------------------------------------------------- training


def _lr_at(step: int, steps: int, lr: float) -> float:
    """Linear warm-up over min(50, steps / 10) steps, then cosine from ``lr`` to ``lr / 20``."""
    warmup = max(1, min(50, steps // 10))
    if step < warmup:
        return lr * (step + 1) / warmup
    t = (step - warmup) / max(1, steps - warmup)
    return lr * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, t))))


def _start_run(out: Path, config: PartDetectorConfig, lr: float, seed: int,
               resume: bool) -> tuple[PartDetector, torch.optim.Optimizer, int, list[dict[str, float]], float,
                                      list[dict[str, Any]]]:
    """Model, Adam, first step, loss history, seconds trained and slices of a fresh run, or of ``out`` resumed."""
    torch.manual_seed(seed)
    model = PartDetector(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr, foreach=True)
    start = 0
    history: list[dict[str, float]] = []
    seconds_before = 0.0
    slices: list[dict[str, Any]] = []
    if resume and out.exists():
        model, meta = read_part_detector(out)
        if model.config != config:
            raise PartDetectorCheckpointError(f"{out}: cannot resume: its config {model.config.to_dict()} differs "
                                              f"from the requested {config.to_dict()}")
        optimizer = torch.optim.Adam(model.parameters(), lr=lr, foreach=True)
        start = int(meta["step"])
        history = list(meta.get("losses", []))
        seconds_before = float(meta.get("train_seconds", 0.0))
        slices = list(meta.get("slices", []))
        opath = _optim_path(out)
        if opath.is_file():
            try:
                ostate = torch.load(opath, map_location="cpu", weights_only=True)
                if int(ostate["step"]) != start:
                    raise ValueError(f"step {ostate['step']} != weights step {start}")
                optimizer.load_state_dict(ostate["optimizer"])
            except Exception as exc:
                raise PartDetectorCheckpointError(f"{opath}: cannot resume the optimizer: "
                                                  f"{type(exc).__name__}: {exc}") from None
    return model, optimizer, start, history, seconds_before, slices


def _train_step(model: PartDetector, optimizer: torch.optim.Optimizer, pool: _Pool, config: PartDetectorConfig,
                aug: Augment, perm: Sequence[int], step: int, steps: int, batch_size: int, lr: float,
                seed: int) -> float:
    """One Adam step of :func:`train_part_detector` on the batch drawn for ``(seed, step)``; returns the loss."""
    rng = np.random.default_rng([seed, step])
    index = rng.integers(0, len(pool.ids), batch_size)
    x, j, v = _batch(pool, index, config, rng, aug, perm)
    for g in optimizer.param_groups:
        g["lr"] = _lr_at(step, steps, lr)
    loss = crop_loss(model, x, j, v)
    if not torch.isfinite(loss):
        raise FloatingPointError(f"train_part_detector: non-finite loss at step {step}")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def train_part_detector(dataset_dirs: Sequence[str | Path], out: Path, steps: int = 1500, batch_size: int = 32,
                        lr: float = 1e-3, seed: int = 0, progress: bool = True,
                        config: PartDetectorConfig | None = None, augment: Augment | None = None,
                        resume: bool = True, save_every: int = 250, fit_pictorial: bool = True,
                        stop_at: int | None = None) -> Path:
    """Train the part detector on PoseSynth datasets; write ``out`` (+ .json, .optim.pt); return ``out``.

    Reads every ``PoseDataset(root, joint_set="humaneva15", load_images=True)`` into memory,
    draws batches of augmented crops (:func:`make_crop`; the batch of step t depends only on
    ``seed`` and t, so a resumed run sees the same data as an uninterrupted one) and minimises the
    heatmap MSE with Adam (linear warm-up over min(50, steps / 10) steps, cosine decay to lr / 20).

    Args:
        dataset_dirs: dataset folders (the real on-disk format).
        out: the checkpoint ``NAME.pt``; ``NAME.json`` holds config, step, data and losses.
        steps: total optimisation steps (a resumed run continues up to it).
        batch_size, lr, seed: Adam batch size and learning rate; seed of weights and augmentation.
        progress: show a tqdm progress bar (on stderr).
        resume: continue from ``out`` (weights, step, and ``NAME.optim.pt`` when present) if it exists.
        save_every: also checkpoint every n steps (0: only at the end).
        fit_pictorial: also fit the pictorial-structures model on the training crops' joints (map
            cells) and write it as ``pictorial.npz`` next to ``out`` (:func:`fit_pictorial_model`).
        stop_at: checkpoint and return after this step (the schedule is still planned for
            ``steps``; resume later to finish), e.g. to split a run into time slices.
    """
    out = Path(out)
    checkpoint_json_path(out, PartDetectorCheckpointError)
    if steps < 0 or batch_size < 1 or not lr > 0:
        raise ValueError(f"train_part_detector: need steps >= 0, batch_size >= 1, lr > 0 "
                         f"(got {steps}, {batch_size}, {lr})")
    config = config or PartDetectorConfig()
    aug = augment or Augment()
    pool = _load_pool(dataset_dirs, config.joint_set)
    names = list(load_target(config.joint_set).joint_names)
    if len(names) != config.num_joints:
        raise ValueError(f"train_part_detector: joint set {config.joint_set!r} has {len(names)} joints, "
                         f"config.num_joints is {config.num_joints}")
    perm = mirror_permutation(names)
    model, optimizer, start, history, seconds_before, slices = _start_run(out, config, lr, seed, resume)
    data_info = {"datasets": pool.roots, "samples": len(pool.ids), "skipped": pool.skipped,
                 "joint_set": config.joint_set}
    train_info = {"steps": steps, "batch_size": batch_size, "lr": lr, "seed": seed, "augment": aug.to_dict(),
                  "schedule": "linear warm-up min(50, steps/10) steps, cosine to lr/20"}
    t0 = time.perf_counter()
    # one entry per (resumed) part of the run: which samples it drew from (a dataset may grow between parts)
    slices.append({"from_step": start, "samples": len(pool.ids), "datasets": pool.roots})

    def save(step: int) -> None:
        slices[-1]["to_step"] = int(step)
        meta = {"data": data_info, "train": train_info, "losses": history, "slices": slices,
                "train_seconds": round(seconds_before + time.perf_counter() - t0, 1)}
        save_part_detector(out, model, step, meta)
        ostate = {"format": CHECKPOINT_FORMAT, "step": int(step), "optimizer": optimizer.state_dict()}
        atomic_write(_optim_path(out), lambda tmp: torch.save(ostate, tmp))

    model.train()
    running: list[float] = []
    end = steps if stop_at is None else max(start, min(steps, int(stop_at)))
    bar = tqdm(range(start, end), initial=start, total=steps, disable=not progress, desc="part detector",
               dynamic_ncols=True, file=sys.stderr)
    for step in bar:
        running.append(_train_step(model, optimizer, pool, config, aug, perm, step, steps, batch_size, lr, seed))
        done = step + 1
        if len(running) >= 10 or done == end:
            history.append({"step": done, "loss": float(np.mean(running))})
            bar.set_postfix(loss=f"{np.mean(running):.2e}")
            running = []
        if save_every and done % save_every == 0 and done < end:
            save(done)
    bar.close()
    save(max(start, end))
    if fit_pictorial and end == steps:
        fit_pictorial_model(pool, config, perm, out.parent / "pictorial.npz")
    return out


def fit_pictorial_model(pool: _Pool, config: PartDetectorConfig, flip_perm: Sequence[int], path: Path) -> Path:
    """Fit :class:`~pipeline.selfocc.front_end.pictorial.PictorialModel` on the training joints in map cells; save
    ``path``.

    Each training sample contributes its un-jittered inference crop (box from its joints, as
    :func:`pipeline.selfocc.front_end.detect.detect_2d` uses for a rendered sample) and its mirror image
    (left/right swapped). Joints are visible for the fit when inside the image (visibility > 0)
    and on the map.
    """
    from pipeline.selfocc.front_end.pictorial_model import PictorialModel

    cells, visible = [], []
    perm = list(flip_perm)
    for i in range(len(pool.ids)):
        box = box_from_joints(pool.joints[i], pool.visibility[i] > 0)
        for flip in (False, True):
            M = crop_transform(box, config.input_size, config.margin, 0.0, flip)
            c = crop_to_cells(apply_affine(M, pool.joints[i]), config)
            v = pool.visibility[i] > 0
            if flip:
                c, v = c[perm], v[perm]
            on = (c >= -0.5).all(axis=1) & (c < config.heatmap_size - 0.5).all(axis=1)
            cells.append(c)
            visible.append(v & on)
    model = PictorialModel.fit(np.stack(cells), np.stack(visible))
    arrays = model.to_arrays()
    path = Path(path)
    atomic_write(path, lambda tmp: np.savez(tmp, **arrays))
    return path


__all__ = [
    "NO_AUGMENT", "Augment", "crop_loss", "fit_pictorial_model", "make_crop", "train_part_detector"
]
