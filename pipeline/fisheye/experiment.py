"""Estimator B's CPU-sized training recipe, the shipped checkpoint and its evaluation report.

    python -m pipeline.fisheye.experiment --train out/ego_train --test out/ego_test \\
        --work out/fisheye_work --checkpoint models/fisheye/fisheye_r18.pt --report docs/fisheye_report

Every stage writes its result into ``--work`` and is skipped when rerun, so a killed run
continues where it stopped (a stage that was interrupted restarts from its last checkpoint).

Stages (the choices are explained in ``docs/fisheye_estimator.md``):

1. **Lifting pre-training on mocap** (no images): :class:`~pipeline.fisheye.model.LiftingCalibrationNet`
   on :class:`~pipeline.fisheye.mocap_pretrain.MocapPairs` (CMU clips other than the held-out
   ones projected through random paper-B lenses and head mounts), once per ablation setting
   (the setting's L_ac kind and weight, and its share of 3D labels).
2. **Image branch**: the ResNet + deconvolution heatmap network trained on the rendered
   training set with the heatmap loss only. With ``detach_2d`` (the CPU recipe) the 3D and
   calibration losses never reach the image branch, so this one network serves every setting.
3. **Heads**: per setting, the pre-trained lifting + calibration branch (and the image-feature
   calibration term) fine-tuned on the image branch's 2D detections and pooled features of the
   training renders, with the setting's losses (L_3D on the samples that keep their 3D label,
   L_ac against the 2D ground truth for all).
4. **Evaluation** on the held-out test renders (other clips, other body): MPJPE in mm in the
   camera frame without alignment (paper B), overall, per motion category and per joint, for
   each setting, plus the lifting fed with ground-truth 2D (what the 2D detector costs).
5. **Export**: image branch + heads of the ``paper`` setting as one full-model checkpoint
   (weights only, float16 storage, ``torch.load(weights_only=True)``), and the report
   (``report.md``, ``results.csv``, ``per_joint.png``).
"""

from __future__ import annotations

import csv
import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from tqdm import tqdm

from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.files import atomic_write_json
from datagen.core.paths import data_path
from datagen.mocap import load_target
from pipeline.common.mirror import mirror_permutation
from pipeline.fisheye.body_bank import BodyBank
from pipeline.fisheye.checkpoint import TrainConfig, load_lifting_weights, load_model, read_checkpoint, save_checkpoint
from pipeline.fisheye.estimate import sample_to_input
from pipeline.fisheye.evaluate import evaluate
from pipeline.fisheye.experiment_report import LIMITS, export_checkpoint, write_report
from pipeline.fisheye.experiment_settings import PRETRAININGS, SETTINGS, Setting
from pipeline.fisheye.losses import LossWeights, total_loss
from pipeline.fisheye.mocap_pretrain import HELD_OUT_CLIPS, MocapPairs, clip_id, find_clips
from pipeline.fisheye.model import FisheyeConfig, FisheyePoseNet, lifting_inputs
from pipeline.fisheye.train import PooledBatches, has_3d_mask, subset_batch, train


