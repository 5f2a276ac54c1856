"""Tests for estimator B (pipeline.fisheye): network shapes, soft-argmax, heatmap targets, losses,
mocap pre-training pairs, a tiny pre-training run, checkpoints and evaluation (CPU, bpy-free)."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from datagen import mocap
from datagen.core.cameras import KannalaBrandt, equidistant_focal, from_dict
from datagen.core.paths import data_dir
from datagen.dataset.estimate_file import validate_estimate
from pipeline.cli.fisheye import main as cli_main
from pipeline.common.heatmaps import heatmap_targets, heatmap_to_pixels, soft_argmax
from pipeline.common.nets import ResNet
from pipeline.fisheye.checkpoint import CheckpointError, TrainConfig, load_lifting_weights, load_model, save_checkpoint
from pipeline.fisheye.estimate import estimate_image, letterbox
from pipeline.fisheye.evaluate import evaluate
from pipeline.fisheye.losses import LossWeights, pose3d_loss, project_with_calib, reprojection_loss, total_loss
from pipeline.fisheye.mocap_pretrain import HELD_OUT_CLIPS, MocapPairs, clip_id, find_clips
from pipeline.fisheye.model import (
    FisheyeConfig,
    FisheyePoseNet,
    LiftingCalibrationNet,
    lifting_inputs,
    normalised_to_pixels,
    pixels_to_normalised,
)
from pipeline.fisheye.train import PooledBatches, StepLoader, has_3d_mask, train

MOCAP = data_dir() / "mocap"
needs_data = pytest.mark.skipif(not MOCAP.is_dir(), reason=f"shared mocap data not found at {MOCAP}")
XR16 = list(mocap.load_target("xr_egopose16").joint_names)


@pytest.fixture()
def one_thread() -> Iterator[None]:
    """Small CPU models run much faster on one thread on a shared 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


#: A fixed sample of takes (the tests must not grow with the data folder): both formats, a per-subject
#: ASF/AMC folder, and the held-out takes.
SAMPLE_CLIPS = ("mocap/cmu_bvh_mb/01_01.bvh", "mocap/cmu_bvh_mb/02_01.bvh", "mocap/cmu_bvh_mb/35_11.bvh",
                "mocap/cmu_asfamc/07_05*.amc", "mocap/cmu_asfamc/09_06*.amc", "mocap/cmu_asfamc/131_04*.amc",
                "mocap/cmu_asfamc/06/06_12.amc")


@pytest.fixture(scope="module")
def pairs() -> MocapPairs:
    return MocapPairs("train", clips=SAMPLE_CLIPS, length=10_000, seed=3)


def _small(**kw: object) -> FisheyeConfig:
    return FisheyeConfig(hidden=64, calib_hidden=32, **kw)


# --------------------------------------------------------------------------- model


def test_full_model_shapes_resnet18(one_thread: None) -> None:
    torch.manual_seed(0)
    cfg = FisheyeConfig(backbone=18)
    net = FisheyePoseNet(cfg).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 3, 256, 256))
    assert out["heatmaps"].shape == (2, 16, 64, 64)
    assert out["joints_2d"].shape == (2, 16, 2) and out["joints_2d_norm"].shape == (2, 16, 2)
    assert out["confidence"].shape == (2, 16)
    assert out["joints_3d"].shape == (2, 16, 3)
    assert out["calib"].shape == (2, 5)
    assert cfg.heatmap_size == (64, 64) and cfg.num_joints == len(XR16) == 16
    # untrained calibration = the nominal equidistant lens of FisheyeSampler(256, 256)
    f0 = equidistant_focal(256, 190.0)
    assert torch.allclose(out["calib"], torch.tensor([[f0, 127.5, 127.5, 0.0, 0.0]] * 2), atol=1e-4)
    assert torch.isfinite(out["joints_3d"]).all()
    with pytest.raises(ValueError, match="expected images"):
        net(torch.rand(1, 3, 128, 128))


@pytest.mark.parametrize(("depth", "channels", "params"), [(18, 512, 11_176_512), (34, 512, 21_284_672),
                                                           (50, 2048, 23_508_032)])
def test_resnet_backbones_are_standard(depth: int, channels: int, params: int) -> None:
    """Parameter counts equal torchvision's resnet18/34/50 without the fc layer."""
    net = ResNet(depth).eval()
    assert net.out_channels == channels
    assert sum(p.numel() for p in net.parameters()) == params
    with torch.no_grad():
        assert net(torch.rand(1, 3, 64, 64)).shape == (1, channels, 2, 2)


