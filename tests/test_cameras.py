"""Camera models against independent oracles: cv2.fisheye, cv2.projectPoints, closed forms."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from datagen.core import cameras
from datagen.core.calibration import CalibrationError, load_calibration, read_kalibr, read_opencv_fisheye
from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.cameras import CameraModelError, from_dict
from datagen.core.paths import data_dir

TUM_VI = data_dir() / "fisheye" / "opencv_equidistant" / "tum_vi_kalibr_imucam_chain.yaml"


def random_directions(rng: np.random.Generator, n: int, max_theta_deg: float, min_theta_deg: float = 0.0):
    """Unit directions with angle to +z uniform in [min, max] degrees and uniform azimuth."""
    theta = np.radians(rng.uniform(min_theta_deg, max_theta_deg, n))
    phi = rng.uniform(-np.pi, np.pi, n)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)


def fisheye_models(rng: np.random.Generator, fov_deg: float = 190.0, count: int = 20):
    sampler = FisheyeSampler(fov_deg=fov_deg)
    models = [sampler.sample(rng) for _ in range(count)]
    models.append(load_calibration(TUM_VI))
    models.append(from_dict({"model": "equidistant", "f": 70.0, "cx": 127.5, "cy": 127.5, "fov_deg": 220}))
    return models


# ------------------------------------------------------------------ oracles


def test_kannala_brandt_equals_cv2_fisheye_in_front_of_camera() -> None:
    rng = np.random.default_rng(1)
    for model in fisheye_models(rng):
        dirs = random_directions(rng, 500, 89.9)
        pts = dirs * rng.uniform(0.2, 8.0, (500, 1))
        ours = model.project(pts)
        ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                           model.intrinsic_matrix(), np.array(model.k))
        assert np.abs(ours - ref.reshape(-1, 2)).max() < 1e-9


def test_kannala_brandt_is_right_beyond_90_degrees_where_cv2_is_not() -> None:
    model = from_dict({"model": "kannala_brandt", "f": 80.0, "cx": 127.5, "cy": 127.5,
                       "k": [0.02, -0.004], "fov_deg": 220})
    theta = np.radians([95.0, 105.0, 110.0])
    pts = np.stack([np.sin(theta), np.zeros(3), np.cos(theta)], 1)  # along +x, z < 0
    u = model.project(pts)[:, 0]
    k1, k2 = 0.02, -0.004
    expected = 127.5 + 80.0 * theta * (1 + k1 * theta**2 + k2 * theta**4)
    assert np.abs(u - expected).max() < 1e-9
    ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                       model.intrinsic_matrix(), np.array(model.k))
    assert np.abs(ref.reshape(-1, 2)[:, 0] - expected).min() > 10.0  # cv2 folds these back


def test_pinhole_equals_cv2_project_points() -> None:
    rng = np.random.default_rng(2)
    model = from_dict({"model": "pinhole", "fx": 300.0, "fy": 310.0, "cx": 120.3, "cy": 130.9,
                       "width": 256, "height": 256})
    pts = random_directions(rng, 300, 60.0) * 3.0
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), model.intrinsic_matrix(), np.zeros(5))
    assert np.abs(model.project(pts) - ref.reshape(-1, 2)).max() < 1e-9
    rays = model.unproject(model.project(pts))
    assert np.abs(rays - pts / np.linalg.norm(pts, axis=1, keepdims=True)).max() < 1e-12


def test_equidistant_matches_cycles_mapping() -> None:
    """Cycles FISHEYE_EQUIDISTANT: theta = r_px / (W/2) * fov/2 (square image)."""
    fov = 190.0
    f = cameras.equidistant_focal(256, fov)
    model = from_dict({"model": "equidistant", "f": f, "cx": 127.5, "cy": 127.5, "fov_deg": fov})
    theta = np.radians(np.linspace(0, fov / 2, 9))
    pts = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], 1)
    r_px = model.project(pts)[:, 0] - 127.5
    assert np.allclose(r_px / 128.0 * np.radians(fov) / 2, theta, atol=1e-12)


# ------------------------------------------------------------------ numpy / torch / round trip


def test_numpy_and_torch_agree() -> None:
    rng = np.random.default_rng(3)
    for model in [*fisheye_models(rng, fov_deg=220.0, count=5),
                  from_dict({"model": "pinhole", "f": 200.0, "cx": 128, "cy": 128})]:
        max_theta = model.fov_deg / 2 if model.model != "pinhole" else 60.0
        pts = random_directions(rng, 400, max_theta) * rng.uniform(0.3, 5.0, (400, 1))
        uv_np = model.project(pts)
        uv_t = model.project(torch.tensor(pts, dtype=torch.float64))
        assert isinstance(uv_t, torch.Tensor)
        assert np.abs(uv_t.numpy() - uv_np).max() < 1e-6
        rays_t = model.unproject(torch.tensor(uv_np))
        assert np.abs(rays_t.numpy() - model.unproject(uv_np)).max() < 1e-9


@pytest.mark.parametrize("fov_deg", [120.0, 190.0, 220.0])
def test_round_trip_over_the_whole_field_of_view(fov_deg: float) -> None:
    rng = np.random.default_rng(4)
    for model in fisheye_models(rng, fov_deg=fov_deg, count=10)[:-2]:
        dirs = random_directions(rng, 2000, fov_deg / 2)
        dirs[:3] = [[0, 0, 1], [math.sin(model.max_theta), 0, math.cos(model.max_theta)],
                    [0, -math.sin(model.max_theta), math.cos(model.max_theta)]]
        assert model.in_fov(dirs).all()
        uv = model.project(dirs)
        rays = model.unproject(uv)
        assert np.abs(np.linalg.norm(rays, axis=1) - 1).max() < 1e-12
        assert np.abs(model.project(rays) - uv).max() < 1e-6
        assert np.abs(rays - dirs).max() < 1e-9
    # pixels -> rays -> pixels across the image circle
    model = fisheye_models(rng, fov_deg=220.0, count=1)[0]
    r_max = model.fx * float(model.theta_d(np.array(model.max_theta)))
    ang = rng.uniform(-np.pi, np.pi, 2000)
    rad = r_max * np.sqrt(rng.uniform(0, 1, 2000))
    uv = np.stack([model.cx + rad * np.cos(ang), model.cy + rad * np.sin(ang)], 1)
    assert np.abs(model.project(model.unproject(uv)) - uv).max() < 1e-6


def test_gradcheck_through_intrinsics_distortion_and_points() -> None:
    rng = np.random.default_rng(5)
    dirs = random_directions(rng, 6, 105.0)
    dirs[0] = [0.0, 0.0, 1.0]  # on the optical axis
    pts = torch.tensor(dirs * rng.uniform(0.5, 3.0, (6, 1)), dtype=torch.float64, requires_grad=True)
    params = [torch.tensor(v, dtype=torch.float64, requires_grad=True) for v in (85.0, 127.0, 129.0, 0.03, -0.005)]

    def fn(points, f, cx, cy, k1, k2):
        return cameras.kannala_brandt_project(points, f, f, cx, cy, k1, k2)

    assert torch.autograd.gradcheck(fn, (pts, *params), eps=1e-6, atol=1e-5)
    # every parameter receives a non-zero gradient from an off-axis point
    out = fn(pts, *params)[1:].abs().sum()
    grads = torch.autograd.grad(out, [pts, *params])
    assert all(torch.isfinite(g).all() and g.abs().sum() > 0 for g in grads)


def test_batched_tensor_parameters_broadcast() -> None:
    pts = torch.randn(4, 16, 3, dtype=torch.float64) + torch.tensor([0.0, 0.0, 3.0], dtype=torch.float64)
    f = torch.tensor([[80.0], [90.0], [100.0], [110.0]], dtype=torch.float64)
    uv = cameras.kannala_brandt_project(pts, f, f, 128.0, 128.0, 0.01, 0.0)
    assert uv.shape == (4, 16, 2)
    single = cameras.kannala_brandt_project(pts[2].numpy(), 100.0, 100.0, 128.0, 128.0, 0.01, 0.0)
    assert np.abs(uv[2].numpy() - single).max() < 1e-9


# ------------------------------------------------------------------ validation and dicts


def test_non_monotonic_parameters_are_refused_with_their_names() -> None:
    with pytest.raises(CameraModelError, match=r"k1=-0\.2.*non-monotonic.*fov_deg=180"):
        from_dict({"model": "kannala_brandt", "f": 80, "cx": 128, "cy": 128, "k": [-0.2, 0.0], "fov_deg": 180})
    # the same lens is fine over a narrower field of view (derivative root at ~74.4 deg)
    from_dict({"model": "kannala_brandt", "f": 80, "cx": 128, "cy": 128, "k": [-0.2, 0.0], "fov_deg": 140})
    with pytest.raises(CameraModelError, match=r"k2=-0\.05"):
        from_dict({"model": "kannala_brandt", "f": 80, "cx": 128, "cy": 128, "k": [0.0, -0.05], "fov_deg": 200})


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ({"model": "fisheye", "f": 1, "cx": 0, "cy": 0}, "'model'"),
        ({"model": "pinhole", "fx": 1, "cy": 0, "cx": 0}, "missing camera field 'fy'"),
        ({"model": "pinhole", "f": -3, "cx": 0, "cy": 0}, "fx=-3"),
        ({"model": "pinhole", "f": 3, "cx": 0, "cy": 0, "k1": 0.1}, r"unknown camera field\(s\) \['k1'\]"),
        ({"model": "pinhole", "f": "a", "cx": 0, "cy": 0}, "'f'='a' must be a number"),
        ({"model": "kannala_brandt", "f": 3, "cx": 0, "cy": 0, "fov_deg": 250}, "fov_deg=250"),
        ({"model": "kannala_brandt", "f": 3, "cx": 0, "cy": 0, "k": [0, 0, 0, 0, 1]}, "at most 4"),
        ({"model": "pinhole", "f": 3, "cx": 0, "cy": 0, "fov_deg": 190}, "fov_deg=190"),
    ],
)
def test_bad_specs_name_the_field(spec: dict, message: str) -> None:
    with pytest.raises(CameraModelError, match=message):
        from_dict(spec)


def test_dict_round_trip() -> None:
    specs = [
        {"model": "pinhole", "fx": 300.0, "fy": 301.0, "cx": 127.5, "cy": 126.0, "width": 256, "height": 256},
        {"model": "kannala_brandt", "fx": 80.0, "fy": 81.0, "cx": 127.5, "cy": 127.0, "k": [0.01, -0.002, 0.0, 0.0],
         "width": 256, "height": 256, "fov_deg": 200.0},
        {"model": "equidistant", "fx": 77.0, "fy": 77.0, "cx": 127.5, "cy": 127.5, "fov_deg": 190.0},
    ]
    for spec in specs:
        model = from_dict(spec)
        again = from_dict(json.loads(json.dumps(model.to_dict())))
        assert again == model
        for key, value in spec.items():
            assert model.to_dict()[key] == pytest.approx(value)
    pin = from_dict(specs[0])
    assert pin.fov_deg == pytest.approx(2 * math.degrees(math.atan(math.hypot(128, 128.5) / 300.0)), abs=0.3)


def test_in_image_uses_pixel_areas() -> None:
    model = from_dict({"model": "pinhole", "f": 100.0, "cx": 49.5, "cy": 49.5, "width": 100, "height": 100})
    # u = -0.5 is the left edge of pixel 0 (inside); u = 99.5 is past the last pixel (outside)
    pts = np.array([[-50.0, 0.0, 100.0], [50.0, 0.0, 100.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]) / 100.0
    pts[:2, 0] = [(-0.5 - 49.5) / 100.0, (99.5 - 49.5) / 100.0]
    pts[:2, 2] = 1.0
    assert model.in_image(pts).tolist() == [True, False, False, True]


# ------------------------------------------------------------------ sampler


def test_fisheye_sampler_is_deterministic_and_in_range() -> None:
    sampler = FisheyeSampler()
    a = [sampler.sample(np.random.default_rng(7)).to_dict() for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(8)
    f0 = cameras.equidistant_focal(256, 190.0)
    draws = [sampler.sample(rng) for _ in range(300)]
    for m in draws:
        assert m.fx == m.fy and 0.9 * f0 <= m.fx <= 1.1 * f0
        assert abs(m.cx - 127.5) <= 0.03 * 256 + 1e-9 and abs(m.cy - 127.5) <= 0.03 * 256 + 1e-9
        assert -0.06 <= m.k[0] <= 0.06 and -0.01 <= m.k[1] <= 0.01 and m.k[2:] == (0.0, 0.0)
    k1 = np.array([m.k[0] for m in draws])
    assert k1.min() < -0.04 and k1.max() > 0.04  # the range is actually covered


def test_fisheye_sampler_batches_are_valid_lenses_of_the_same_distribution() -> None:
    # a k1 range where a third of the draws are not monotonic at 190 degrees: every batch lens must be one
    # KannalaBrandt accepts (no false accept), and the accepted ones follow the one-by-one sampler's
    # distribution (no false reject: the batch's k1 reaches as far down)
    sampler = FisheyeSampler(k1_range=(-0.2, 0.06), k2_range=(-0.01, 0.03))
    f, cx, cy, k1, k2 = sampler.sample_batch(np.random.default_rng(3), 2000)
    again = sampler.sample_batch(np.random.default_rng(3), 2000)
    assert all(np.array_equal(a, b) for a, b in zip((f, cx, cy, k1, k2), again, strict=True))
    for i in range(0, 2000, 7):
        cameras.KannalaBrandt(fx=f[i], fy=f[i], cx=cx[i], cy=cy[i], k=(k1[i], k2[i], 0.0, 0.0), width=256,
                              height=256, fov_deg=190.0)
    single = np.array([sampler.sample(np.random.default_rng([5, i])).k[:2] for i in range(2000)])
    for ours, theirs in ((k1, single[:, 0]), (k2, single[:, 1])):
        assert abs(ours.mean() - theirs.mean()) < 0.004 and abs(ours.min() - theirs.min()) < 0.01
    f0 = cameras.equidistant_focal(256, 190.0)
    assert (0.9 * f0 <= f).all() and (f <= 1.1 * f0).all() and (np.abs(cx - 127.5) <= 0.03 * 256).all()


def test_vectorised_monotonic_test_agrees_with_check_monotonic() -> None:
    k1, k2 = (a.ravel() for a in np.meshgrid(np.linspace(-0.4, 0.2, 41), np.linspace(-0.05, 0.08, 41)))
    theta_max = np.radians(95.0)
    fast = cameras.monotonic_k1k2(k1, k2, theta_max)
    slow = []
    for a, b in zip(k1, k2, strict=True):
        try:
            cameras.check_monotonic((a, b), theta_max)
            slow.append(True)
        except CameraModelError:
            slow.append(False)
    assert fast.tolist() == slow and 0 < fast.sum() < len(fast)


def test_fisheye_sampler_refuses_ranges_that_are_mostly_invalid() -> None:
    with pytest.raises(CameraModelError, match="k1_range"):
        FisheyeSampler(k1_range=(-0.5, -0.3))


# ------------------------------------------------------------------ calibration files


def test_kalibr_tum_vi_reads_the_file_values() -> None:
    cam0 = read_kalibr(TUM_VI, "cam0")
    assert (cam0.fx, cam0.fy, cam0.cx, cam0.cy) == (190.97847715128717, 190.9733070521226,
                                                    254.93170605935475, 256.8974428996504)
    assert cam0.k == (0.0034823894022493434, 0.0007150348452162257, -0.0020532361418706202,
                      0.00020293673591811182)
    assert (cam0.width, cam0.height) == (512, 512)
    assert 180.0 < cam0.fov_deg <= 220.0
    assert cam0.fov_deg == 219.99999978  # golden, bit for bit: the monotonic-range grid search must not drift
    cam1 = read_kalibr(TUM_VI, "cam1")
    assert cam1.fx == 190.44236969414825
    with pytest.raises(CalibrationError, match=r"no camera 'cam7'.*\['cam0', 'cam1'\]"):
        read_kalibr(TUM_VI, "cam7")


def test_opencv_fisheye_yaml_written_by_cv2_filestorage(tmp_path: Path) -> None:
    K = np.array([[285.7, 0.0, 419.2], [0.0, 286.1, 403.4], [0.0, 0.0, 1.0]])
    D = np.array([-0.0093, 0.0468, -0.0446, 0.0085])
    path = tmp_path / "calib.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("K", K)
    fs.write("D", D.reshape(1, 4))
    fs.write("image_width", 848)
    fs.write("image_height", 800)
    fs.release()
    model = read_opencv_fisheye(path)
    assert np.allclose(model.intrinsic_matrix(), K) and np.allclose(model.k, D)
    assert (model.width, model.height) == (848, 800)
    pts = random_directions(np.random.default_rng(9), 100, 80.0)
    ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(model.project(pts) - ref.reshape(-1, 2)).max() < 1e-9
    js = tmp_path / "calib.json"
    js.write_text(json.dumps({"K": K.tolist(), "D": D.tolist(), "image_size": [848, 800]}))
    assert load_calibration(js) == model


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ({"D": [0, 0, 0, 0], "image_size": [10, 10]}, "missing field 'K' or 'camera_matrix'"),
        ({"K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "image_size": [10, 10]}, "missing field 'D'"),
        ({"K": [[1, 0, 0], [0, 1, 0]], "D": [0, 0, 0, 0], "image_size": [10, 10]}, "'K' must hold 9"),
        ({"K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "D": [0, 0, 0, 0]}, "missing field 'image_width'"),
    ],
)
def test_calibration_errors_name_file_and_field(tmp_path: Path, content: dict, message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(CalibrationError, match=message) as info:
        load_calibration(path)
    assert str(path) in str(info.value)


def test_kalibr_missing_key_is_named(tmp_path: Path) -> None:
    text = TUM_VI.read_text().replace("  intrinsics: [190.97847715128717", "  intrinsicz: [190.97847715128717")
    path = tmp_path / "camchain.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=r"missing field 'intrinsics' in cam0"):
        read_kalibr(path, "cam0")