@dataclasses.dataclass
class Recipe:
    """The sizes of one run (defaults: the CPU-sized recipe of the shipped checkpoint).

    Image size 128 x 128 (heatmaps 32 x 32, Gaussians of sigma 1 cell in a 7-cell window: the
    paper's sigma 2 / 13 cells at 64 x 64, scaled with the resolution), ResNet-18, 128 deconvolution
    channels; lifting MLP as the paper (1024 units, 2 residual blocks; dropout 0.1: at 0.5 the held-out
    mocap error was 80.3 mm against 70.0 mm after 2000 steps). Lifting pre-training on every
    shared take not held out (``pretrain_frame_step``), with ``pretrain_bodies`` bank bodies
    (body-proportion augmentation, :mod:`pipeline.fisheye.body_bank`; 0: the takes' own skeletons
    only), ``pretrain_bodies_per_clip`` of them per take (``pretrain_clips``: comma-separated motion
    globs instead of every shared take, e.g. for a quick check), a cosine learning-rate decay from
    ``pretrain_lr`` to ``pretrain_lr_final`` (0: constant); the image branch likewise from ``image_lr`` to
    ``image_lr_final``. The paper-sized recipe for a GPU:
    ``--image-size 256 --backbone 50 --deconv-channels 256 --sigma 2 --window 13`` and
    larger step counts (README).
    """

    image_size: int = 128
    backbone: int = 18
    deconv_channels: int = 128
    hidden: int = 1024
    dropout: float = 0.1
    sigma: float = 1.0
    window: int = 7
    pretrain_steps: int = 6000
    pretrain_batch: int = 256
    pretrain_lr: float = 2e-3
    pretrain_lr_final: float = 5e-5
    pretrain_bodies: int = 64
    pretrain_bodies_per_clip: int = 4
    pretrain_frame_step: int = 2
    pretrain_clips: str = ""
    image_steps: int = 3000
    image_batch: int = 16
    image_lr: float = 1e-3
    image_lr_final: float = 5e-5
    head_steps: int = 800
    head_batch: int = 64
    head_lr: float = 2e-4
    head_noise_px: float = 1.0
    seed: int = 0

    def model_config(self) -> FisheyeConfig:
        """The architecture (``detach_2d``: losses other than the heatmap one stop at the image branch)."""
        sampler = FisheyeSampler(self.image_size, self.image_size)
        return FisheyeConfig.from_sampler(sampler, backbone=self.backbone, deconv_channels=self.deconv_channels,
                                          hidden=self.hidden, dropout=self.dropout, detach_2d=True)

    def base_loss(self) -> LossWeights:
        """Paper lambdas with the heatmap Gaussian scaled to the heatmap resolution."""
        return LossWeights(sigma=self.sigma, window=self.window)


# --------------------------------------------------------------------------- data


def load_pool(root: str | Path, size: int, progress: bool = True) -> dict[str, Any]:
    """A whole dataset as one batch dict, images resized to ``size`` x ``size`` (2D and intrinsics scaled).

    Joints are xR-EgoPose 16; ``category`` is the CMU index description of the sample's clip.
    """
    from pipeline.common.dataset import PoseDataset

    ds = PoseDataset(root, joint_set="xr_egopose16", load_images=True, load_mask=True)
    if len(ds) == 0:
        raise ValueError(f"{root}: the dataset has no samples")
    categories = clip_categories()
    rows = []
    for i in tqdm(range(len(ds)), desc=f"load {Path(root).name}", disable=not progress, dynamic_ncols=True):
        s = ds[i]
        W, H = (int(v) for v in s["image_size"])
        if W != H:
            raise ValueError(f"{root}: sample {s['id']} is {W}x{H}; the recipe needs square images")
        net = sample_to_input(s, (size, size))  # resize; 2D joints and intrinsics follow exactly
        mask = cv2.resize((s["mask"].numpy() > 0).astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST)
        cid = clip_id(s["clip"]) if s["clip"] else ""
        rows.append({"id": s["id"], "image": net["image"], "joints_2d": net["joints_2d"],
                     "joints_3d_cam": s["joints_3d_cam"], "visibility": s["visibility"],
                     "intrinsics": net["intrinsics"], "image_size": net["image_size"], "clip": cid,
                     "person_mask": torch.from_numpy(mask.astype(bool)),
                     "category": f"{cid} ({categories[cid]})" if cid in categories else (cid or "unknown")})
    out: dict[str, Any] = {}
    for key in rows[0]:
        vals = [r[key] for r in rows]
        out[key] = torch.stack(vals) if isinstance(vals[0], torch.Tensor) else vals
    return out


def body_kinds(root: str | Path) -> str:
    """The body kinds a dataset was rendered with (its manifest's config), e.g. ``"mannequin + makehuman"``."""
    from datagen.core.files import read_json

    try:
        return " + ".join(read_json(Path(root) / "manifest.json")["config"]["body"]["kinds"])
    except (OSError, KeyError, TypeError, ValueError):
        return "unknown"