def test_calibration_always_valid_and_config_checks() -> None:
    cfg = FisheyeConfig()
    lift = LiftingCalibrationNet(cfg)
    calib = lift.calib_param(torch.tensor([[-50.0] * 5, [50.0] * 5, [0.0] * 5]))
    f0 = cfg.nominal_focal
    lo, hi = calib.min(dim=0).values, calib.max(dim=0).values
    assert lo[0] >= 0.8 * f0 - 1e-3 and hi[0] <= 1.2 * f0 + 1e-3
    assert lo[1] >= 127.5 - 0.06 * 256 - 1e-3 and hi[1] <= 127.5 + 0.06 * 256 + 1e-3
    assert lo[3] >= -0.06 - 1e-6 and hi[3] <= 0.06 + 1e-6 and lo[4] >= -0.01 - 1e-6 and hi[4] <= 0.01 + 1e-6
    for row in calib.tolist():  # every lens in the box is a valid (monotonic) camera model
        KannalaBrandt(fx=row[0], fy=row[0], cx=row[1], cy=row[2], k=(row[3], row[4]), fov_deg=190.0)
    with pytest.raises(ValueError, match="not monotonic"):
        FisheyeConfig(k1_range=(-0.2, 0.2))
    with pytest.raises(ValueError, match="backbone"):
        FisheyeConfig(backbone=101)
    assert FisheyeConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_normalised_coordinates_and_lifting_inputs() -> None:
    uv = torch.tensor([[[-0.5, -0.5], [255.5, 255.5], [127.5, 127.5], [10.0, 300.0]]])
    xy = pixels_to_normalised(uv, (256, 256))
    assert torch.allclose(xy[0, :3], torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]]))
    assert torch.allclose(normalised_to_pixels(xy, (256, 256)), uv)
    x, conf = lifting_inputs(uv, torch.tensor([[2, 1, 2, 0]]), (256, 256))
    assert conf.tolist() == [[1.0, 1.0, 1.0, 0.0]] and x[0, 3].tolist() == [0.0, 0.0]


# --------------------------------------------------------------------------- heatmaps and soft-argmax


def test_heatmap_targets_peak_and_support() -> None:
    i, j = 20, 37  # cell (x=20, y=37) has its centre at pixel (4 i + 1.5, 4 j + 1.5)
    uv = torch.tensor([[[4 * i + 1.5, 4 * j + 1.5], [100.3, 77.9], [50.0, 50.0]]])
    vis = torch.tensor([[2, 1, 0]])
    hm, w = heatmap_targets(uv, vis, (256, 256), (64, 64), sigma=2.0, window=13)
    assert hm.shape == (1, 3, 64, 64) and w.tolist() == [[1.0, 1.0, 0.0]]
    a = hm[0, 0]
    assert float(a[j, i]) == pytest.approx(1.0) and float(a.max()) == pytest.approx(1.0)
    assert float(a[j, i + 2]) == pytest.approx(math.exp(-4 / 8), rel=1e-5)
    assert float(a[j + 6, i + 6]) == pytest.approx(math.exp(-72 / 8), rel=1e-4)
    ys, xs = torch.nonzero(a > 0, as_tuple=True)
    assert len(ys) == 169 and (xs.min(), xs.max(), ys.min(), ys.max()) == (i - 6, i + 6, j - 6, j + 6)
    # sub-cell joint: max at the nearest cell, below 1, still exactly 13 x 13 cells
    b = hm[0, 1]
    mu = (uv[0, 1] + 0.5) / 4 - 0.5
    peak = divmod(int(b.argmax()), 64)
    assert peak == (round(float(mu[1])), round(float(mu[0]))) and 0.9 < float(b.max()) < 1.0
    assert int((b > 0).sum()) == 169
    assert float(hm[0, 2].abs().sum()) == 0.0  # outside the image: no target, weight 0


def test_soft_argmax_recovers_known_peak() -> None:
    uv = torch.tensor([[[100.3, 77.9], [31.0, 200.6], [128.0, 128.0]]])
    hm, _ = heatmap_targets(uv, torch.full((1, 3), 2), (256, 256), (64, 64))
    coords, conf = soft_argmax(hm, beta=FisheyeConfig().softargmax_beta)
    mu = (uv + 0.5) / 4 - 0.5
    assert torch.allclose(coords, mu, atol=0.08)  # cells
    assert torch.allclose(heatmap_to_pixels(coords, (64, 64), (256, 256)), uv, atol=0.3)  # pixels
    assert (conf > 0.9).all()
    # a single hot cell is found exactly
    one = torch.zeros(1, 1, 64, 64)
    one[0, 0, 10, 50] = 1.0
    c, _ = soft_argmax(one, beta=50.0)
    assert torch.allclose(c, torch.tensor([[[50.0, 10.0]]]), atol=1e-3)


