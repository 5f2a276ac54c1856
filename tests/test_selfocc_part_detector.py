"""Estimator A's part detector and 2D front end (pipeline.selfocc.front_end.part_detector and .detect).

Runs on the Blender-free fake dataset of ``tests/fixtures_dataset.py`` (real on-disk format). The
training tests use a reduced architecture (64 x 64 crops, 32 deconvolution channels) so that 30
real optimisation steps fit in a few seconds on a shared 2-core CPU; shapes and the checkpoint
format are also checked on the default 128 x 128 network.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from datagen.dataset.layout import DatasetError
from datagen.mocap import load_target
from pipeline.common.dataset import PoseDataset
from pipeline.common.heatmaps import heatmap_targets, heatmap_to_pixels
from pipeline.common.mirror import mirror_permutation
from pipeline.common.nets import ResNet
from pipeline.selfocc.front_end.crops import (
    apply_affine,
    box_from_coco,
    box_from_joints,
    cells_to_crop,
    crop_to_cells,
    crop_transform,
    invert_affine,
    warp_crop,
)
from pipeline.selfocc.front_end.detect import MIN_BOX_HEIGHT_PX, detect_2d, load_front_end, score_maps
from pipeline.selfocc.front_end.part_detector import (
    PartDetector,
    PartDetectorCheckpointError,
    PartDetectorConfig,
    load_part_detector,
    read_part_detector,
    save_part_detector,
)
from pipeline.selfocc.front_end.part_detector_training import (
    NO_AUGMENT,
    Augment,
    crop_loss,
    make_crop,
    train_part_detector,
)
from pipeline.selfocc.front_end.pictorial import infer
from pipeline.selfocc.front_end.types import Detection2D
from tests.fixtures_dataset import make_synthetic_dataset

SMALL = PartDetectorConfig(input_size=64, stages=2, deconv_layers=1, deconv_channels=32)  # 16 x 16 maps, 4 px cells
NAMES = list(load_target("humaneva15").joint_names)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: on a shared, loaded 2-core machine two OpenMP threads run ~10x slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_synthetic_dataset(tmp_path_factory.mktemp("pd_data") / "ds", n=6, seed=0)


@pytest.fixture(scope="module")
def trained(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pd_model") / "part_detector.pt"
    return train_part_detector([dataset], out, steps=30, batch_size=4, lr=2e-3, seed=0, progress=False,
                               config=SMALL, save_every=0)


def _rgb(sample: dict) -> np.ndarray:
    return (sample["image"].numpy().transpose(1, 2, 0) * 255.0).round().astype(np.uint8)


def _eval_set(dataset: Path, config: PartDetectorConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Un-augmented crops of every fake sample (independent of the training batches)."""
    ds = PoseDataset(dataset, joint_set="humaneva15")
    rng = np.random.default_rng(0)
    perm = mirror_permutation(NAMES)
    crops, joints, vis = [], [], []
    for i in range(len(ds)):
        s = ds[i]
        c, j, v = make_crop(_rgb(s), s["joints_2d"].numpy().astype(np.float64), s["visibility"].numpy(), config,
                            rng, NO_AUGMENT, perm)
        crops.append(c)
        joints.append(j)
        vis.append(v)
    x = torch.from_numpy(np.stack(crops).transpose(0, 3, 1, 2).copy()).float() / 255.0
    return x, torch.from_numpy(np.stack(joints)).float(), torch.from_numpy(np.stack(vis))


# --------------------------------------------------------------------------- crops and coordinates