def clip_categories() -> dict[str, str]:
    """CMU take id -> description from the CMU index shipped with the data ("walk", "run", ...)."""
    path = data_path("mocap/cmu-mocap-index.csv")
    out: dict[str, str] = {}
    if not path.is_file():
        return out
    with open(path, encoding="utf-8", errors="replace") as fh:
        for row in csv.reader(fh):
            if len(row) >= 2 and row[0][:1].isdigit() and "_" in row[0]:
                out[row[0].strip()] = row[1].strip()
    return out


# --------------------------------------------------------------------------- stages


def mocap_pairs(recipe: Recipe, split: str = "train", bodies: BodyBank | None = None, **kw: Any) -> MocapPairs:
    """The recipe's mocap pairs of ``split`` (training: its body bank, frame step and length)."""
    size = recipe.image_size
    if split == "train":
        bank = BodyBank(recipe.pretrain_bodies, seed=recipe.seed) if recipe.pretrain_bodies else None
        clips = [c.strip() for c in recipe.pretrain_clips.split(",") if c.strip()] or None
        held = HELD_OUT_CLIPS if clips is None else tuple({clip_id(p) for p in find_clips(clips)} & set(HELD_OUT_CLIPS))
        return MocapPairs("train", clips=clips, held_out=held, length=recipe.pretrain_steps * recipe.pretrain_batch,
                          seed=recipe.seed, sampler=FisheyeSampler(size, size), bodies=bank,
                          bodies_per_clip=recipe.pretrain_bodies_per_clip, frame_step=recipe.pretrain_frame_step)
    return MocapPairs(split, sampler=FisheyeSampler(size, size), bodies=bodies, **kw)


def pretrain_lifting(setting: Setting, recipe: Recipe, work: Path, progress: bool = True,
                     pairs: Callable[[], MocapPairs] | None = None, device: str = "cpu") -> Path:
    """Stage 1 for one setting: the lifting + calibration branch on mocap pairs (resumable). ``pairs``: a
    function giving the training pairs (called only when there is training to do; default
    :func:`mocap_pairs`)."""
    out = work / f"lift_{setting.name}.pt"
    cfg = TrainConfig(kind="lifting", model=recipe.model_config(), loss=setting.loss(recipe.base_loss()),
                      lr=recipe.pretrain_lr, lr_final=recipe.pretrain_lr_final or None,
                      batch_size=recipe.pretrain_batch, steps=recipe.pretrain_steps,
                      fraction_3d=setting.fraction_3d, input_noise_px=recipe.image_size / 256.0,
                      seed=recipe.seed, save_every=500)
    resume = None
    if out.is_file():
        done = read_checkpoint(out)
        if done.step >= cfg.steps:
            return out
        resume = out
    data = pairs() if pairs is not None else mocap_pairs(recipe)
    train(cfg, lambda step: data.draw_batch(step, cfg.batch_size), out=out, resume=resume, progress=progress,
          device=device)
    return out


def train_image_branch(pool: dict[str, Any], recipe: Recipe, work: Path, progress: bool = True,
                       device: str = "cpu") -> Path:
    """Stage 2: the heatmap network on the training renders (heatmap loss only; resumable)."""
    out = work / "image_branch.pt"
    loss = dataclasses.replace(recipe.base_loss(), lambda_3d=0.0, lambda_ac=0.0)
    cfg = TrainConfig(kind="full", model=recipe.model_config(), loss=loss, lr=recipe.image_lr,
                      lr_final=recipe.image_lr_final or None, batch_size=recipe.image_batch,
                      steps=recipe.image_steps, seed=recipe.seed, save_every=250)
    resume = None
    if out.is_file():
        if read_checkpoint(out).step >= cfg.steps:
            return out
        resume = out
    batches = PooledBatches({k: v for k, v in pool.items() if k not in ("category", "person_mask")}, cfg.batch_size,
                            seed=recipe.seed)
    names = list(load_target(cfg.model.joint_set).joint_names)
    train(cfg, _augmented(batches, names), out=out, resume=resume, progress=progress, device=device)
    return out


