"""Videos both ways: ``python -m pipeline estimate`` on folders, globs and videos, sequence files, smoothing,
resuming, bad input, and the import of a sequence as an animated armature (bpy wheels and the Blender 3.4 binary).

Oracles:

* the clips are consecutive CMU frames "rendered" as capsules (tests/video_clips.py) and written with
  cv2.VideoWriter; their exact labels give the jitter that smoothing must lower;
* a frame of a video estimated in a batch equals the same decoded frame estimated alone (batching and
  decoding change nothing);
* the animated armature's bone tails at scene frame ``frame_start + k``, as Blender evaluates them,
  equal the sequence file's joints of frame k (1 mm; measured: under 0.001 mm, float32);
* a run killed part-way and started again estimates only the frames that were not done and gives the
  same file as one uninterrupted run.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from datagen import mocap
from datagen.dataset import sequence_file as sf
from datagen.dataset.estimate_file import read_estimate
from pipeline.cli.main import main as pipeline_main
from pipeline.common import video
from pipeline.common.temporal import jitter, savgol_runs
from tests.video_clips import make_clip, photo_clip, write_video

JOINT_TOL_M = 1e-3


def run_cli(*argv: Any) -> tuple[int, str, str]:
    """``python -m pipeline ARGV`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = pipeline_main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("video")


@pytest.fixture(scope="module")
def ego(work: Path) -> Any:
    """24 frames of a head-mounted fisheye (paper-B lens), 128 px, mp4."""
    return make_clip(work / "ego.mp4", n=24, size=128, rig="egocentric")


@pytest.fixture(scope="module")
def ego_seq(work: Path, ego: Any) -> Path:
    out = work / "ego.sequence.json"
    rc, _, err = run_cli("estimate", "--estimator", "fisheye", "--image", ego.path, "--out", out, "--no-progress",
                         "--batch-size", "5")
    assert rc == 0, err
    return out


@pytest.fixture(scope="module")
def photo_seq(work: Path) -> Path:
    """Estimator A with MediaPipe on 12 frames panning over a real photo (MediaPipe does not see capsules)."""
    path = work / "photo.mp4"
    photo_clip(path, n=12)
    out = work / "photo.sequence.json"
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--image", path, "--out", out, "--no-progress",
                         "--smooth-window", "5")
    assert rc == 0, err
    return out


# --------------------------------------------------------------------------- estimator B on a video


def test_fisheye_video_gives_a_sequence_file(ego: Any, ego_seq: Path) -> None:
    from pipeline.common.models import default_checkpoint
    from pipeline.fisheye.checkpoint import load_model
    from pipeline.fisheye.estimate import confidence_threshold, estimate_image, median_lens

    seq = sf.read_sequence(ego_seq)
    assert seq["estimator"] == "fisheye" and seq["frame_count"] == 24 and seq["fps"] == pytest.approx(30.0)
    assert (seq["width"], seq["height"]) == (128, 128) and seq["source"] == str(ego.path.resolve())
    assert seq["joint_names"] == list(mocap.load_target("xr_egopose16").joint_names)
    assert [f["frame"] for f in seq["frames"]] == list(range(24))
    assert all(f["status"] in sf.WITH_ESTIMATE for f in seq["frames"])
    lens = median_lens([f["predicted_camera"] for f in seq["frames"] if f["status"] == "ok"]
                       or [f["predicted_camera"] for f in seq["frames"]])
    assert seq["camera"]["model"] == "kannala_brandt" and seq["camera"]["k"] == pytest.approx(lens["k"])
    assert [seq["camera"][k] for k in ("fx", "cx", "cy")] == pytest.approx([lens[k] for k in ("fx", "cx", "cy")])
    assert not video.partial_path(ego_seq).exists()
    # batched and decoded == one frame alone
    model, data = load_model(default_checkpoint("fisheye"), kind="full")
    cap = cv2.VideoCapture(str(ego.path))
    for k in range(8):
        ok, bgr = cap.read()
        assert ok
        if k in (0, 7):
            alone = estimate_image(model, bgr[..., ::-1].copy(), confidence_threshold=confidence_threshold(data.meta))
            f = seq["frames"][k]
            np.testing.assert_allclose(f["joints_3d_cam"], alone["joints_3d_cam"], atol=1e-5)
            np.testing.assert_allclose(f["joints_2d"], alone["joints_2d"], atol=1e-3)
    cap.release()


def test_fisheye_one_lens_and_image_sequence_pattern(work: Path, ego: Any) -> None:
    frames = work / "ego_frames"
    frames.mkdir()
    for k, rgb in enumerate(ego.frames[:6]):
        cv2.imwrite(str(frames / f"f{k + 10:04d}.png"), rgb[..., ::-1])
    out = work / "pattern.sequence.json"
    rc, _, err = run_cli("estimate", "--estimator", "fisheye", "--image", frames / "f%04d.png", "--out", out,
                         "--one-lens", "--fps", "12", "--no-progress")
    assert rc == 0, err
    seq = sf.read_sequence(out)
    assert seq["frame_count"] == 6 and seq["fps"] == 12.0 and "median" in seq["camera_source"]
    assert all(f["camera"] == seq["camera"] for f in seq["frames"])  # one lens for the clip
    assert seq["frames"][2]["image"] == str(frames / "f0012.png")
    assert seq["frames"][3]["time_s"] == pytest.approx(0.25)


def test_folder_and_glob_give_one_estimate_file_per_image(work: Path, ego: Any) -> None:
    folder = work / "mixed"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), ego.frames[0][..., ::-1])
    cv2.imwrite(str(folder / "b.jpg"), cv2.resize(ego.frames[1], (96, 64))[..., ::-1])  # another size
    (folder / "c.png").write_bytes(b"not a png")
    (folder / "notes.txt").write_text("ignored")
    out = work / "mixed_out"
    rc, stdout, err = run_cli("estimate", "--estimator", "fisheye", "--image", folder, "--out", out, "--no-progress")
    assert rc == 2 and "c.png: not a readable image" in err and "wrote 2 estimate files" in stdout
    est = read_estimate(out / "b.estimate.json")
    assert (est["camera"]["width"], est["camera"]["height"]) == (96, 64)
    mtime = (out / "a.estimate.json").stat().st_mtime_ns
    rc, stdout, _ = run_cli("estimate", "--estimator", "fisheye", "--image", f"{folder}/*.png", "--out", out,
                            "--no-progress")
    assert rc == 2 and "1 already there" in stdout and (out / "a.estimate.json").stat().st_mtime_ns == mtime


# --------------------------------------------------------------------------- estimator A on a video


def test_selfocc_mediapipe_video_and_smoothing(photo_seq: Path) -> None:
    seq = sf.read_sequence(photo_seq)
    assert seq["estimator"] == "selfocc" and seq["front_end"] == "mediapipe" and seq["frame_count"] == 12
    assert seq["smoothing"] == {"method": "savgol", "window": 5, "polyorder": 2}
    assert "assumed" in seq["camera_source"] and seq["camera"]["model"] == "pinhole"
    ok = [f for f in seq["frames"] if f["status"] == "ok"]
    assert len(ok) >= 10
    for f in ok:
        assert np.asarray(f["joints_3d_cam_smoothed"]).shape == (15, 3)
        assert np.asarray(f["joints_2d_smoothed"]).shape == (15, 2)
    raw = np.array([f["joints_2d"] for f in ok])
    smooth = np.array([f["joints_2d_smoothed"] for f in ok])
    assert not np.allclose(raw, smooth) and jitter(smooth) < jitter(raw)


def test_selfocc_parts_front_end_in_one_process(work: Path) -> None:
    clip = make_clip(work / "ext.avi", n=10, size=128, rig="external")
    out = work / "ext.sequence.json"
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--front-end", "parts", "--image", clip.path,
                         "--out", out, "--workers", "1", "--no-progress")
    assert rc == 0, err
    seq = sf.read_sequence(out)
    assert seq["front_end"] == "parts" and seq["frame_count"] == 10
    assert all(f["status"] in sf.WITH_ESTIMATE for f in seq["frames"])


def test_a_clip_without_a_person(work: Path) -> None:
    """Frames with nobody in them (an empty room): every frame is flagged, no sequence is written, frames kept."""
    xx = np.arange(128)[None, :, None]
    frames = [np.broadcast_to(np.clip(60 + 40 * np.sin((xx + 3 * k) / 9.0), 0, 255), (128, 128, 3)).astype(np.uint8)
              for k in range(4)]
    path = write_video(work / "nobody.mp4", frames)
    out = work / "nobody.sequence.json"
    rc, _, err = run_cli("estimate", "--estimator", "selfocc", "--image", path, "--out", out, "--workers", "1",
                         "--no-progress")
    assert rc == 2 and "no frame gave an estimate" in err and "no person found" in err and not out.exists()
    lines = video.partial_path(out).read_text().splitlines()
    assert len(lines) == 5 and json.loads(lines[3])["status"] == "no_person"


# --------------------------------------------------------------------------- smoothing against the labels


def test_smoothing_reduces_jitter_against_the_labels(ego: Any, ego_seq: Path) -> None:
    """Estimator B's raw 3D and 2D joints on the clip, smoothed (window 9, degree 2): the jitter (second
    difference minus the labels') drops, while the error against the labels does not grow."""
    seq = sf.read_sequence(ego_seq)
    target = mocap.load_target("xr_egopose16")
    names, labels3 = target.apply(ego.joints_cam, mocap.canonical_joints())
    assert list(names) == seq["joint_names"]
    labels2 = np.stack([np.asarray(ego.camera.project(j)) for j in labels3])
    good = [True] * seq["frame_count"]
    for key, labels in (("joints_3d_cam", labels3), ("joints_2d", labels2)):
        raw = np.array([f[key] for f in seq["frames"]])
        smooth = savgol_runs(raw, good, 9, 2)
        before, after = jitter(raw, labels), jitter(smooth, labels)
        err_before = float(np.linalg.norm(raw - labels, axis=-1).mean())
        err_after = float(np.linalg.norm(smooth - labels, axis=-1).mean())
        print(f"{key}: jitter {before:.4f} -> {after:.4f}, error {err_before:.4f} -> {err_after:.4f}")
        assert after < 0.6 * before
        assert err_after <= err_before * 1.01


def test_smoothing_keeps_gaps() -> None:
    rng = np.random.default_rng(0)
    records = [{"frame": k, "status": "ok", "joints_2d": (rng.normal(size=(3, 2)) + k).tolist(),
                "joints_3d_cam": (rng.normal(size=(3, 3)) + k).tolist()} for k in range(12)]
    records[5] = {"frame": 5, "status": "no_person"}
    records[6]["status"] = "low_confidence"
    video.smooth_records(records, 5, 2)
    assert "joints_3d_cam_smoothed" not in records[5] and records[6]["joints_3d_cam_smoothed"] is None
    np.testing.assert_allclose(records[2]["joints_3d_cam_smoothed"],
                               savgol_runs(np.array([r["joints_3d_cam"] for r in records[:5]]), [True] * 5, 5, 2)[2])
    # a run too short for the window gets the largest odd window that fits (3 frames: 7..9 -> window 3)
    assert records[0]["joints_2d_smoothed"] is not None


# --------------------------------------------------------------------------- resume and bad input


def _fake_batch(calls: list[int], stop_after: int | None = None) -> Any:
    def batch(rgbs: list[np.ndarray], names: list[str | None]) -> list[Any]:
        calls.append(len(rgbs))
        if stop_after is not None and sum(calls) > stop_after:
            raise KeyboardInterrupt  # the run is killed
        return [{"estimator": "fake", "image": None, "joint_names": ["pelvis", "l_hip", "r_hip"],
                 "joints_2d": [[float(r.mean()), 1.0]] * 3, "joints_3d_cam": [[0.0, 0.0, 2.0 + r.mean() / 255]] * 3,
                 "camera": {"model": "pinhole", "fx": 50.0, "fy": 50.0, "cx": 31.5, "cy": 31.5, "width": 64,
                            "height": 64}, "scores": [1.0] * 3}
                for r in rgbs]
    return batch


def _clip_camera(records: list[dict[str, Any]]) -> tuple[dict[str, Any], str]:
    return records[0]["camera"], "test"


def test_a_killed_run_resumes_its_frames(work: Path) -> None:
    clip = make_clip(work / "resume.avi", n=20, size=64, rig="external")
    inputs = video.resolve_inputs(clip.path)
    opts = video.SequenceOptions(batch_size=4, progress=False)
    whole = work / "whole.sequence.json"
    video.run_sequence(inputs, whole, _fake_batch([]), estimator="fake", clip_camera=_clip_camera, run_key={},
                       options=opts)
    out = work / "resumed.sequence.json"
    calls: list[int] = []
    with pytest.raises(KeyboardInterrupt):
        video.run_sequence(inputs, out, _fake_batch(calls, stop_after=10), estimator="fake",
                           clip_camera=_clip_camera, run_key={}, options=opts)
    part = video.partial_path(out)
    assert len(part.read_text().splitlines()) == 1 + 8 and not out.exists()  # two batches of 4 kept
    with open(part, "a") as fh:
        fh.write('{"frame": 8, "sta')  # torn write at the kill
    calls = []
    video.run_sequence(inputs, out, _fake_batch(calls), estimator="fake", clip_camera=_clip_camera, run_key={},
                       options=opts)
    assert sum(calls) == 12 and not part.exists()
    a, b = json.loads(whole.read_text()), json.loads(out.read_text())
    assert a["frames"] == b["frames"]
    # a partial file of another run is not mixed in
    part.write_text(json.dumps({"run": {"estimator": "other"}}) + "\n")
    with pytest.raises(video.InputError, match="left by a run with other inputs"):
        video.run_sequence(inputs, out, _fake_batch([]), estimator="fake", clip_camera=_clip_camera, run_key={},
                           options=opts)


def test_corrupt_frame_mid_video_and_bad_pattern_frames(work: Path) -> None:
    clip = make_clip(work / "good.avi", n=20, size=64, rig="external")
    raw = bytearray(clip.path.read_bytes())
    soi = [i for i in range(len(raw) - 2) if raw[i] == 0xFF and raw[i + 1] == 0xD8 and raw[i + 2] == 0xFF]
    assert len(soi) == 20  # MJPG: one JPEG per frame
    raw[soi[10] + 200:soi[11] - 50] = bytes(soi[11] - 50 - soi[10] - 200)  # frame 10's data zeroed
    bad = work / "bad.avi"
    bad.write_bytes(bytes(raw))
    out = work / "bad.sequence.json"
    seq = video.run_sequence(video.resolve_inputs(bad), out, _fake_batch([]), estimator="fake",
                             clip_camera=_clip_camera, run_key={}, options=video.SequenceOptions(progress=False))
    status = {f["frame"]: f for f in seq["frames"]}
    assert status[10]["status"] == "unreadable" and "frame 10" in status[10]["reason"]
    assert str(bad.resolve()) in status[10]["reason"]
    assert all(f["status"] == "ok" for k, f in status.items() if k != 10)
    assert status[9]["joints_3d_cam_smoothed"] is not None and "joints_3d_cam_smoothed" not in status[10]
    # a pattern with a missing number, a corrupt file and a frame of another size
    frames = work / "pattern"
    frames.mkdir()
    for k in range(6):
        rgb = clip.frames[k] if k != 4 else cv2.resize(clip.frames[k], (32, 32))
        if k != 2:
            cv2.imwrite(str(frames / f"{k:03d}.png"), rgb[..., ::-1])
    (frames / "003.png").write_bytes(b"broken")
    seq = video.run_sequence(video.resolve_inputs(frames / "%03d.png"), work / "p.sequence.json", _fake_batch([]),
                             estimator="fake", clip_camera=_clip_camera, run_key={},
                             options=video.SequenceOptions(progress=False))
    got = [(f["status"], f["reason"]) for f in seq["frames"]]
    assert [g[0] for g in got] == ["ok", "ok", "unreadable", "unreadable", "bad_size", "ok"]
    assert "file missing" in got[2][1] and "003.png" in got[3][1] and "is 32x32, the clip 64x64" in got[4][1]


def test_bad_inputs_are_clear_errors(work: Path) -> None:
    empty_dir = work / "empty"
    empty_dir.mkdir()
    (empty_dir / "readme.txt").write_text("x")
    empty_video = work / "empty.mp4"
    empty_video.write_bytes(b"")
    junk = work / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    cases = [(empty_dir, "holds no images"), (work / "none" / "*.png", "no image matches"),
             (work / "missing.mp4", "file not found"), (empty_video, "empty (0 bytes)"),
             (junk, "cannot open it"), (work / "nothing%04d.png", "no file matches")]
    for spec, message in cases:
        for estimator in ("fisheye", "selfocc"):
            rc, _, err = run_cli("estimate", "--estimator", estimator, "--image", spec, "--out",
                                 work / "x.sequence.json", "--no-progress", "--workers" if estimator == "selfocc"
                                 else "--batch-size", "1")
            assert rc == 2 and message in err and str(Path(str(spec)).name) in err, (spec, err)
            assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (work / "x.sequence.json").exists()
    rc, _, err = run_cli("estimate", "--estimator", "fisheye", "--image", junk, "--out", work / "y.json",
                         "--smooth-window", "4")
    assert rc == 2 and "--smooth-window 4" in err
    one_frame = work / "one.avi"
    write_video(one_frame, [np.zeros((16, 16, 3), np.uint8)])
    assert video.open_video(video.resolve_inputs(one_frame)).frame_count == 1


def test_sequence_file_errors_name_the_frame(ego_seq: Path, tmp_path: Path) -> None:
    data = json.loads(ego_seq.read_text())
    data["frames"][3]["joints_3d_cam"] = data["frames"][3]["joints_3d_cam"][:-1]
    bad = tmp_path / "bad.sequence.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(sf.SequenceFileError) as info:
        sf.read_sequence(bad)
    assert info.value.field == "frames[3].joints_3d_cam" and "frame 3" in str(info.value) and str(bad) in str(
        info.value)
    data = json.loads(ego_seq.read_text())
    data["frames"][1]["status"] = "maybe"
    bad.write_text(json.dumps(data))
    with pytest.raises(sf.SequenceFileError, match=r"frames\[1\]\.status"):
        sf.read_sequence(bad)
    data = json.loads(ego_seq.read_text())
    data["frames"].pop()
    bad.write_text(json.dumps(data))
    with pytest.raises(sf.SequenceFileError, match="frame_count"):
        sf.read_sequence(bad)


# --------------------------------------------------------------------------- Blender


def _check_import(arm: Any, seq: dict[str, Any], include_low: bool) -> float:
    from datagen.blender.sequence_import import sequence_joints_at

    worst = 0.0
    for f in seq["frames"]:
        keyed = f["status"] == "ok" or (include_low and f["status"] == "low_confidence")
        if not keyed:
            continue
        want = f.get("joints_3d_cam_smoothed") if f["status"] == "ok" else None
        want = np.asarray(want if want is not None else f["joints_3d_cam"])
        _, got = sequence_joints_at(arm, f["frame"], world=False)
        worst = max(worst, float(np.abs(got - want).max()))
    return worst


@pytest.mark.bpy
def test_import_sequence_as_an_animated_armature(ego_seq: Path, photo_seq: Path) -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender.sequence_import import SEQUENCE_PROP, import_sequence

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    for path, low in ((ego_seq, True), (photo_seq, False)):
        seq = sf.read_sequence(path)
        arm = import_sequence(path, frame_start=5, include_low_confidence=low)
        worst = _check_import(arm, seq, low)
        print(path.name, f"max joint error {worst * 1000:.4f} mm")
        assert worst < JOINT_TOL_M
        assert (scene.frame_start, scene.frame_end) == (5, 5 + seq["frame_count"] - 1)
        assert scene.render.fps / scene.render.fps_base == pytest.approx(seq["fps"])
        cam = arm.parent
        assert scene.camera == cam and arm["posesynth_movie_loaded"]
        bg = cam.data.background_images[0]
        assert bg.source == "MOVIE_CLIP" and bg.clip.frame_start == 5
        assert bg.clip.frame_duration == seq["frame_count"] and tuple(bg.clip.size) == (seq["width"], seq["height"])
        assert json.loads(arm[SEQUENCE_PROP])["frame_count"] == seq["frame_count"]
    # gaps: frame 4 of the photo clip made a gap by hand is hidden, not invented
    data = json.loads(photo_seq.read_text())
    data["frames"][4] = {"frame": 4, "time_s": data["frames"][4]["time_s"], "status": "no_person", "reason": "test"}
    data["_path"] = str(photo_seq)
    arm = import_sequence(data, frame_start=1)
    for k, hidden in ((3, False), (4, True), (5, False)):
        scene.frame_set(1 + k)
        assert bool(arm.hide_viewport) == hidden and float(arm["posesynth_valid"]) == (0.0 if hidden else 1.0)
    with pytest.raises(sf.SequenceFileError, match="every frame is a gap"):
        import_sequence(ego_seq)  # B's frames of capsule renders are all low-confidence
    from datagen.blender.sequence_import import import_file

    arm, body, warning = import_file(ego_seq)  # what posesynth.import_estimate calls
    assert body is None and "low-confidence frames are keyed" in warning and arm["posesynth_movie_loaded"]


@pytest.mark.bpy
def test_sequence_onto_a_body_as_an_action(photo_seq: Path) -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender import compat
    from datagen.blender.estimate_retarget import body_canonical_joints
    from datagen.blender.sequence_import import import_file, sequence_joints_at
    from datagen.retarget.estimate import canonical_names_of

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm, body, warning = import_file(photo_seq, onto_body=True, body="mannequin")
    assert warning == "" and body is not None
    action = body.animation_data.action
    seq = sf.read_sequence(photo_seq)
    keyed = [f["frame"] + 1 for f in seq["frames"] if f["status"] == "ok"]
    fc = compat.action_fcurves(action, body)
    assert fc and sorted({int(k.co[0]) for k in fc[0].keyframe_points}) == keyed
    names = seq["joint_names"]
    to_c = canonical_names_of(names)
    for k in (keyed[0] - 1, keyed[-1] - 1):
        _, world = sequence_joints_at(arm, k)
        posed = body_canonical_joints(body)
        # the bones point along the estimate's segments: thorax -> head within a few degrees
        a, b = names.index("thorax"), names.index("head")
        u = world[b] - world[a]
        v = posed[to_c["head"]] - posed[to_c["thorax"]]
        angle = np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1)))
        assert angle < 5.0, angle


@pytest.mark.blender_binary
def test_import_sequence_on_the_blender_34_binary(ego_seq: Path, photo_seq: Path, tmp_path: Path) -> None:
    from datagen.core.blender_process import run_blender

    out = tmp_path / "result.json"
    script = Path(__file__).parent / "blender_scripts" / "sequence_check.py"
    proc = run_blender(script, ["--out", out, ego_seq, photo_seq], timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["version"][:2] == [3, 4]
    for r in result["sequences"]:
        assert r["max_error_m"] < JOINT_TOL_M and r["frames_checked"] >= 10 and r["movie_loaded"], r


def test_video_reader_skips_done_frames(work: Path) -> None:
    clip = make_clip(work / "skip.avi", n=6, size=64, rig="external")
    src = video.open_video(video.resolve_inputs(clip.path))
    got = [f.index for f in src.frames(skip={0, 1, 4})]
    assert got == [2, 3, 5]


def test_run_estimator_on_a_video_reads_the_sequence_back(tmp_path: Path, ego: Any, ego_seq: Path) -> None:
    """What the add-on's Run estimator does with a video: the child writes a sequence file, read back validated."""
    import stat
    import sys

    from datagen.dataset.estimators import is_video, run_estimator

    script = tmp_path / "fake_python"
    script.write_text(f"""#!{sys.executable}
import shutil, sys
args = sys.argv[1:]
if "--help" in args:
    sys.exit(0)
shutil.copy({str(ego_seq)!r}, args[args.index("--out") + 1])
""")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    assert is_video(ego.path) and not is_video("a.png")
    seq = run_estimator(str(script), "fisheye", ego.path, tmp_path / "out.sequence.json")
    assert seq["frame_count"] == 24 and seq["_path"] == str((tmp_path / "out.sequence.json").resolve())


def test_images_to_video(tmp_path: Path, ego: Any) -> None:
    """``python -m datagen.cli.video``: a folder of frames -> a clip whose frame k is image k; bad input named."""
    from datagen.cli.video import main as video_main

    folder = tmp_path / "frames"
    folder.mkdir()
    for k, rgb in enumerate(ego.frames[:5]):
        cv2.imwrite(str(folder / f"{k:03d}.png"), rgb[..., ::-1])
    assert video_main([str(folder), "--out", str(tmp_path / "c.avi"), "--fps", "10"]) == 0
    src = video.open_video(video.resolve_inputs(tmp_path / "c.avi"))
    assert (src.frame_count, src.fps, src.width) == (5, 10.0, 128)
    frames = list(src.frames())
    assert float(np.abs(frames[3].rgb.astype(float) - ego.frames[3]).mean()) < 6.0  # MJPG: lossy
    cv2.imwrite(str(folder / "009.png"), np.zeros((8, 8, 3), np.uint8))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert video_main([str(folder), "--out", str(tmp_path / "d.mp4")]) == 1
    assert "009.png: is 8x8, the first image 128x128" in err.getvalue()