def test_crop_transform_geometry_and_round_trip() -> None:
    box = (10.0, 20.0, 110.0, 70.0)  # 100 x 50 px
    M = crop_transform(box, size=128, margin=0.15)
    side = 100.0 * 1.3
    # box centre -> crop centre; the crop square's outer edges -> the crop's outer edges
    np.testing.assert_allclose(apply_affine(M, [60.0, 45.0]), [63.5, 63.5], atol=1e-12)
    np.testing.assert_allclose(apply_affine(M, [60.0 - side / 2, 45.0 - side / 2]), [-0.5, -0.5], atol=1e-12)
    np.testing.assert_allclose(apply_affine(M, [60.0 + side / 2, 45.0 + side / 2]), [127.5, 127.5], atol=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(50):
        x0, y0 = rng.uniform(-50, 300, 2)
        b = (x0, y0, x0 + rng.uniform(1, 400), y0 + rng.uniform(1, 400))
        M = crop_transform(b, size=int(rng.integers(16, 256)), margin=float(rng.uniform(0, 0.5)),
                           rotation_deg=float(rng.uniform(-180, 180)), flip=bool(rng.integers(2)))
        p = rng.uniform(-500, 1000, (20, 2))
        np.testing.assert_allclose(apply_affine(invert_affine(M), apply_affine(M, p)), p, rtol=0, atol=1e-9)
        q = rng.uniform(-10, 300, (20, 2))
        np.testing.assert_allclose(apply_affine(M, apply_affine(invert_affine(M), q)), q, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="x1 > x0"):
        crop_transform((5.0, 5.0, 5.0, 10.0))


@pytest.mark.parametrize("rotation,flip", [(0.0, False), (17.0, False), (-20.0, True)])
def test_warp_crop_samples_the_transform(rotation: float, flip: bool) -> None:
    """Independent oracle: cv2.warpAffine moves a single bright pixel to where the affine maps it."""
    img = np.zeros((120, 160, 3), np.uint8)
    u, v = 71, 52
    img[v, u] = 255
    M = crop_transform((60.0, 40.0, 90.0, 70.0), size=128, margin=0.15, rotation_deg=rotation, flip=flip)
    crop = warp_crop(img, M, 128).astype(np.float64)[..., 0]
    ys, xs = np.mgrid[0:128, 0:128]
    centroid = np.array([(crop * xs).sum(), (crop * ys).sum()]) / crop.sum()
    np.testing.assert_allclose(centroid, apply_affine(M, [u, v]), atol=0.05)


def test_cell_convention_matches_the_fisheye_heatmaps() -> None:
    cfg = PartDetectorConfig()
    assert cfg.heatmap_size == 32 and cfg.cell_px == 4.0
    cells = np.random.default_rng(2).uniform(-1, 33, (10, 2))
    ref = heatmap_to_pixels(torch.from_numpy(cells), (32, 32), (128, 128)).numpy()
    np.testing.assert_allclose(cells_to_crop(cells, cfg), ref, atol=1e-12)
    np.testing.assert_allclose(crop_to_cells(cells_to_crop(cells, cfg), cfg), cells, atol=1e-12)
    # heatmap_targets puts a joint at crop pixel p on the cell crop_to_cells(p)
    p = cells_to_crop(np.array([[10.0, 19.0]]), cfg)
    t, w = heatmap_targets(torch.tensor(p[None]), torch.tensor([[2]]), (128, 128), (32, 32), 1.5, 9)
    assert float(w) == 1.0
    assert np.unravel_index(int(t[0, 0].argmax()), (32, 32)) == (19, 10)
    assert float(t[0, 0, 19, 10]) == pytest.approx(1.0)


def test_boxes_and_flip_augmentation(dataset: Path) -> None:
    assert box_from_coco([10, 20, 30, 40]) == (9.5, 19.5, 39.5, 59.5)
    j = np.array([[10.0, 20.0], [30.0, 60.0], [np.nan, 0.0], [500.0, 500.0]])
    b = box_from_joints(j, np.array([True, True, True, False]))
    assert b == pytest.approx((8.0, 16.0, 32.0, 64.0))  # extent 20 x 40 padded 10 % per side
    perm = mirror_permutation(NAMES)
    assert [NAMES[i] for i in perm][:9] == ["pelvis", "thorax", "head", "r_shoulder", "r_elbow", "r_wrist",
                                             "l_shoulder", "l_elbow", "l_wrist"]
    s = PoseDataset(dataset, joint_set="humaneva15")[0]
    rgb, uv, vis = _rgb(s), s["joints_2d"].numpy().astype(np.float64), s["visibility"].numpy()
    cfg = PartDetectorConfig()
    crop, jc, vc = make_crop(rgb, uv, vis, cfg, np.random.default_rng(0), NO_AUGMENT, perm)
    flipped = Augment(flip=1.0, scale=(1.0, 1.0), shift=0.0, rotation_deg=0.0, brightness=(1.0, 1.0),
                      contrast=(1.0, 1.0), channel=(1.0, 1.0), noise=0.0)
    crop_f, jf, vf = make_crop(rgb, uv, vis, cfg, np.random.default_rng(0), flipped, perm)
    assert np.abs(crop_f.astype(int) - crop[:, ::-1].astype(int)).max() <= 1
    np.testing.assert_allclose(jf[:, 0], 127.0 - jc[perm, 0], atol=1e-9)
    np.testing.assert_allclose(jf[:, 1], jc[perm, 1], atol=1e-9)
    np.testing.assert_array_equal(vf, vc[perm])
    # the un-augmented crop puts the joints where the crop transform says
    M = crop_transform(box_from_joints(uv, vis > 0), 128, cfg.margin)
    np.testing.assert_allclose(jc, apply_affine(M, uv), atol=1e-9)


# --------------------------------------------------------------------------- network


def test_resnet_stages_and_default_detector_shape() -> None:
    r3 = ResNet(18, stages=3)
    assert r3.out_channels == 256 and not hasattr(r3, "layer4")
    assert tuple(r3(torch.zeros(1, 3, 128, 128)).shape) == (1, 256, 8, 8)
    assert ResNet(50, stages=2).out_channels == 512
    det = PartDetector()
    n_params = sum(p.numel() for p in det.parameters())
    assert 4 * n_params < 15e6
    assert tuple(det.heatmaps(np.zeros((128, 128, 3), np.uint8)).shape) == (1, 15, 32, 32)
    with pytest.raises(ValueError, match="expected crops"):
        det(torch.zeros(1, 3, 100, 100))


# --------------------------------------------------------------------------- training and checkpoints


def test_training_lowers_the_heatmap_loss(dataset: Path, trained: Path) -> None:
    x, j, v = _eval_set(dataset, SMALL)
    torch.manual_seed(0)
    fresh = PartDetector(SMALL).eval()  # the trained run's initial weights (same seed)
    model = load_part_detector(trained)
    with torch.no_grad():
        before = float(crop_loss(fresh, x, j, v))
        after = float(crop_loss(model, x, j, v))
        # an all-zero prediction scores the targets' mean square
        t, w = heatmap_targets(j, v, (64, 64), (16, 16), SMALL.sigma, SMALL.window)
        zero = float((t.square() * w[..., None, None]).mean())
    assert before == pytest.approx(zero, rel=0.05)
    assert after < 0.8 * before, (before, after)
    meta = json.loads(trained.with_suffix(".json").read_text())
    assert meta["step"] == 30 and meta["data"]["samples"] == 6 and meta["config"] == SMALL.to_dict()
    assert meta["losses"][-1]["step"] == 30 and meta["losses"][-1]["loss"] < meta["losses"][0]["loss"]
    assert (trained.parent / "pictorial.npz").is_file()


def test_resume_continues_the_same_run(dataset: Path, tmp_path: Path) -> None:
    kw = dict(batch_size=2, lr=1e-3, seed=3, progress=False, config=SMALL, save_every=0, fit_pictorial=False)
    a = train_part_detector([dataset], tmp_path / "a" / "m.pt", steps=6, **kw)
    b = tmp_path / "b" / "m.pt"
    train_part_detector([dataset], b, steps=6, stop_at=3, **kw)  # an interrupted run
    assert json.loads(b.with_suffix(".json").read_text())["step"] == 3
    train_part_detector([dataset], b, steps=6, **kw)
    sa, sb = load_part_detector(a).state_dict(), load_part_detector(b).state_dict()
    meta = json.loads(b.with_suffix(".json").read_text())
    assert meta["step"] == 6 and [h["step"] for h in meta["losses"]] == [3, 6]  # continued, not restarted
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=0, atol=1e-6, msg=k)
    c = tmp_path / "c" / "m.pt"
    train_part_detector([dataset], c, steps=6, stop_at=3, **kw)
    c.with_suffix(".optim.pt").write_bytes(b"junk")
    with pytest.raises(PartDetectorCheckpointError, match=r"m\.optim\.pt: cannot resume"):
        train_part_detector([dataset], c, steps=6, **kw)