def _augmented(batches: PooledBatches, joint_names: Sequence[str]) -> Any:
    """Augmentation of the image branch's batches: photometric (brightness, contrast, colour balance per
    image) and a horizontal mirror of half the images (2D joints mirrored, u -> W - 1 - u, and left/right
    swapped). A mirrored fisheye image is the image of the mirrored scene through the mirrored lens
    (cx -> W - 1 - cx, same f, k1, k2), so the heatmap targets stay exact; the 3D labels are not used by
    this stage (lambda_3d = lambda_ac = 0) and are mirrored too (x -> -x) for consistency."""
    perm = torch.tensor(mirror_permutation(joint_names))

    def get(step: int) -> dict[str, Any]:
        b = dict(batches(step))
        g = torch.Generator().manual_seed(10_007 * step + 17)
        n = b["image"].shape[0]
        gain = 1.0 + 0.25 * (torch.rand(n, 1, 1, 1, generator=g) * 2 - 1)
        colour = 1.0 + 0.08 * (torch.rand(n, 3, 1, 1, generator=g) * 2 - 1)
        bias = 0.06 * (torch.rand(n, 1, 1, 1, generator=g) * 2 - 1)
        image = (b["image"] * gain * colour + bias).clamp(0.0, 1.0)
        flip = torch.rand(n, generator=g) < 0.5
        if bool(flip.any()):
            W = image.shape[-1]
            image[flip] = image[flip].flip(-1)
            uv, vis, j3 = b["joints_2d"].clone(), b["visibility"].clone(), b["joints_3d_cam"].clone()
            uv[flip] = uv[flip][:, perm]
            uv[flip, :, 0] = W - 1 - uv[flip, :, 0]
            vis[flip] = vis[flip][:, perm]
            j3[flip] = j3[flip][:, perm]
            j3[flip, :, 0] = -j3[flip, :, 0]
            intr = b["intrinsics"].clone()
            intr[flip, 2] = W - 1 - intr[flip, 2]
            b.update(joints_2d=uv, visibility=vis, joints_3d_cam=j3, intrinsics=intr)
        b["image"] = image
        return b

    return get


@torch.no_grad()
def image_features(model: FisheyePoseNet, pool: dict[str, Any], batch_size: int = 32,
                   device: str = "cpu") -> dict[str, torch.Tensor]:
    """Image-branch outputs on a pool (computed on ``device``, returned on the CPU): ``joints_2d`` (pixels),
    ``xy`` (normalised), ``conf``, ``feats`` (pooled)."""
    model.eval()
    model.to(device)
    outs: dict[str, list[torch.Tensor]] = {"joints_2d": [], "xy": [], "conf": [], "feats": []}
    for i in range(0, len(pool["image"]), batch_size):
        x = pool["image"][i:i + batch_size].to(device)
        feats = model.backbone((x - model.mean) / model.std)
        out = model(x)
        outs["joints_2d"].append(out["joints_2d"].cpu())
        outs["xy"].append(out["joints_2d_norm"].cpu())
        outs["conf"].append(out["confidence"].cpu())
        outs["feats"].append(feats.mean(dim=(2, 3)).cpu())
    model.to("cpu")
    return {k: torch.cat(v) for k, v in outs.items()}


def heads_forward(model: FisheyePoseNet, xy: torch.Tensor, conf: torch.Tensor,
                  feats: torch.Tensor) -> dict[str, torch.Tensor]:
    """The lifting + calibration part of ``model`` on cached image-branch outputs (as in its forward)."""
    extra = None if model.image_calib is None else model.image_calib(feats)
    return model.lifting(xy, conf, calib_extra=extra)