# --------------------------------------------------------------------------- losses


@needs_data
def test_reprojection_loss_gradients_and_zero_at_truth(pairs: MocapPairs) -> None:
    b = pairs.batch(range(4))
    gt_calib = b["intrinsics"][:, [0, 2, 3, 4, 5]].double()
    j3 = b["joints_3d_cam"].double()
    j2 = project_with_calib(j3, gt_calib)  # exact truth: the L1 subgradient at 0 is 0
    vis = b["visibility"]
    for kind in ("l1", "l2"):
        calib = gt_calib.clone().requires_grad_(True)
        joints = j3.clone().requires_grad_(True)
        loss = reprojection_loss(joints, calib, j2, vis, kind)
        loss.backward()
        assert float(loss.detach()) == 0.0
        assert float(calib.grad.abs().max()) < 1e-6 and float(joints.grad.abs().max()) < 1e-6
        calib = (gt_calib + torch.tensor([3.0, 2.0, -2.0, 0.01, -0.002], dtype=torch.float64)).requires_grad_(True)
        joints = (j3 + 0.02).requires_grad_(True)
        loss = reprojection_loss(joints, calib, j2, vis, kind)
        loss.backward()
        assert float(loss.detach()) > 0.1
        for k, name in enumerate(("f", "cx", "cy", "k1", "k2")):
            assert float(calib.grad[:, k].abs().sum()) > 0, f"no gradient reaches {name} ({kind})"
        assert float(joints.grad[vis > 0].abs().sum()) > 0
        assert float(joints.grad[vis == 0].abs().sum()) == 0.0  # joints outside the image are left out
    # the loss uses datagen's camera model: the L1 value equals the mean |du| + |dv| of KannalaBrandt.project
    calib = gt_calib + torch.tensor([3.0, 2.0, -2.0, 0.01, -0.002], dtype=torch.float64)
    ref = []
    for c, p, q, v in zip(calib, j3, j2, vis, strict=True):
        cam = KannalaBrandt(fx=float(c[0]), fy=float(c[0]), cx=float(c[1]), cy=float(c[2]),
                            k=(float(c[3]), float(c[4])), fov_deg=190.0)
        d = np.abs(np.asarray(cam.project(p.numpy())) - q.numpy()).sum(axis=1)
        ref.extend(d[v.numpy() > 0])
    assert float(reprojection_loss(j3, calib, j2, vis)) == pytest.approx(float(np.mean(ref)), rel=1e-9)
    ref_uv = np.stack([KannalaBrandt(fx=float(c[0]), fy=float(c[0]), cx=float(c[1]), cy=float(c[2]),
                                     k=(float(c[3]), float(c[4])), fov_deg=190.0).project(p.numpy())
                       for c, p in zip(gt_calib, j3, strict=True)])
    assert np.abs(j2.numpy() - ref_uv).max() < 1e-9


def test_has_3d_mask_removes_l3d_for_masked_samples() -> None:
    torch.manual_seed(0)
    gt = torch.rand(2, 16, 3) + torch.tensor([0.0, 0.0, 0.5])
    pred = (gt + 0.05 * torch.randn(2, 16, 3)).requires_grad_(True)
    has = torch.tensor([True, False])
    loss = pose3d_loss(pred, gt, has)
    loss.backward()
    assert float(pred.grad[1].abs().sum()) == 0.0 and float(pred.grad[0].abs().sum()) > 0
    assert float(loss.detach()) == pytest.approx(float(pose3d_loss(pred[:1], gt[:1]).detach()))
    moved = pred.detach().clone()
    moved[1] += 1.0
    assert float(pose3d_loss(moved, gt, has)) == pytest.approx(float(loss.detach()))
    assert float(pose3d_loss(pred, gt, torch.tensor([False, False])).detach()) == 0.0
    # in the total, the masked sample still gets gradients from L_ac only
    calib = torch.tensor([[77.2, 127.5, 127.5, 0.0, 0.0]] * 2)
    outputs = {"joints_3d": pred, "calib": calib}
    batch = {"joints_2d": project_with_calib(gt, calib), "visibility": torch.full((2, 16), 2), "joints_3d_cam": gt}
    pred.grad = None
    for lam_ac, expect_grad in ((0.0, False), (50.0, True)):
        pred.grad = None
        total, parts = total_loss(outputs, batch, LossWeights(lambda_ac=lam_ac), (256, 256), has)
        total.backward()
        assert (float(pred.grad[1].abs().sum()) > 0) == expect_grad
    assert set(parts) == {"3d", "ac", "total"}
    # the per-id mask keeps ~the requested fraction and is stable
    ids = [f"s{i}" for i in range(2000)]
    m = has_3d_mask(ids, 0.8, seed=1)
    assert 0.77 < float(m.float().mean()) < 0.83 and torch.equal(m, has_3d_mask(ids, 0.8, seed=1))