def test_checkpoint_round_trip_and_bad_files(tmp_path: Path) -> None:
    torch.manual_seed(5)
    det = PartDetector()
    with torch.no_grad():  # non-trivial BN statistics
        det.backbone.bn1.running_mean.uniform_(-1, 1)
    path = save_part_detector(tmp_path / "part_detector.pt", det, step=7, meta={"losses": []})
    assert path.stat().st_size < 15e6
    loaded, meta = read_part_detector(path)
    assert meta["step"] == 7 and meta["joint_names"] == NAMES
    crop = np.random.default_rng(0).integers(0, 256, (2, 128, 128, 3), dtype=np.uint8)
    np.testing.assert_array_equal(det.heatmaps(crop), loaded.heatmaps(crop))

    raw = path.read_bytes()
    bad = tmp_path / "bad" / "part_detector.pt"
    bad.parent.mkdir()
    bad.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PartDetectorCheckpointError, match=r"part_detector\.pt.*truncated or corrupt"):
        load_part_detector(bad)
    bad.write_bytes(b"\x00" * 1000)
    with pytest.raises(PartDetectorCheckpointError, match="truncated or corrupt"):
        load_part_detector(bad)
    # JSON that does not describe the weights next to it
    bad.write_bytes(raw)
    meta_bad = json.loads(path.with_suffix(".json").read_text())
    meta_bad["config"]["deconv_channels"] = 64
    bad.with_suffix(".json").write_text(json.dumps(meta_bad))
    with pytest.raises(PartDetectorCheckpointError, match="does not match"):
        load_part_detector(bad)
    bad.with_suffix(".json").unlink()
    with pytest.raises(PartDetectorCheckpointError, match=r"part_detector\.json"):
        load_part_detector(bad)
    assert issubclass(PartDetectorCheckpointError, ValueError)
    # weights of another architecture under a consistent config
    other = save_part_detector(tmp_path / "other" / "part_detector.pt", PartDetector(SMALL))
    state = torch.load(other, weights_only=True)
    state["config"] = PartDetectorConfig().to_dict()
    torch.save(state, other)
    m = json.loads(other.with_suffix(".json").read_text())
    m["config"] = PartDetectorConfig().to_dict()
    other.with_suffix(".json").write_text(json.dumps(m))
    with pytest.raises(PartDetectorCheckpointError, match="do not fit"):
        load_part_detector(other)


