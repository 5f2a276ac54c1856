"""The README's demo runs on the shared data and writes what it says it writes."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from datagen.core import cameras
from datagen.core.geometry import transform_points
from demo import cli as demo
from demo.geometry import TILE


def test_demo_writes_sheet_and_consistent_projections(tmp_path: Path, capsys) -> None:
    assert demo.main(["--out", str(tmp_path), "--frames", "3", "--no-render"]) == 0
    printed = capsys.readouterr().out
    assert "contact_sheet.png" in printed and "xr_egopose16" in printed
    sheet = cv2.imread(str(tmp_path / "contact_sheet.png"))
    assert sheet.shape == (2 * TILE, 3 * TILE, 3)
    assert sheet.std() > 5  # something was drawn
    data = json.loads((tmp_path / "projections.json").read_text())
    assert len(data["samples"]) == 3
    for sample in data["samples"]:
        world = np.array(sample["joints_3d_world"])
        for view in ("external", "egocentric"):
            cam = sample[view]["camera"]
            model = cameras.from_dict(cam)
            uv = model.project(transform_points(np.array(cam["world_to_camera"]), world))
            assert np.abs(uv - np.array(sample[view]["joints_2d"])).max() < 1e-3
        assert sample["egocentric"]["camera"]["model"] == "kannala_brandt"


def _untrained_fisheye_checkpoint(path: Path) -> Path:
    """A real estimator-B checkpoint (ResNet-18, small lifting MLP) with untrained weights: it runs, it does not
    estimate well; enough to drive the demo end to end."""
    torch = pytest.importorskip("torch")
    from pipeline.fisheye.checkpoint import TrainConfig, save_checkpoint
    from pipeline.fisheye.model import FisheyeConfig, FisheyePoseNet

    torch.manual_seed(0)
    config = FisheyeConfig(backbone=18, hidden=64)
    return save_checkpoint(path, FisheyePoseNet(config), TrainConfig(kind="full", model=config))


@pytest.mark.bpy
def test_demo_full_path(tmp_path: Path, capsys) -> None:
    """Render, estimate (B with a throwaway checkpoint; A when its CLI and model exist, else a loud skip),
    the .blend with every estimate, the estimates sheet and the summary."""
    bpy = pytest.importorskip("bpy")
    from datagen.core.geometry import invert_rigid
    from datagen.dataset.contact_sheet import caption_height
    from datagen.dataset.estimate_file import read_estimate
    from datagen.mocap import load_target
    from pipeline.common.models import default_checkpoint

    out = tmp_path / "demo"
    fisheye = _untrained_fisheye_checkpoint(tmp_path / "fe.pt")
    selfocc = default_checkpoint("selfocc")
    selfocc = selfocc if selfocc.exists() else tmp_path / "no_selfocc_model"
    assert demo.main(["--out", str(out), "--frames", "2", "--num", "1", "--size", "64",
                      "--fisheye-checkpoint", str(fisheye), "--selfocc-checkpoint", str(selfocc)]) == 0
    captured = capsys.readouterr()
    assert captured.out.count("consistent") == 2
    for preset in ("external_pinhole", "egocentric_fisheye"):
        assert (out / preset / "labels" / "00000000.json").exists()
        assert cv2.imread(str(out / f"{preset}_sheet.png")) is not None
    summary = json.loads((out / "demo_summary.json").read_text())
    for key in ("blend", "estimates_sheet", "summary", "sheet"):
        assert key in summary["outputs"] and summary["outputs"][key] in captured.out
    a_ran = any(e["estimator"] == "selfocc" for e in summary["estimates"])
    if not a_ran:  # no estimator A here: a loud warning, the rest still runs
        assert "WARNING: estimator A selfocc" in captured.err
    b = [e for e in summary["estimates"] if e["estimator"] == "fisheye"]
    assert len(b) == 1 and b[0]["preset"] == "egocentric_fisheye" and "MPJPE B fisheye" in captured.out

    # MPJPE, recomputed from the files: label joints mapped to the estimate's joint set
    for e in summary["estimates"]:
        if e["sample_id"] is None:
            continue
        est = read_estimate(e["estimate"])
        label = json.loads((out / e["preset"] / "labels" / f"{e['sample_id']}.json").read_text())
        names, gt = load_target("xr_egopose16" if e["estimator"] == "fisheye" else "humaneva15").apply(
            np.asarray(label["joints_3d_cam"]), label["joint_names"])
        gt = gt[[names.index(n) for n in est["joint_names"]]]
        want = 1000 * np.linalg.norm(np.asarray(est["joints_3d_cam"]) - gt, axis=1).mean()
        # the estimate file holds the joints the demo scored (JSON round trip, float32 network output):
        # equal to 1 micrometre, far below any real error and above the data's rounding
        assert e["mpjpe_mm"] == pytest.approx(want, abs=1e-3)
        assert e["world_to_camera"] == label["camera"]["world_to_camera"]

    # the .blend: the clip's body with its action, one armature per estimate at the estimate's joints
    bpy.ops.wm.open_mainfile(filepath=str(out / "demo.blend"))
    animated = [o for o in bpy.data.objects if o.type == "ARMATURE" and o.animation_data and o.animation_data.action
                and "posesynth_sequence" not in o]
    assert len(animated) == 1 and animated[0].get("posesynth_motion", "").endswith("02_01.bvh")
    # the video step: a 4-frame rendered sequence, its mp4, B's sequence file animated in its own scene
    assert cv2.VideoCapture(summary["outputs"]["video"]).get(cv2.CAP_PROP_FRAME_COUNT) == 4
    seq_arms = [o for o in bpy.data.scenes["PoseSynth video"].objects
                if o.type == "ARMATURE" and "posesynth_sequence" in o]
    assert len(seq_arms) == 1 and seq_arms[0].animation_data.action is not None
    assert summary["outputs"]["video_sequence"].endswith("clip.sequence.json")
    for e in summary["estimates"]:
        est = read_estimate(e["estimate"])
        arm = bpy.data.objects[e["armature"]]
        assert arm.type == "ARMATURE" and arm.parent.type == "CAMERA"
        mw = np.array(arm.matrix_world)
        joints = np.array([mw[:3, :3] @ np.array(arm.data.bones[n].tail_local) + mw[:3, 3]
                           for n in est["joint_names"]])
        want = transform_points(invert_rigid(np.asarray(e["world_to_camera"])), np.asarray(est["joints_3d_cam"]))
        assert float(np.abs(joints - want).max()) < 1e-3
        if e["body"] is not None:
            assert bpy.data.objects[e["body"]].get("posesynth_estimate_armature") == arm.name

    # the estimates sheet: a row per (estimator, image kind), one tile per estimate
    rows = [1] * (2 if a_ran else 0) + [1]  # A on the pinhole render, A on the photo; B on the fisheye render
    assert sorted(summary["sheet_rows"]) == rows
    sheet = cv2.imread(str(out / "estimates_sheet.png"))
    cell_h = TILE + caption_height(TILE) + 14
    assert sheet.shape == (len(rows) * cell_h, TILE, 3)


def test_demo_reports_a_missing_clip(tmp_path: Path, capsys) -> None:
    assert demo.main(["--clip", str(tmp_path / "nope.bvh"), "--out", str(tmp_path)]) == 2
    assert "nope.bvh" in capsys.readouterr().err


def test_demo_estimates_go_on_past_one_images_failure(tmp_path: Path) -> None:
    """An image the estimator fails on, after it has run on another, skips that image only; a failure on the
    first image (the estimator may not work at all) skips the rest, with the count in the warning."""
    import sys

    from demo.estimates import run_estimates
    from tests.fixtures_dataset import make_synthetic_dataset

    out = tmp_path / "demo"
    root = make_synthetic_dataset(out / "egocentric_fisheye", n=3, width=64, height=64)
    labels = sorted((root / "labels").glob("*.json"))
    images = [root / json.loads(p.read_text())["image"] for p in labels]
    checkpoints = {"fisheye": _untrained_fisheye_checkpoint(tmp_path / "fe.pt"), "selfocc": tmp_path / "no_model"}
    images[1].write_bytes(b"not an image")
    warnings: list[str] = []
    records = run_estimates(out, sys.executable, checkpoints, None, warnings)
    assert [r.sample_id for r in records] == [labels[0].stem, labels[2].stem]
    assert any(str(images[1].name) in w and "going on with the next image" in w for w in warnings), warnings
    images[0].write_bytes(b"not an image either")
    warnings = []
    assert run_estimates(out, sys.executable, checkpoints, None, warnings) == []
    assert any("skipping its other 2 image(s)" in w for w in warnings), warnings