def train_heads(setting: Setting, recipe: Recipe, image_ckpt: Path, lift_ckpt: Path, pool: dict[str, Any],
                cache: dict[str, torch.Tensor], work: Path, progress: bool = True) -> Path:
    """Stage 3 for one setting: fine-tune the heads on the image branch's detections (skipped when done)."""
    out = work / f"full_{setting.name}.pt"
    cfg = TrainConfig(kind="full", model=recipe.model_config(), loss=setting.loss(recipe.base_loss()),
                      lr=recipe.head_lr, batch_size=recipe.head_batch, steps=recipe.head_steps,
                      fraction_3d=setting.fraction_3d, seed=recipe.seed)
    if out.is_file() and read_checkpoint(out).step >= cfg.steps:
        return out
    model, _ = load_model(image_ckpt, kind="full", expect=cfg.model)
    load_lifting_weights(model, lift_ckpt)
    torch.manual_seed(recipe.seed)
    params = list(model.lifting.parameters()) + (list(model.image_calib.parameters()) if model.image_calib else [])
    opt = torch.optim.Adam(params, lr=cfg.lr)
    n = len(pool["id"])
    has_3d = has_3d_mask(pool["id"], setting.fraction_3d, recipe.seed)
    model.eval()
    model.lifting.train()
    if model.image_calib is not None:
        model.image_calib.train()
    rng = np.random.default_rng(recipe.seed)
    gen = torch.Generator().manual_seed(recipe.seed)
    bar = tqdm(range(cfg.steps), desc=f"heads {setting.name}", disable=not progress, dynamic_ncols=True)
    for _step in bar:
        idx = torch.from_numpy(rng.choice(n, size=min(cfg.batch_size, n), replace=False))
        uv = cache["joints_2d"][idx] + recipe.head_noise_px * torch.randn(len(idx), cache["xy"].shape[1], 2,
                                                                          generator=gen)
        xy, _ = lifting_inputs(uv, pool["visibility"][idx], cfg.model.image_size)
        outputs = heads_forward(model, xy, cache["conf"][idx], cache["feats"][idx])
        batch = subset_batch({k: pool[k] for k in ("joints_2d", "joints_3d_cam", "visibility", "intrinsics")}, idx)
        loss, parts = total_loss(outputs, batch, cfg.loss, cfg.model.image_size, has_3d[idx],
                                 model.lifting.calib_param)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        bar.set_postfix(loss=f"{parts['total']:.4g}", refresh=False)
    bar.close()
    model.eval()
    save_checkpoint(out, model, cfg, None, cfg.steps)
    return out


# --------------------------------------------------------------------------- evaluation


@torch.no_grad()
def evaluate_heads(model: FisheyePoseNet, pool: dict[str, Any], cache: dict[str, torch.Tensor],
                   ground_truth_2d: bool = False) -> dict[str, Any]:
    """MPJPE (mm, camera frame, no alignment) of ``model``'s heads on a pool: overall, per category and per joint.

    ``ground_truth_2d``: feed the labelled 2D joints (visibility as confidence) instead of the
    image branch's detections (the lifting's error without the detector's).
    """
    model.eval()
    if ground_truth_2d:
        xy, conf = lifting_inputs(pool["joints_2d"], pool["visibility"], model.config.image_size)
    else:
        xy, conf = cache["xy"], cache["conf"]
    out = heads_forward(model, xy, conf, cache["feats"])
    err = (out["joints_3d"] - pool["joints_3d_cam"]).norm(dim=-1) * 1000.0  # (N, J) mm
    names = list(load_target(model.config.joint_set).joint_names)
    cats = sorted(set(pool["category"]))
    per_cat = {c: float(err[[i for i, x in enumerate(pool["category"]) if x == c]].mean()) for c in cats}
    calib_err = (out["calib"] - pool["intrinsics"][:, [0, 2, 3, 4, 5]]).abs().mean(dim=0).tolist()
    return {"mpjpe_mm": float(err.mean()), "per_category_mm": per_cat,
            "per_joint_mm": {n: float(v) for n, v in zip(names, err.mean(dim=0).tolist(), strict=True)},
            "calib_abs_error": dict(zip(("f", "cx", "cy", "k1", "k2"), calib_err, strict=True)),
            "samples": int(err.shape[0])}