# --------------------------------------------------------------------------- front end


def test_detect_2d_parts_maps_cells_to_image_pixels(dataset: Path, trained: Path) -> None:
    detector, pictorial = load_front_end(trained.parent)
    ds = PoseDataset(dataset, joint_set="humaneva15")
    s = ds[0]
    rgb = _rgb(s)
    H, W = rgb.shape[:2]
    box = (40.0, 30.0, 80.0, 90.0)  # its 1.3x square crop lies inside the 128 x 128 image
    for fe in ("parts", "parts+selfocc"):
        det = detect_2d(rgb, fe, box=box, detector=detector, pictorial=pictorial)
        assert isinstance(det, Detection2D) and det.front_end == fe
        assert det.joints_2d.shape == (15, 2) and det.scores.shape == (15,) and det.occluded.shape == (15,)
        assert np.isfinite(det.joints_2d).all()
        assert ((det.joints_2d >= -0.5) & (det.joints_2d <= [W - 0.5, H - 0.5])).all()
        assert ((det.scores >= 0) & (det.scores <= 1)).all()
        json.dumps(det.to_dict())
        # independent arithmetic of the chain cell -> crop pixel -> image pixel (no rotation)
        maps, M = score_maps(detector, rgb, box)
        hm = detector.heatmaps(warp_crop(rgb, M, 64))[0].astype(np.float64)
        np.testing.assert_allclose(maps, np.log(np.maximum(hm, 1e-3)), rtol=0, atol=1e-12)
        assert maps.shape == (15, 16, 16) and maps.min() >= math.log(1e-3) - 1e-12
        res = infer(maps, pictorial, self_occlusion=fe == "parts+selfocc")
        np.testing.assert_array_equal(det.occluded, res.occluded)
        side = 60.0 * 1.3
        crop_px = (res.joints + 0.5) * 4.0 - 0.5
        expect = np.array([60.0, 60.0]) + (crop_px - 31.5) * side / 64.0
        offset = np.abs(det.joints_2d - expect)  # the quarter-cell refinement: 0 or 1 crop px
        scale = side / 64.0
        assert np.all(np.isclose(offset, 0.0, atol=1e-9) | np.isclose(offset, scale, atol=1e-9))
        assert np.all(np.isclose(offset[det.occluded], 0.0, atol=1e-9))
    whole = detect_2d(rgb, "parts", detector=detector, pictorial=pictorial)
    assert whole.box == (-0.5, -0.5, W - 0.5, H - 0.5)