# --------------------------------------------------------------------------- mocap pairs


@needs_data
def test_mocap_pairs_deterministic_and_exact(pairs: MocapPairs) -> None:
    other = MocapPairs("train", clips=SAMPLE_CLIPS, length=10_000, seed=3)
    a, b = pairs.batch([0, 5, 9999]), other.batch([0, 5, 9999])
    for key in ("joints_2d", "joints_3d_cam", "visibility", "intrinsics", "world_to_camera", "frame"):
        assert torch.equal(a[key], b[key]), key
    single = pairs[5]
    assert torch.equal(single["joints_2d"], a["joints_2d"][1])  # a sample does not depend on its batch
    assert not torch.equal(MocapPairs("train", clips=SAMPLE_CLIPS, length=10, seed=4).batch([0])["joints_3d_cam"][0],
                           a["joints_3d_cam"][0])
    batch = pairs.batch(range(64))
    for i in range(64):
        fx, fy, cx, cy, *k = batch["intrinsics"][i].double().tolist()
        cam = KannalaBrandt(fx=fx, fy=fy, cx=cx, cy=cy, k=tuple(k), width=256, height=256, fov_deg=190.0)
        p3 = batch["joints_3d_cam"][i].double().numpy()
        uv = np.asarray(cam.project(p3))
        assert np.abs(uv - batch["joints_2d"][i].double().numpy()).max() < 1e-3
        assert np.array_equal(np.where(cam.in_image(p3), 2, 0), batch["visibility"][i].numpy())
        assert fx == fy and k[2] == k[3] == 0.0
    # the 3D joints are the world_to_camera transform of the clip's xr_egopose16 joints at that frame
    s = pairs[17]
    clip = next(c for c in pairs.clips if str(c.path) == s["clip"])
    motion = mocap.load(clip.path, scale="auto")
    f = int(np.flatnonzero(motion.frame_ids == int(s["frame"]))[0])
    _, can = mocap.to_canonical(motion.slice(f, f + 1))
    _, world = mocap.to_target(can, "xr_egopose16")
    T = s["world_to_camera"].double().numpy()
    assert np.abs(world[0] @ T[:3, :3].T + T[:3, 3] - s["joints_3d_cam"].double().numpy()).max() < 1e-5
    # egocentric view: the body lies below and in front of the camera, most joints in the image
    vis = batch["visibility"] > 0
    assert float(vis[:, 1:].float().mean()) > 0.9
    assert float(batch["joints_3d_cam"][:, XR16.index("LeftFoot"), 2].median()) > 0.8
    assert set(batch) >= {"id", "joints_2d", "joints_3d_cam", "visibility", "intrinsics", "image_size", "clip"}


@needs_data
def test_mocap_pairs_hold_out_clips(pairs: MocapPairs) -> None:
    assert not set(pairs.clip_ids) & set(HELD_OUT_CLIPS)
    test = MocapPairs("test", length=10)  # the default globs: every shared take, filtered before loading
    assert sorted(set(test.clip_ids)) == sorted(HELD_OUT_CLIPS)
    assert {"06_12", "07_05"} <= {clip_id(p) for p in find_clips()}  # per-subject AMC folders are found
    globs = ("mocap/cmu_bvh_mb/01_01.bvh", "mocap/cmu_asfamc/01_01.amc")  # one take in two formats
    assert len(find_clips(globs)) == 2 and len(find_clips(globs, unique_takes=True)) == 1
    assert clip_id("cmu_asfamc/07_05-walk.amc") == "07_05" and clip_id("martial_04.bvh") == "martial_04"
    with pytest.raises(ValueError, match="99_99"):
        MocapPairs("train", length=10, held_out=("99_99",), clips=["mocap/cmu_bvh_mb/02_01.bvh"])


# --------------------------------------------------------------------------- training