def evaluate_lifting(lifts: dict[str, Path], recipe: Recipe,
                     test_pool: dict[str, Any] | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The pre-trained liftings alone with ground-truth 2D: on 2048 held-out mocap pairs (the takes' own
    skeletons), on the same takes retargeted onto 8 bank bodies never used in training, and on the test
    renders' labelled 2D (``test_pool``; skipped when None). Returns (CMU results, {name: {"bodies",
    "renders_gt2d"}})."""
    mocap_test = mocap_pairs(recipe, "test", length=2048, seed=12345)
    body_test = mocap_pairs(recipe, "test", bodies=BodyBank(8, seed=recipe.seed + 1000), bodies_per_clip=8,
                            source_skeleton=False, length=2048, seed=12345)
    gt2d = None if test_pool is None else {k: test_pool[k] for k in ("joints_2d", "joints_3d_cam", "visibility",
                                                                      "intrinsics", "clip")}
    cmu: dict[str, Any] = {}
    more: dict[str, Any] = {}
    for name, path in lifts.items():
        lift_model, _ = load_model(path, kind="lifting")
        cmu[name] = evaluate(lift_model, mocap_test.batches(256))
        more[name] = {"bodies": evaluate(lift_model, body_test.batches(256))}
        if gt2d is not None:
            more[name]["renders_gt2d"] = evaluate(lift_model, [gt2d])
    return cmu, more


def without_person(pool: dict[str, Any]) -> torch.Tensor:
    """The pool's images with the person removed (mask dilated 3 px, OpenCV Telea inpainting): no-person inputs."""
    out = []
    for img, m in zip(pool["image"], pool["person_mask"], strict=True):
        rgb = (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        hole = cv2.dilate(m.numpy().astype(np.uint8), np.ones((7, 7), np.uint8))
        filled = cv2.inpaint(rgb, hole, 5, cv2.INPAINT_TELEA)
        out.append(torch.from_numpy(filled).permute(2, 0, 1).float() / 255.0)
    return torch.stack(out)


def confidence_threshold_from(person: torch.Tensor, empty: torch.Tensor) -> dict[str, float]:
    """Low-confidence threshold on the mean heatmap peak: halfway between the 5th percentile with a
    person and the 95th percentile without one (a Bayes-style split when they overlap)."""
    p5 = float(torch.quantile(person, 0.05))
    e95 = float(torch.quantile(empty, 0.95))
    return {"confidence_threshold": 0.5 * (p5 + e95), "person_p05": p5, "no_person_p95": e95,
            "person_median": float(person.median()), "no_person_median": float(empty.median()),
            "no_person_flagged": float((empty < 0.5 * (p5 + e95)).float().mean()),
            "person_flagged": float((person < 0.5 * (p5 + e95)).float().mean())}


def detection_error_px(pool: dict[str, Any], cache: dict[str, torch.Tensor]) -> float:
    """Mean 2D error (pixels of the network input) of the image branch over joints inside the image."""
    vis = pool["visibility"] > 0
    d = (cache["joints_2d"] - pool["joints_2d"]).norm(dim=-1)
    return float(d[vis].mean())


def run(train_dir: Path, test_dir: Path, work: Path, checkpoint: Path, report: Path, recipe: Recipe,
        settings: Sequence[Setting] = SETTINGS, progress: bool = True, only_pretrain: bool = False,
        device: str = "cpu") -> dict[str, Any]:
    """All stages (each skipped when its output exists); returns the results dict written to the report.

    ``only_pretrain``: stop after the mocap pre-trainings (they need no renders, so they can run
    while the datasets are still being rendered). ``device``: where the networks train and the image
    branch runs (e.g. ``"cuda"``); the small heads and the evaluation stay on the CPU.
    """
    t0 = time.perf_counter()
    work.mkdir(parents=True, exist_ok=True)
    atomic_write_json(work / "recipe.json", dataclasses.asdict(recipe))
    shared: list[MocapPairs] = []

    def pairs() -> MocapPairs:  # loaded once, and only when a pre-training has steps to do
        if not shared:
            shared.append(mocap_pairs(recipe))
        return shared[0]

    lifts = {name: pretrain_lifting(PRETRAININGS[name], recipe, work, progress, pairs, device)
             for name in sorted({s.pretrain for s in settings})}
    if only_pretrain:
        test_pool = load_pool(test_dir, recipe.image_size, progress) if (test_dir / "manifest.json").is_file() else None
        mocap_results, lifting_results = evaluate_lifting(lifts, recipe, test_pool)
        out = {"pretrained": {k: str(v) for k, v in lifts.items()}, "mocap_lifting": mocap_results,
               "lifting": lifting_results, "recipe": dataclasses.asdict(recipe), "test_data": str(test_dir)}
        atomic_write_json(work / "lifting.json", out)
        return out
    train_pool = load_pool(train_dir, recipe.image_size, progress)
    test_pool = load_pool(test_dir, recipe.image_size, progress)
    mocap_results, lifting_results = evaluate_lifting(lifts, recipe, test_pool)
    image_ckpt = train_image_branch(train_pool, recipe, work, progress, device)
    image_model, _ = load_model(image_ckpt, kind="full")
    cache_train = image_features(image_model, train_pool, device=device)
    cache_test = image_features(image_model, test_pool, device=device)
    results: dict[str, Any] = {"settings": {}, "mocap_lifting": mocap_results, "lifting": lifting_results}
    for s in settings:
        full = train_heads(s, recipe, image_ckpt, lifts[s.pretrain], train_pool, cache_train, work, progress)
        model, _ = load_model(full, kind="full")
        results["settings"][s.name] = {
            "description": s.description, "checkpoint": str(full),
            "detected": evaluate_heads(model, test_pool, cache_test),
            "gt2d": evaluate_heads(model, test_pool, cache_test, ground_truth_2d=True),
        }
    r = recipe
    results.update({
        "train_data": str(train_dir), "test_data": str(test_dir), "train_samples": len(train_pool["id"]),
        "train_bodies": body_kinds(train_dir), "test_bodies": body_kinds(test_dir),
        "test_samples": len(test_pool["id"]), "recipe": dataclasses.asdict(recipe),
        "recipe_text": (f"ResNet-{r.backbone} from scratch, {r.image_size} x {r.image_size} input, "
                        f"{r.deconv_channels}-channel deconvolutions, heatmap sigma {r.sigma:g} cells; lifting "
                        f"pre-trained {r.pretrain_steps} steps x {r.pretrain_batch} mocap pairs (lr {r.pretrain_lr:g}"
                        + (f" cosine to {r.pretrain_lr_final:g}" if r.pretrain_lr_final else "") + ")"
                        + (f" ({r.pretrain_bodies} bank bodies, {r.pretrain_bodies_per_clip} per take)"
                           if r.pretrain_bodies else "") + "; image branch "
                        f"{r.image_steps} steps x {r.image_batch} renders (lr {r.image_lr:g}"
                        + (f" cosine to {r.image_lr_final:g}" if r.image_lr_final else "") + "); heads "
                        f"{r.head_steps} steps x {r.head_batch} (lr {r.head_lr:g})"),
        "detect_px_train": detection_error_px(train_pool, cache_train),
        "detect_px_test": detection_error_px(test_pool, cache_test),
        "seconds": time.perf_counter() - t0, "limits": LIMITS.format(train_samples=len(train_pool["id"]),
                                                                           train_bodies=body_kinds(train_dir)),
        "command": (f"python -m pipeline.fisheye.experiment --train {train_dir} --test {test_dir} --work {work} "
                    f"--checkpoint {_shown(checkpoint)} --report {_shown(report)}"),
    })
    empty = image_features(image_model, {"image": without_person(test_pool)}, device=device)
    results["confidence"] = confidence_threshold_from(cache_test["conf"].mean(dim=1), empty["conf"].mean(dim=1))
    main = results["settings"]["paper"]
    export_checkpoint(Path(main["checkpoint"]), checkpoint,
                      {"test_mpjpe_mm": main["detected"]["mpjpe_mm"], "test_data": str(test_dir),
                       "report": str(report / "report.md"), **results["confidence"]})
    write_report(report, results)
    atomic_write_json(report / "results.json", results)
    return results


def _shown(path: Path) -> str:
    """``path`` relative to the working directory when it is below it (a report's command reads the same anywhere)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


if __name__ == "__main__":  # python -m pipeline.fisheye.experiment; the command line is in pipeline.cli
    from pipeline.cli.fisheye_experiment import main

    raise SystemExit(main())