def test_low_confidence_blank_and_tiny_boxes(trained: Path, tmp_path: Path) -> None:
    detector, pictorial = load_front_end(trained.parent)
    blank = np.full((96, 96, 3), 200, np.uint8)
    det = detect_2d(blank, "parts", detector=detector, pictorial=pictorial, threshold=0.0)
    assert det.low_confidence and "blank" in det.reason
    rng = np.random.default_rng(0)
    noisy = rng.integers(0, 256, (200, 200, 3), dtype=np.uint8)
    tiny = detect_2d(noisy, "parts", box=(50.0, 50.0, 70.0, 70.0), detector=detector, pictorial=pictorial,
                     threshold=0.0)
    assert tiny.low_confidence and "px tall" in tiny.reason and 20.0 < MIN_BOX_HEIGHT_PX
    ok = detect_2d(noisy, "parts", box=(20.0, 20.0, 180.0, 180.0), detector=detector, pictorial=pictorial,
                   threshold=0.0)
    assert not ok.low_confidence and ok.reason == ""
    strict = detect_2d(noisy, "parts", box=(20.0, 20.0, 180.0, 180.0), detector=detector, pictorial=pictorial,
                       threshold=1.01)
    assert strict.low_confidence and "mean part score" in strict.reason
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"broken\.png"):
        detect_2d(broken, "parts", detector=detector, pictorial=pictorial)
    with pytest.raises(ValueError, match="front_end"):
        detect_2d(noisy, "hog", detector=detector, pictorial=pictorial)
    with pytest.raises(ValueError, match="load_front_end"):
        detect_2d(noisy, "parts")
    with pytest.raises(PartDetectorCheckpointError, match=r"part_detector\.pt: part-detector checkpoint file"):
        load_front_end(tmp_path)


def test_front_end_files_are_checked(trained: Path, tmp_path: Path) -> None:
    d = tmp_path / "m"
    d.mkdir()
    for name in ("part_detector.pt", "part_detector.json"):
        (d / name).write_bytes((trained.parent / name).read_bytes())
    with pytest.raises(ValueError, match=r"pictorial\.npz: pictorial model not found"):
        load_front_end(d)
    (d / "pictorial.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match=r"pictorial\.npz: not a readable"):
        load_front_end(d)