@needs_data
def test_tiny_pretraining_lowers_loss(pairs: MocapPairs, one_thread: None) -> None:
    pool = pairs.batch(range(2048))
    cfg = TrainConfig(kind="lifting", model=FisheyeConfig(hidden=256, calib_hidden=128), steps=200, batch_size=64)
    t0 = time.perf_counter()
    result = train(cfg, PooledBatches(pool, 64, seed=0), progress=False)
    seconds = time.perf_counter() - t0
    losses = [h["total"] for h in result.history]
    assert len(losses) == 200 and result.step == 200
    final = float(np.mean(losses[-10:]))
    assert final < 0.5 * losses[0], (losses[0], final)
    ac = [h["ac"] for h in result.history]
    assert float(np.mean(ac[-10:])) < 0.7 * ac[0]  # the calibration branch learns from L_ac alone
    test = MocapPairs("test", length=256, seed=1)
    metrics = evaluate(result.model, test.batches(128))
    assert metrics["samples"] == 256 and set(metrics["per_joint_mm"]) == set(XR16)
    assert metrics["mpjpe_mm"] == pytest.approx(np.mean(list(metrics["per_joint_mm"].values())))
    assert metrics["mpjpe_mm"] < 400 and math.isfinite(metrics["reproj_px"])
    print(f"200 steps of 64 in {seconds:.1f} s; loss {losses[0]:.4g} -> {final:.4g}; "
          f"held-out MPJPE {metrics['mpjpe_mm']:.0f} mm")


@needs_data
def test_full_model_train_step(pairs: MocapPairs, one_thread: None) -> None:
    """One image step of the full model runs and gives all four loss parts (images: noise here)."""
    cfg = TrainConfig(kind="full", model=FisheyeConfig(backbone=18, hidden=64, calib_hidden=32), steps=1,
                      batch_size=2, fraction_3d=0.5, loss=LossWeights(lambda_cal=1.0))
    batch = pairs.batch(range(2))
    batch["image"] = torch.rand(2, 3, 256, 256)
    result = train(cfg, lambda step: batch, progress=False)
    assert set(result.history[0]) >= {"hm", "3d", "ac", "cal", "total"}
    bad = dict(batch, image_size=torch.tensor([[512, 512]] * 2))
    with pytest.raises(ValueError, match="512x512"):
        evaluate(result.model, [bad])


def _lifting_run(tmp_path: Path, pool: dict, steps: int, name: str, resume: Path | None = None) -> object:
    cfg = TrainConfig(kind="lifting", model=_small(), steps=steps, batch_size=16, input_noise_px=1.0, save_every=3)
    return train(cfg, PooledBatches(pool, 16, seed=0), out=tmp_path / f"{name}.pt", resume=resume, progress=False)


