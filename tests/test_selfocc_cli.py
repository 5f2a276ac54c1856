"""Estimator A's model files, CLI (train / evaluate / estimate) and evaluation report.

Oracles used:

* the SHA-256 of the npz is recomputed here with hashlib; the npz is opened here with
  ``allow_pickle=False`` (numeric arrays only);
* a saved-and-loaded model must give bit-identical estimates to the fitted one;
* the 3D joints of an estimate lie on the camera rays of its 2D joints (the lift places every
  joint on its ray), so projecting ``joints_3d_cam`` with the estimate's camera gives ``joints_2d``
  back; and the 3D pose of a projected held-out CMU pose is checked against that pose;
* the assumed camera's horizontal field of view, recomputed from fx and the image width, is 55 deg;
* the view azimuth of a rendered sample is checked against :func:`datagen.dataset.rigs.external_camera`
  (the rig that places the cameras), at random elevations and rolls.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from datagen.dataset.estimate_file import read_estimate
from datagen.dataset.rigs import external_camera
from pipeline.cli.main import main as pipeline_main
from pipeline.common.metrics import mpjpe, procrustes_align
from pipeline.selfocc.estimate import DEFAULT_HFOV_DEG, default_camera
from pipeline.selfocc.evaluation.evaluate import view_azimuth_deg, view_class_of_azimuth
from pipeline.selfocc.stage3d import data
from pipeline.selfocc.stage3d.estimator import SelfOcc3D, SelfOcc3DConfig
from pipeline.selfocc.stage3d.model_io import ModelFileError, load_stage3d, model_files, save_stage3d
from tests.data_sample import SELFOCC_TRAIN_CLIPS, selfocc_clips

TINY = ["--frames-per-clip", "10", "--components", "4", "--clips", *SELFOCC_TRAIN_CLIPS, "--seed", "0"]
CAMERA = {"model": "pinhole", "fx": 520.0, "fy": 520.0, "cx": 300.0, "cy": 250.0, "width": 640, "height": 480}


def run_cli(*argv: str) -> tuple[int, str, str]:
    """``python -m pipeline ARGV`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = pipeline_main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def clips() -> tuple[list[data.ClipFile], list[data.ClipFile]]:
    return selfocc_clips()


@pytest.fixture(scope="module")
def tiny(clips) -> SelfOcc3D:
    train = data.build_view_set(clips[0], frames_per_clip=10, seed=0)
    return SelfOcc3D(SelfOcc3DConfig(n_components=4)).fit(train)


@pytest.fixture(scope="module")
def heldout(clips) -> data.ViewSet:
    """Held-out poses seen by an off-centre 640 x 480 pinhole camera 4 m away."""
    return data.build_view_set(clips[1], frames_per_clip=1, seed=5, camera=CAMERA, distance=4.0)


@pytest.fixture(scope="module")
def cli_model(tmp_path_factory) -> tuple[Path, str]:
    """A tiny model trained by ``python -m pipeline train --estimator selfocc`` (and its stderr)."""
    out = tmp_path_factory.mktemp("selfocc_model")
    rc, _, err = run_cli("train", "--estimator", "selfocc", "--out", out, *TINY)
    assert rc == 0, err
    return out, err


@pytest.fixture()
def image_file(tmp_path) -> Path:
    p = tmp_path / "img.png"
    cv2.imwrite(str(p), np.full((480, 640, 3), 90, np.uint8))
    return p


def write_joints(path: Path, joints: np.ndarray, names: list[str], scores=None) -> Path:
    rows = [None if not np.all(np.isfinite(p)) else [float(v) for v in p] for p in joints]
    obj = {"joint_names": names, "joints_2d": rows}
    if scores is not None:
        obj["scores"] = [float(s) for s in scores]
    path.write_text(json.dumps(obj))
    return path


# --------------------------------------------------------------------------- model files


def test_save_load_round_trip_gives_identical_estimates(tiny, heldout, tmp_path) -> None:
    json_path = save_stage3d(tiny, tmp_path, training={"request": {"frames_per_clip": 10}})
    npz_path, js = model_files(tmp_path)
    assert json_path == js and npz_path.is_file()
    meta = json.loads(js.read_text())
    assert meta["npz_sha256"] == hashlib.sha256(npz_path.read_bytes()).hexdigest()
    with np.load(npz_path, allow_pickle=False) as z:
        assert all(z[k].dtype.kind in "biuf" for k in z.files)
        # the cascade's 32 twin GPs share the 16 views' training tables
        # (views, 14 fixed training clips x 10 frames, 14 joints x 3)
        assert z["tgp_table"].shape == (16, len(SELFOCC_TRAIN_CLIPS) * 10, 42) and z["tgp_index"].shape == (32, 4)
    loaded = load_stage3d(tmp_path)
    assert loaded.joint_names_ == tiny.joint_names_ and loaded.config == tiny.config
    for v in (0, 3, 9, 14):
        a, b = tiny.estimate(heldout.pixels[v, 0], heldout.camera), loaded.estimate(heldout.pixels[v, 0],
                                                                                  heldout.camera)
        assert a.view == b.view
        assert np.array_equal(a.joints_3d_cam, b.joints_3d_cam)
        assert np.array_equal(a.view_posterior, b.view_posterior)
        assert sorted(a.synthetic) == sorted(b.synthetic)
    # a full-covariance classifier round-trips too
    full = SelfOcc3D(SelfOcc3DConfig(n_components=2, covariance_type="full"))
    full.fit(data.build_view_set(selfocc_clips()[0][:3], frames_per_clip=8, seed=0))
    save_stage3d(full, tmp_path / "full")
    again = load_stage3d(tmp_path / "full")
    x = heldout.pixels[5, 1]
    assert np.array_equal(full.estimate(x, heldout.camera).joints_3d_cam,
                          again.estimate(x, heldout.camera).joints_3d_cam)


def _saved(tiny: SelfOcc3D, folder: Path) -> tuple[Path, Path]:
    save_stage3d(tiny, folder)
    return model_files(folder)


def test_truncated_or_corrupt_npz_raises_a_clear_error(tiny, tmp_path) -> None:
    npz, js = _saved(tiny, tmp_path)
    raw = npz.read_bytes()
    npz.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelFileError) as exc:
        load_stage3d(tmp_path)
    assert exc.value.field == "npz_sha256" and str(js) in str(exc.value) and "truncated" in str(exc.value)
    with pytest.raises(ModelFileError) as exc:  # without the hash check the zip reader itself fails
        load_stage3d(tmp_path, verify_hash=False)
    assert str(npz) in str(exc.value) and "truncated" in str(exc.value)
    npz.unlink()
    with pytest.raises(ModelFileError, match=r"stage3d\.npz"):
        load_stage3d(tmp_path)
    with pytest.raises(ModelFileError, match=r"stage3d\.json.*not found"):
        load_stage3d(tmp_path / "nothing")


def _rewrite(npz: Path, js: Path, drop: str | None = None, replace: dict | None = None) -> None:
    """Rewrite the npz (dropping/replacing arrays) and fix the JSON's hash, so only the content is wrong."""
    with np.load(npz, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != drop}
    arrays.update(replace or {})
    with open(npz, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    meta = json.loads(js.read_text())
    meta["npz_sha256"] = hashlib.sha256(npz.read_bytes()).hexdigest()
    js.write_text(json.dumps(meta))


def test_json_npz_mismatch_missing_array_and_version(tiny, tmp_path) -> None:
    npz, js = _saved(tiny, tmp_path / "a")
    meta = json.loads(js.read_text())
    meta["sizes"]["n_train_poses"] += 1
    js.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError) as exc:
        load_stage3d(tmp_path / "a")
    assert exc.value.field == "tgp_table" and str(npz) in str(exc.value) and "does not match" in str(exc.value)

    npz, js = _saved(tiny, tmp_path / "b")
    _rewrite(npz, js, drop="gmm_weights")
    with pytest.raises(ModelFileError) as exc:
        load_stage3d(tmp_path / "b")
    assert exc.value.field == "gmm_weights" and "missing" in str(exc.value)

    npz, js = _saved(tiny, tmp_path / "c")
    with np.load(npz, allow_pickle=False) as z:
        occ = z["limits_occupancy"].astype(np.float64)
    _rewrite(npz, js, replace={"limits_occupancy": occ})
    with pytest.raises(ModelFileError, match=r"limits_occupancy.*dtype"):
        load_stage3d(tmp_path / "c")

    npz, js = _saved(tiny, tmp_path / "d")
    meta = json.loads(js.read_text())
    meta["version"] = 99
    js.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError) as exc:
        load_stage3d(tmp_path / "d")
    assert exc.value.field == "version" and str(js) in str(exc.value)
    js.write_text("{not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        load_stage3d(tmp_path / "d")


# --------------------------------------------------------------------------- train


def test_cli_train_writes_a_loadable_model_and_skips_a_matching_one(cli_model) -> None:
    out, err = cli_model
    npz, js = model_files(out)
    meta = json.loads(js.read_text())
    assert meta["config"]["n_components"] == 4
    assert meta["training"]["request"]["frames_per_clip"] == 10
    assert not set(meta["training"]["request"]["clips"]) & set(data.HELD_OUT_CLIPS)
    assert meta["training"]["n_poses"] == 10 * len(meta["training"]["request"]["clips"])
    assert "fitted" in err and "wrote" in err
    mtime = npz.stat().st_mtime_ns
    rc, _, err2 = run_cli("train", "--estimator", "selfocc", "--out", out, *TINY)
    assert rc == 0 and "skipped" in err2 and npz.stat().st_mtime_ns == mtime
    rc, _, err3 = run_cli("train", "--estimator", "selfocc", "--out", out, *TINY[:-2], "--seed", "3")
    assert rc == 0 and "skipped" not in err3
    assert json.loads(js.read_text())["training"]["request"]["seed"] == 3
    rc, _, err4 = run_cli("train", "--estimator", "selfocc", "--out", out, *TINY, "--force")  # back to seed 0
    assert rc == 0 and "skipped" not in err4
    rc, _, err5 = run_cli("train", "--estimator", "selfocc", "--out", out, *TINY, "--detector-data", out / "none")
    assert rc == 2 and "--detector-data" in err5 and "Traceback" not in err5


# --------------------------------------------------------------------------- estimate


def test_cli_estimate_from_joints_2d_of_held_out_poses(cli_model, heldout, image_file, tmp_path) -> None:
    model_dir, _ = cli_model
    cam_file = tmp_path / "cam.json"
    cam_file.write_text(json.dumps(CAMERA))
    errs = []
    for v in (1, 6, 11):
        j = write_joints(tmp_path / f"j{v}.json", heldout.pixels[v, 0], heldout.joint_names)
        est_path = tmp_path / f"est{v}.json"
        rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--checkpoint", model_dir, "--image", image_file,
                             "--joints-2d", j, "--camera", cam_file, "--out", est_path, "--device", "cpu")
        assert rc == 0, err
        est = read_estimate(est_path)
        assert est["estimator"] == "selfocc" and est["joint_names"] == heldout.joint_names
        assert est["camera_assumed"] is False and est["low_confidence"] is False and est["reason"] == ""
        assert est["front_end"] == "joints-2d-file" and len(est["occluded"]) == 15 and est["scores"] == [1.0] * 15
        assert 0 <= est["view"]["class"] < 16 and est["view"]["azimuth_deg"] == 22.5 * est["view"]["class"]
        assert est["camera"]["fx"] == CAMERA["fx"] and est["camera"]["cx"] == CAMERA["cx"]
        j3 = np.asarray(est["joints_3d_cam"])
        # the 3D joints lie on the rays of the 2D joints
        K = np.array([[CAMERA["fx"], 0, CAMERA["cx"]], [0, CAMERA["fy"], CAMERA["cy"]], [0, 0, 1]])
        proj = (j3 / j3[:, 2:]) @ K.T
        assert np.abs(proj[:, :2] - heldout.pixels[v, 0]).max() < 1e-6
        gt = heldout.joints_cam[v, 0]
        errs.append(mpjpe(procrustes_align(j3, gt), gt))
    # measured with the tiny model (140 poses, 4 mixtures, classifier noise 5 px): 0.026, 0.044, 0.024 m aligned
    assert max(errs) < 0.07 and np.mean(errs) < 0.055, errs


def test_cli_estimate_with_the_assumed_camera(cli_model, clips, image_file, tmp_path) -> None:
    model_dir, _ = cli_model
    cam = default_camera(640, 480)
    assert math.isclose(2 * math.degrees(math.atan(320.0 / cam["fx"])), DEFAULT_HFOV_DEG, abs_tol=1e-9)
    assert (cam["cx"], cam["cy"]) == (319.5, 239.5)
    vs = data.build_view_set(clips[1][:1], frames_per_clip=1, seed=2, camera=cam, distance=4.0)
    j = write_joints(tmp_path / "j.json", vs.pixels[2, 0], vs.joint_names)
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--checkpoint", model_dir, "--image", image_file,
                         "--joints-2d", j, "--out", tmp_path / "e.json")
    assert rc == 0, err
    est = read_estimate(tmp_path / "e.json")
    assert est["camera_assumed"] is True and math.isclose(est["camera"]["fx"], cam["fx"])
    assert (est["camera"]["width"], est["camera"]["height"]) == (640, 480)
    gt = vs.joints_cam[2, 0]
    assert mpjpe(procrustes_align(np.asarray(est["joints_3d_cam"]), gt), gt) < 0.08


def test_cli_estimate_missing_joints_tiny_person_and_degenerate_input(cli_model, heldout, image_file,
                                                                      tmp_path) -> None:
    model_dir, _ = cli_model
    names = heldout.joint_names
    base = heldout.pixels[4, 0].copy()
    common = ["estimate", "--estimator", "selfocc", "--checkpoint", model_dir, "--image", image_file]

    def run(joints, scores=None, name="x"):
        j = write_joints(tmp_path / f"{name}.json", joints, names, scores)
        out = tmp_path / f"{name}.est.json"
        rc, _, err = run_cli(*common, "--joints-2d", j, "--out", out)
        assert "Traceback" not in err
        return rc, err, out

    missing = base.copy()
    missing[names.index("l_wrist")] = np.nan
    rc, err, out = run(missing, name="missing")
    assert rc == 2 and err.startswith("error: ") and "l_wrist" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()

    scores = np.ones(15)
    scores[names.index("r_knee")] = 0.0
    rc, err, out = run(base, scores, name="unseen")
    assert rc == 0, err
    est = read_estimate(out)
    assert est["low_confidence"] is True and "r_knee" in est["reason"] and est["scores"][names.index("r_knee")] == 0

    tiny_person = (base - base[0]) * 0.05 + base[0]
    rc, err, out = run(tiny_person, name="tiny")
    assert rc == 0, err
    est = read_estimate(out)
    assert est["low_confidence"] is True and "px" in est["reason"]

    rc, err, _ = run(np.tile(base[:1], (15, 1)), name="point")
    assert rc == 2 and "one point" in err
    line = np.stack([np.linspace(100, 300, 15), np.full(15, 200.0)], axis=1)
    for k, weird in enumerate((line, base * 1e6, base + 1e7, -base)):
        rc, err, out = run(weird, name=f"weird{k}")
        assert rc in (0, 2), err
        if rc == 0:
            assert np.all(np.isfinite(read_estimate(out)["joints_3d_cam"]))
        else:
            assert err.startswith("error: ") and len(err.strip().splitlines()) == 1


def test_cli_estimate_bad_model_file_and_bad_inputs(cli_model, heldout, image_file, tmp_path) -> None:
    model_dir, _ = cli_model
    bad = tmp_path / "bad"
    shutil.copytree(model_dir, bad)
    npz = bad / "stage3d.npz"
    npz.write_bytes(npz.read_bytes()[:1000])
    j = write_joints(tmp_path / "j.json", heldout.pixels[0, 0], heldout.joint_names)
    common = ["estimate", "--estimator", "selfocc", "--image", image_file, "--joints-2d", j,
              "--out", tmp_path / "e.json"]
    rc, _, err = run_cli(*common, "--checkpoint", bad)
    assert rc == 2 and "stage3d" in err and str(bad) in err and "Traceback" not in err
    rc, _, err = run_cli(*common, "--checkpoint", tmp_path / "nowhere")
    assert rc == 2 and "stage3d.json" in err and "not found" in err
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--checkpoint", model_dir, "--image",
                         tmp_path / "none.png", "--joints-2d", j, "--out", tmp_path / "e.json")
    assert rc == 2 and "none.png" in err
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--checkpoint", model_dir, "--image", junk,
                         "--joints-2d", j, "--out", tmp_path / "e.json")
    assert rc == 2 and "junk.png" in err and "Traceback" not in err
    fisheye = tmp_path / "fish.json"
    fisheye.write_text(json.dumps({"model": "equidistant", "fx": 200.0, "fy": 200.0, "cx": 319.5, "cy": 239.5}))
    rc, _, err = run_cli(*common, "--checkpoint", model_dir, "--camera", fisheye)
    assert rc == 2 and "pinhole" in err
    assert not (tmp_path / "e.json").exists()


def test_estimate_ablation_without_synthetic_views(tiny, heldout) -> None:
    x = heldout.pixels[7, 0]
    full = tiny.estimate(x, heldout.camera)
    alone = tiny.estimate(x, heldout.camera, synthetic_views=False)
    assert full.synthetic and full.lift.views_used
    assert alone.synthetic == {} and alone.lift.views_used == [] and alone.seconds["cascade"] == 0.0
    K = heldout.camera.intrinsic_matrix()
    for e in (full, alone):
        p = (e.joints_3d_cam / e.joints_3d_cam[:, 2:]) @ K.T
        assert np.abs(p[:, :2] - x).max() < 1e-6
    # without views the bone lengths are the 3D model's (mean training lengths), raised only where a
    # bone's 2D length at the chosen depth is longer; the joints are placed with those lengths
    b = tiny.bones_
    lengths = np.linalg.norm(alone.joints_3d_cam[b[:, 1]] - alone.joints_3d_cam[b[:, 0]], axis=1)
    used = alone.lift.lengths_m
    assert np.all(used >= tiny.model_lengths_ * (1 - 1e-9))
    assert np.isclose(used, tiny.model_lengths_, rtol=1e-9).sum() >= 5
    ok = alone.lift.length_shortfall <= 1e-9
    assert ok.sum() >= 5 and np.allclose(lengths[ok], used[ok], rtol=1e-6)


# --------------------------------------------------------------------------- evaluation


def test_view_azimuth_matches_the_camera_rig() -> None:
    rng = np.random.default_rng(0)
    names, _ = data.joint_names_and_parents()
    pose = data.load_clip_joints(selfocc_clips()[0][0])[10]
    facing = np.array([0.3, -1.0, 0.0])
    pose_facing = pose.copy()
    # turn the pose so that its hips face `facing`
    from datagen.dataset.rigs import body_facing

    f0 = body_facing(pose[names.index("l_hip")], pose[names.index("r_hip")])
    turn = math.atan2(facing[1], facing[0]) - math.atan2(f0[1], f0[0])
    pose_facing = (pose - pose[0]) @ data.rotation_z(turn).T + pose[0]
    for _ in range(20):
        az = rng.uniform(0, 2 * np.pi)
        T = external_camera(pose_facing[0], facing, az, math.radians(rng.uniform(-5, 25)), rng.uniform(2.5, 4.5),
                            roll=math.radians(rng.uniform(-5, 5)))
        got = view_azimuth_deg(pose_facing, T, names)
        assert abs((got - math.degrees(az) + 180) % 360 - 180) < 1e-6
        assert view_class_of_azimuth(got) == round(math.degrees(az) / 22.5) % 16


def test_cli_evaluate_writes_the_report(cli_model, tmp_path) -> None:
    from tests.fixtures_dataset import make_synthetic_dataset

    model_dir, _ = cli_model
    ds = make_synthetic_dataset(tmp_path / "ds", n=4, seed=0)  # samples 0 and 3 are external pinhole
    rep = tmp_path / "report"
    rc, out, err = run_cli("evaluate", "--estimator", "selfocc", "--checkpoint", model_dir, "--test-frames-per-clip",
                           "1", "--views", "0", "8", "--data", ds, "--front-ends", "--report", rep, "--no-progress")
    assert rc == 0, err
    rows = {r.split(",")[0]: r for r in (rep / "results.csv").read_text().splitlines()[1:]}
    assert set(rows) == {"mocap_gt2d", "mocap_gt2d_noise", "mocap_gt2d_noviews", "mocap_gt2d_noise_noviews",
                         "render_gt2d", "render_gt2d_level"}
    import csv

    table = {r["setting"]: r for r in csv.DictReader(io.StringIO((rep / "results.csv").read_text()))}
    assert int(table["mocap_gt2d"]["n"]) == 8 and int(table["render_gt2d"]["n"]) == 2
    # the render rows recomputed here from the dataset's labels: intrinsics only (level), and with the pose
    from pipeline.common.dataset import PoseDataset

    model = load_stage3d(model_dir)
    pd = PoseDataset(ds, joint_set="humaneva15", load_images=False)
    errs: dict[str, list[float]] = {"render_gt2d": [], "render_gt2d_level": []}
    for i in range(len(pd)):
        s = pd[i]
        if s["camera_model"] != "pinhole":
            continue
        fx, fy, cx, cy = (float(v) for v in s["intrinsics"][:4])
        cam = {"model": "pinhole", "fx": fx, "fy": fy, "cx": cx, "cy": cy}
        pose = {**cam, "world_to_camera": pd.label(i)["camera"]["world_to_camera"]}
        for name, c in (("render_gt2d_level", cam), ("render_gt2d", pose)):
            e = model.estimate(s["joints_2d"].numpy().astype(np.float64), c)
            errs[name].append(np.linalg.norm(e.joints_3d_cam - s["joints_3d_cam"].numpy(), axis=1).mean() * 1000)
    for name, e in errs.items():
        assert math.isclose(float(table[name]["mpjpe_mm"]), float(np.mean(e)), abs_tol=0.05), name
    assert float(table["mocap_gt2d"]["aligned_mm"]) <= float(table["mocap_gt2d"]["mpjpe_mm"])
    text = (rep / "report.md").read_text()
    assert "75.1" in text and "held-out" in text and "| render_gt2d |" in text and "Per true view class" in text
    img = cv2.imread(str(rep / "per_joint.png"))
    assert img is not None and img.shape[0] > 300 and img.std() > 10
    assert (rep / "per_view.csv").read_text().count("\n") >= 3
    assert "mocap_gt2d" in out


# --------------------------------------------------------------------------- end to end on an image


def _label_and_image(tmp_path: Path) -> tuple[Path, dict, np.ndarray, np.ndarray]:
    from pipeline.common.dataset import PoseDataset
    from tests.fixtures_dataset import make_synthetic_dataset

    ds = make_synthetic_dataset(tmp_path / "ds", n=1, seed=2)  # sample 0: external pinhole
    pd = PoseDataset(ds, joint_set="humaneva15", load_images=False)
    label = pd.label(0)
    assert label["camera"]["model"] == "pinhole"
    s = pd[0]
    return ds / label["image"], label, s["joints_2d"].numpy().astype(np.float64), s["joints_3d_cam"].numpy()


def test_estimate_on_a_rendered_image_with_label_joints(cli_model, tmp_path) -> None:
    model_dir, _ = cli_model
    image, label, j2, j3 = _label_and_image(tmp_path)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(label["camera"]))
    j = write_joints(tmp_path / "j.json", j2, data.joint_names_and_parents()[0])
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--checkpoint", model_dir, "--image", image,
                         "--camera", cam, "--joints-2d", j, "--out", tmp_path / "e.json")
    assert rc == 0, err
    est = read_estimate(tmp_path / "e.json")
    assert est["camera"]["world_to_camera"] == label["camera"]["world_to_camera"]
    p = np.asarray(est["joints_3d_cam"])
    assert mpjpe(procrustes_align(p, j3), j3) < 0.12


def test_estimate_on_a_rendered_image_with_the_part_detector(cli_model, tmp_path) -> None:
    """The shipped part detector when there is one, else one trained here for 1 step by ``train --detector-data``."""
    from pipeline.common.models import default_checkpoint

    try:
        from pipeline.selfocc.front_end import detect, part_detector  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"the part-detector front end is not importable: {exc}")
    model_dir, _ = cli_model
    image, label, j2, _ = _label_and_image(tmp_path)
    both = tmp_path / "model"
    shutil.copytree(model_dir, both)
    shipped = default_checkpoint("selfocc")
    needed = [shipped / "part_detector.pt", shipped / "part_detector.json", shipped / "pictorial.npz"]
    trained_here = not all(p.is_file() for p in needed)
    if trained_here:
        rc, _, err = run_cli("train", "--estimator", "selfocc", "--out", both, *TINY, "--detector-data",
                             image.parent.parent, "--detector-steps", "1", "--detector-batch-size", "2",
                             "--no-progress")
        assert rc == 0, err
        assert all((both / p.name).is_file() for p in needed)
    else:
        for p in needed:
            os.symlink(p, both / p.name)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(label["camera"]))
    lo, hi = j2.min(axis=0) - 15, j2.max(axis=0) + 15
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--checkpoint", both, "--image", image, "--camera", cam,
                         "--front-end", "parts+selfocc", "--box", *map(str, [*lo, *hi]), "--out", tmp_path / "e.json")
    assert rc == 0, err
    est = read_estimate(tmp_path / "e.json")
    assert est["front_end"] == "parts+selfocc" and len(est["occluded"]) == 15 and len(est["box"]) == 4
    assert est["camera_assumed"] is False and est["seconds"]["front_end"] > 0
    d2 = np.asarray(est["joints_2d"])
    assert np.all(np.isfinite(d2)) and len(est["scores"]) == 15
    # the detections lie in the box's crop (the part detector's crop is the box, squared and padded)
    side = float(max(hi - lo))
    assert np.all(d2 > lo - side) and np.all(d2 < hi + side)
    K = np.array([[label["camera"]["fx"], 0, label["camera"]["cx"]], [0, label["camera"]["fy"], label["camera"]["cy"]],
                  [0, 0, 1]])
    p3 = np.asarray(est["joints_3d_cam"])
    assert np.abs(((p3 / p3[:, 2:]) @ K.T)[:, :2] - d2).max() < 1e-6
    if trained_here:  # a 1-step detector has no confident part anywhere: the estimate must say so
        assert est["low_confidence"] is True and est["reason"]