@needs_data
def test_checkpoint_round_trip_resume_and_errors(pairs: MocapPairs, tmp_path: Path, one_thread: None) -> None:
    pool = pairs.batch(range(64))
    straight = _lifting_run(tmp_path, pool, 6, "straight")
    ckpt = tmp_path / "straight.pt"
    meta = json.loads(ckpt.with_suffix(".json").read_text())
    assert meta["kind"] == "lifting" and meta["step"] == 6 and meta["joint_names"] == XR16
    model, data = load_model(ckpt, kind="lifting", expect=_small())
    assert data.step == 6 and not model.training
    straight.model.eval()
    x, conf = lifting_inputs(pool["joints_2d"][:8], pool["visibility"][:8], (256, 256))
    with torch.no_grad():
        assert torch.equal(model(x, conf)["joints_3d"], straight.model(x, conf)["joints_3d"])
    # resume: 3 steps, checkpoint, 3 more from the checkpoint == 6 straight
    _lifting_run(tmp_path, pool, 3, "half")
    resumed = _lifting_run(tmp_path, pool, 6, "resumed", resume=tmp_path / "half.pt")
    assert resumed.step == 6 and [h["step"] for h in resumed.history] == [3, 4, 5]
    for (k, a), b in zip(straight.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        assert torch.allclose(a, b, atol=1e-6), k
    # the lifting weights go into a full model
    full = FisheyePoseNet(FisheyeConfig(backbone=18, hidden=64, calib_hidden=32))
    load_lifting_weights(full, ckpt)
    assert torch.equal(full.lifting.lift_out.weight, model.lift_out.weight)
    assert bool(full.lifting.out_stats_set)

    # errors name the file and the problem
    with pytest.raises(CheckpointError, match=r"architecture mismatch.*hidden: 64 != 128"):
        load_model(ckpt, expect=FisheyeConfig(hidden=128, calib_hidden=32))
    with pytest.raises(CheckpointError, match=r"kind: 'lifting' != 'full'"):
        load_model(ckpt, kind="full")
    with pytest.raises(CheckpointError, match="lifting architecture mismatch"):
        load_lifting_weights(FisheyePoseNet(FisheyeConfig(backbone=18, hidden=32, calib_hidden=32)), ckpt)
    raw = ckpt.read_bytes()
    trunc = tmp_path / "trunc.pt"
    trunc.write_bytes(raw[: len(raw) // 2])
    trunc.with_suffix(".json").write_text(ckpt.with_suffix(".json").read_text())
    with pytest.raises(CheckpointError, match=r"trunc\.pt.*truncated or corrupt"):
        load_model(trunc)
    trunc.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match=r"trunc\.pt.*truncated or corrupt"):
        load_model(trunc)
    with pytest.raises(CheckpointError, match=r"nothere\.pt: fisheye checkpoint file not found"):
        load_model(tmp_path / "nothere.pt")
    lonely = tmp_path / "lonely.pt"
    lonely.write_bytes(raw)
    with pytest.raises(CheckpointError, match=r"lonely\.json: checkpoint config not found"):
        load_model(lonely)
    lonely.with_suffix(".json").write_text("{broken")
    with pytest.raises(CheckpointError, match=r"lonely\.json: not a readable JSON"):
        load_model(lonely)
    # JSON and .pt disagree (e.g. a .pt copied over another run's)
    edited = dict(meta, config=dict(meta["config"], model=dict(meta["config"]["model"], hidden=32)))
    lonely.with_suffix(".json").write_text(json.dumps(edited))
    with pytest.raises(CheckpointError, match=r"lonely\.json does not match lonely\.pt.*model\.hidden: 32 vs 64"):
        load_model(lonely)
    # weights that do not fit the architecture the checkpoint claims
    state = torch.load(ckpt, weights_only=True)
    state["config"]["model"]["hidden"] = 32
    torch.save(state, lonely)
    edited["config"] = state["config"]
    lonely.with_suffix(".json").write_text(json.dumps(edited))
    shapes = r"lonely\.pt: weights do not fit.*shape mismatch: lift_blocks\.0\.body\.0\.bias \(64,\) in the file"
    with pytest.raises(CheckpointError, match=shapes):
        load_model(lonely)
    with pytest.raises(CheckpointError, match="cannot resume: architecture differs"):
        train(TrainConfig(kind="lifting", model=_small(num_blocks=1), steps=8), lambda s: pool, resume=ckpt,
              progress=False)
    with pytest.raises(ValueError, match=r"config\.kind"):
        save_checkpoint(tmp_path / "x.pt", model, TrainConfig(kind="full", model=_small()))


# --------------------------------------------------------------------------- data loading, estimate, CLI


@needs_data
def test_step_loader_is_resumable(pairs: MocapPairs) -> None:
    loader = StepLoader(pairs, 8, num_workers=0)
    streamed = [loader(s)["joints_2d"] for s in range(4)]
    assert torch.equal(streamed[1], pairs.batch(range(8, 16))["joints_2d"])
    assert torch.equal(StepLoader(pairs, 8)(3)["joints_2d"], streamed[3])  # a run resumed at step 3
    shuffled = StepLoader(pairs, 8, shuffle=True, seed=1)
    first = shuffled(2)["id"]
    assert StepLoader(pairs, 8, shuffle=True, seed=1)(2)["id"] == first and first != pairs.batch(range(16, 24))["id"]


def test_estimate_image_maps_back_to_the_input_image(one_thread: None) -> None:
    torch.manual_seed(0)
    model = FisheyePoseNet(FisheyeConfig(backbone=18, hidden=64, calib_hidden=32)).eval()
    rgb = (np.random.default_rng(0).random((384, 512, 3)) * 255).astype(np.uint8)
    est = estimate_image(model, rgb, image="x.png")
    assert set(est) >= {"estimator", "image", "joint_names", "joints_2d", "joints_3d_cam", "camera", "scores"}
    assert est["estimator"] == "fisheye" and est["joint_names"] == XR16 and est["camera"] == est["predicted_camera"]
    assert validate_estimate(est)["parents"] == list(mocap.load_target("xr_egopose16").parents)
    known = {"model": "equidistant", "fx": 150.0, "fy": 150.0, "cx": 255.5, "cy": 191.5, "width": 512, "height": 384}
    assert estimate_image(model, rgb, camera=known)["camera"] == known
    with pytest.raises(ValueError, match="given camera is 256x256"):
        estimate_image(model, rgb, camera=dict(known, width=256, height=256))
    cam = from_dict(est["camera"])  # a valid camera spec of the original image
    assert (cam.width, cam.height) == (512, 384)
    f0 = equidistant_focal(256, 190.0)
    # letterboxed to 512 x 512 (64 black rows above and below), then halved: fx = fy = 2 f0
    assert cam.fx == pytest.approx(2 * f0, rel=1e-5) and cam.fy == pytest.approx(2 * f0, rel=1e-5)
    assert (cam.cx, cam.cy) == pytest.approx((255.5, 191.5), abs=1e-3)
    assert est["low_confidence"] is False and est["reason"] == ""
    blank = estimate_image(model, np.full((100, 80, 3), 7, np.uint8))
    assert blank["low_confidence"] is True and "blank" in blank["reason"]
    picky = estimate_image(model, rgb, confidence_threshold=2.0)  # heatmap peaks are < 2: always low
    assert picky["low_confidence"] is True and "threshold" in picky["reason"]
    boxed, s, px, py = letterbox(rgb, (256, 256))
    with torch.no_grad():
        out = model(torch.from_numpy(boxed.transpose(2, 0, 1).copy()).float()[None] / 255)
    back = torch.tensor([px, py], dtype=torch.float64)
    uv = (out["joints_2d"][0].double() + 0.5) / s - 0.5 - back
    assert (s, px, py) == (0.5, 0, 64) and np.allclose(est["joints_2d"], uv.numpy(), atol=1e-4)
    # projecting with the returned camera = projecting with the network's calibration, then mapping back
    j3 = out["joints_3d"][0].double()
    net_uv = project_with_calib(j3[None], out["calib"].double())[0]
    assert np.allclose(np.asarray(cam.project(j3.numpy())), ((net_uv + 0.5) / s - 0.5 - back).numpy(), atol=1e-3)


@pytest.mark.parametrize("shape", [(384, 512), (512, 300), (64, 64), (1024, 1280)])
def test_letterbox_maps_pixels_exactly(shape: tuple[int, int]) -> None:
    """A bright square's centroid lands where (u + pad + 0.5) s - 0.5 says, for wide, tall and square images."""
    H, W = shape
    u, v = 0.37 * W, 0.61 * H
    rgb = np.zeros((H, W, 3), np.uint8)
    r = max(4, W // 16)
    x0, y0 = round(u) - r, round(v) - r
    rgb[y0:y0 + 2 * r + 1, x0:x0 + 2 * r + 1] = 255
    cu, cv = x0 + r, y0 + r  # exact centre of the square (pixel-centre convention)
    out, s, px, py = letterbox(rgb, (128, 128))
    assert out.shape == (128, 128, 3)
    w = out[..., 0].astype(np.float64)
    ys, xs = np.mgrid[0:128, 0:128]
    centroid = np.array([(w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()])
    expected = (np.array([cu + px, cv + py]) + 0.5) * s - 0.5
    assert centroid == pytest.approx(expected, abs=0.05)
    assert s == pytest.approx(128 / max(W, H))


@needs_data
def test_cli_train_evaluate_and_errors(tmp_path: Path, one_thread: None, capsys: pytest.CaptureFixture) -> None:
    ckpt = tmp_path / "lift.pt"
    common = ["--data", "mocap", "--out", str(ckpt), "--batch-size", "16", "--hidden", "32", "--workers", "0",
              "--no-progress", "--save-every", "2"]
    assert cli_main(["train", *common, "--steps", "3"]) == 0
    assert cli_main(["train", *common, "--steps", "5", "--resume", str(ckpt)]) == 0
    assert json.loads(ckpt.with_suffix(".json").read_text())["step"] == 5
    metrics = tmp_path / "m.json"
    assert cli_main(["evaluate", "--checkpoint", str(ckpt), "--data", "mocap", "--samples", "64", "--workers", "0",
                     "--json", str(metrics)]) == 0
    assert set(json.loads(metrics.read_text())["per_joint_mm"]) == set(XR16)
    assert cli_main(["evaluate", "--checkpoint", str(tmp_path / "missing.pt"), "--data", "mocap"]) == 2
    assert cli_main(["train", *common, "--steps", "6", "--resume", str(ckpt), "--backbone", "18"]) == 2
    err = capsys.readouterr().err
    assert "missing.pt: fisheye checkpoint file not found" in err and "cannot resume: architecture differs" in err


@needs_data
def test_torchrun_data_parallel_keeps_ranks_in_sync(tmp_path: Path) -> None:
    """Two Gloo processes under torchrun: identical weights on both ranks, the loss falls, one checkpoint."""
    import json
    import os
    import socket
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    script = Path(__file__).parent / "scripts" / "ddp_train.py"
    env = dict(os.environ, OMP_NUM_THREADS="1", MASTER_ADDR="127.0.0.1")
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
                           "--master_addr", "127.0.0.1", "--master_port", str(port), str(script), str(tmp_path)],
                          env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    w0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    w1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    params = [k for k in w0 if "running" not in k and "num_batches" not in k]
    assert params and all(torch.equal(w0[k], w1[k]) for k in params)  # gradients were averaged
    assert any(not torch.equal(w0[k], w1[k]) for k in w0 if "running_mean" in k)  # each rank saw its own rows
    losses = json.loads((tmp_path / "rank0.json").read_text())
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])
    model, data = load_model(tmp_path / "ckpt.pt")
    assert data.step == 40 and all(torch.equal(model.state_dict()[k], w0[k]) for k in params)


@needs_data
def test_experiment_mirror_augmentation_keeps_labels_exact(tmp_path: Path) -> None:
    """Mirrored samples: the mirrored 3D joints through the mirrored lens project onto the mirrored 2D joints,
    and the image is flipped (checked at the pixels of a joint)."""
    from datagen.core.cameras import KannalaBrandt
    from pipeline.common.mirror import mirror_permutation
    from pipeline.fisheye.experiment import _augmented, load_pool
    from pipeline.fisheye.train import PooledBatches, subset_batch
    from tests.fixtures_dataset import make_synthetic_dataset

    names = list(mocap.load_target("xr_egopose16").joint_names)
    perm = mirror_permutation(names)
    assert [names[i] for i in perm][2:5] == ["RightArm", "RightForeArm", "RightHand"] and perm[perm[5]] == 5
    root = make_synthetic_dataset(tmp_path / "ds", n=6)
    pool = load_pool(root, 64, progress=False)
    fisheye = [i for i, k in enumerate(pool["intrinsics"][:, 4:].abs().sum(dim=1) > 0) if k]
    pool = subset_batch({k: v for k, v in pool.items() if k not in ("category", "person_mask")}, fisheye)
    get = _augmented(PooledBatches(pool, len(fisheye), seed=0), names)
    flipped_any = False
    for step in range(6):
        b = get(step)
        for i in range(len(fisheye)):
            fx, fy, cx, cy, *k = b["intrinsics"][i].double().tolist()
            cam = KannalaBrandt(fx=fx, fy=fy, cx=cx, cy=cy, k=tuple(k), width=64, height=64)
            uv = np.asarray(cam.project(b["joints_3d_cam"][i].double().numpy()))
            assert np.abs(uv - b["joints_2d"][i].double().numpy()).max() < 1e-3
            src = next(j for j, sid in enumerate(pool["id"]) if sid == b["id"][i])
            if not torch.equal(b["joints_2d"][i], pool["joints_2d"][src]):
                flipped_any = True
                assert torch.allclose(b["joints_2d"][i, perm, 0], 63 - pool["joints_2d"][src, :, 0], atol=1e-4)
                ratio = b["image"][i].mean(dim=0) / pool["image"][src].mean(dim=0).flip(-1).clamp_min(1e-3)
                assert float(ratio.std()) < 0.2  # the same picture mirrored, up to the photometric jitter
    assert flipped_any


@needs_data
def test_sample_to_input_keeps_projection_exact(tmp_path: Path) -> None:
    """A dataset sample letterboxed to the model input: its 3D joints through the scaled lens land on its 2D joints."""
    from datagen.core.cameras import KannalaBrandt
    from pipeline.common.dataset import PoseDataset
    from pipeline.fisheye.estimate import sample_to_input
    from tests.fixtures_dataset import make_synthetic_dataset

    root = make_synthetic_dataset(tmp_path / "ds", n=6, width=96, height=64)
    ds = PoseDataset(root, joint_set="xr_egopose16")
    checked = 0
    for i in range(len(ds)):
        s = ds[i]
        if s["camera_model"] != "kannala_brandt":
            continue
        out = sample_to_input(s, (128, 128))
        assert out["image"].shape == (3, 128, 128) and out["image_size"].tolist() == [128, 128]
        fx, fy, cx, cy, *k = out["intrinsics"].double().tolist()
        cam = KannalaBrandt(fx=fx, fy=fy, cx=cx, cy=cy, k=tuple(k), width=128, height=128)
        uv = np.asarray(cam.project(out["joints_3d_cam"].double().numpy()))
        assert np.abs(uv - out["joints_2d"].double().numpy()).max() < 1e-3
        assert fx == pytest.approx(s["intrinsics"][0].item() * 128 / 96, rel=1e-6)
        checked += 1
    assert checked >= 1
