"""Rendered sequences (``--sequence-length``): plans, shards, rendering, resume, previews, Blender 3.4.

Tiny renders (64 x 64, 4 spp, L = 3); the planning tests are bpy-free."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from datagen.cli.generate import main
from datagen.core.blender_process import blender_env
from datagen.core.paths import REPO_ROOT
from datagen.dataset.config import ConfigError, load_config
from datagen.dataset.generate import shard_indices, worker_command
from datagen.dataset.sampling import clip_frames, plan_sample, resolve_clips
from datagen.dataset.sequences import external_sequence_camera, plan_frame, plan_sequence
from tests.generate_checks import labels, run_checker, small_config

SHARED = ("clip", "body", "camera", "lights", "background", "appearance_seed", "rig")


def _frames(cfg: dict, q: int, seed: int = 0) -> list[dict]:
    seq = plan_sequence(cfg, resolve_clips(cfg), seed, q)
    return [plan_frame(seq, seed, k) for k in range(cfg["sequence"]["length"])]


def test_frames_of_a_sequence_share_the_plan_and_follow_the_clip() -> None:
    cfg = load_config("egocentric_fisheye_sequences")
    L, step = cfg["sequence"]["length"], cfg["sequence"]["step"]
    clips = resolve_clips(cfg)
    for q in range(4):
        frames = _frames(cfg, q)
        assert [f["index"] for f in frames] == list(range(q * L, q * L + L))
        assert len({f["seed"] for f in frames}) == L  # own render noise per frame
        for key in SHARED:
            assert all(f[key] == frames[0][key] for f in frames), key
        n, _ = clip_frames(frames[0]["clip"])
        assert [f["frame"] for f in frames] == [frames[0]["frame"] + k * step for k in range(L)]
        assert frames[-1]["frame"] < n
        assert [f["sequence"]["frame_in_sequence"] for f in frames] == list(range(L))
        # the body and camera of a sequence are those of the independent sample q * L
        base = plan_sample(cfg, clips, 0, q * L)
        assert frames[0]["body"] == base["body"] and frames[0]["camera"] == base["camera"]
    assert _frames(cfg, 2) == _frames(cfg, 2)  # deterministic


def test_egocentric_mount_drift_is_slow_and_bounded() -> None:
    cfg = load_config("egocentric_fisheye_sequences")
    c, s = cfg["camera"], cfg["sequence"]
    for q in range(6):
        frames = _frames(cfg, q)
        rot = np.degrees(np.array([f["pose"]["jitter_rot"] for f in frames]))
        shift = np.array([f["pose"]["jitter_shift_m"] for f in frames])
        # frame to frame: a small fraction of the per-sample jitter range (+-mount_jitter_deg)
        assert np.abs(np.diff(rot, axis=0)).max() < 0.05 * 2 * c["mount_jitter_deg"]
        assert np.abs(np.diff(shift, axis=0)).max() < 0.05 * 2 * c["mount_jitter_m"]
        # and within the drift amplitude of frame 0's jitter over the whole sequence
        assert np.abs(rot - rot[0]).max() <= 2 * s["drift_deg"] + 1e-9
        assert np.abs(rot).max() <= c["mount_jitter_deg"] + s["drift_deg"] + 1e-9


def test_external_cameras_fixed_and_smooth() -> None:
    pose = {"azimuth": 0.3, "elevation": 0.2, "distance_m": 3.0, "roll": 0.0, "target_offset_m": [0.0, 0.0, 0.0]}
    target, facing = np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])
    rates = {"orbit_rad_s": math.radians(15), "dolly_m_s": 0.1, "rise_rad_s": math.radians(2)}

    def centre(motion: str, t: float) -> np.ndarray:
        T = external_sequence_camera({**pose, "sequence_camera": {"motion": motion, "t_s": t, **rates}},
                                     target, facing)
        return -T[:3, :3].T @ T[:3, 3]

    fixed = [centre("fixed", t) for t in np.arange(10) / 30]
    assert np.allclose(fixed, fixed[0])
    smooth = np.array([centre("smooth", t) for t in np.arange(30) / 30])
    steps = np.linalg.norm(np.diff(smooth, axis=0), axis=1)
    assert steps.min() > 0 and steps.max() < 0.05  # moves, by at most ~0.8 m/s * 1/30 s a frame
    assert np.abs(np.diff(steps)).max() < 1e-3  # no jumps: a constant-rate path


def test_shards_split_by_sequence_and_config_checks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parts = [shard_indices(12, (i, 3), 4) for i in range(3)]
    assert sorted(i for p in parts for i in p) == list(range(12))
    for p in parts:
        assert len({i // 4 for i in p}) * 4 == len(p)  # whole sequences only
    assert shard_indices(5, (1, 2)) == [1, 3]  # independent samples as before
    cfg = load_config("external_pinhole", {"sequence": {"length": 4, "step": 3}})
    assert cfg["sequence"]["length"] == 4 and cfg["sequence"]["step"] == 3
    assert load_config("external_pinhole")["sequence"]["length"] == 1
    with pytest.raises(ConfigError, match=r"sequence\.length"):
        load_config("external_pinhole", {"sequence": {"length": 0}})
    with pytest.raises(ConfigError, match="camera_motion"):
        load_config("external_pinhole", {"sequence": {"camera_motion": "wobbly"}})
    assert main(["--config", "external_pinhole", "--out", str(tmp_path / "o"), "--num", "5",
                 "--sequence-length", "4"]) == 2
    assert "multiple of the sequence length 4" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------- rendering


def _seq_config(tmp: Path, preset: str, extra: str = "") -> Path:
    path = small_config(tmp, preset)
    path.write_text(path.read_text() + "\n[sequence]\nlength = 3\nstep = 2\n" + extra)
    return path


def _strip(lab: dict) -> dict:
    return {k: v for k, v in lab.items() if k not in ("timings",)}


def _video_frames(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


@pytest.mark.bpy
def test_egocentric_sequences_render_shard_and_resume(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    config = _seq_config(tmp_path, "egocentric_fisheye", "drift_deg = 1.0\ndrift_m = 0.005\n")
    out = tmp_path / "out"
    assert main(["--config", str(config), "--out", str(out), "--num", "6", "--seed", "4"]) == 0
    proc = run_checker(out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    labs = labels(out)
    assert len(labs) == 6
    for q in range(2):
        seq = [labs[f"{q * 3 + k:08d}"] for k in range(3)]
        assert [s["sequence"] for s in seq] == [{"id": f"seq{q:06d}", "index": q, "frame_in_sequence": k,
                                                 "length": 3, "step": 2} for k in range(3)]
        for key in ("body", "lights"):
            assert all(s[key] == seq[0][key] for s in seq), key
        cams = [{k: v for k, v in s["camera"].items() if k != "world_to_camera"} for s in seq]
        assert all(c == cams[0] for c in cams)
        assert [s["motion"]["frame"] - seq[0]["motion"]["frame"] for s in seq] == [0, 2, 4]
        eyes = [-np.array(s["camera"]["world_to_camera"])[:3, :3].T @ np.array(s["camera"]["world_to_camera"])[:3, 3]
                for s in seq]
        assert max(np.linalg.norm(np.diff(eyes, axis=0), axis=1)) < 0.1  # rides the head: 1/60 s apart
        assert _video_frames(out / "sequences" / f"seq{q:06d}.mp4") == 3
    # shards: sequence 0 in shard 0/2, sequence 1 in 1/2; the same labels
    sharded = tmp_path / "sharded"
    for shard in ("0/2", "1/2"):
        assert main(["--config", str(config), "--out", str(sharded), "--num", "6", "--seed", "4",
                     "--shard", shard]) == 0
    assert {k: _strip(v) for k, v in labels(sharded).items()} == {k: _strip(v) for k, v in labs.items()}
    # resume: only the deleted frame is rendered again, the same label; the preview is rewritten
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "labels").glob("*.json")}
    (out / "labels" / "00000004.json").unlink()
    (out / "sequences" / "seq000001.mp4").unlink()
    assert main(["--config", str(config), "--out", str(out), "--num", "6", "--seed", "4"]) == 0
    after = {p.name: p.stat().st_mtime_ns for p in (out / "labels").glob("*.json")}
    assert [n for n in after if after[n] != mtimes.get(n)] == ["00000004.json"]
    assert _strip(labels(out)["00000004"]) == _strip(labs["00000004"])
    assert _video_frames(out / "sequences" / "seq000001.mp4") == 3


@pytest.mark.bpy
@pytest.mark.parametrize("motion", ["fixed", "smooth"])
def test_external_sequence_cameras(tmp_path: Path, motion: str) -> None:
    pytest.importorskip("bpy")
    config = _seq_config(tmp_path, "external_pinhole", f'camera_motion = "{motion}"\norbit_deg_s = [20.0, 20.0]\n')
    assert "[occluders]\np = 0.3\n" in config.read_text()
    config.write_text(config.read_text().replace("[occluders]\np = 0.3\n", "[occluders]\np = 1.0\n"))
    out = tmp_path / "out"
    assert main(["--config", str(config), "--out", str(out), "--num", "3", "--seed", "1"]) == 0
    assert run_checker(out).returncode == 0
    labs = list(labels(out).values())
    # the occluders of a sequence stay where its first frame put them
    occluders = [lab["scene"]["occluders"] for lab in labs]
    assert occluders[0]["count"] >= 1 and all(o == occluders[0] for o in occluders)
    w2c = np.array([lab["camera"]["world_to_camera"] for lab in labs])
    if motion == "fixed":
        assert np.allclose(w2c, w2c[0])
    else:
        eyes = np.array([-T[:3, :3].T @ T[:3, 3] for T in w2c])
        steps = np.linalg.norm(np.diff(eyes, axis=0), axis=1)
        assert 0 < steps.min() and steps.max() < 0.2 and abs(steps[1] - steps[0]) < 0.01


@pytest.mark.blender_binary
def test_sequences_with_the_blender_34_binary(tmp_path: Path) -> None:
    config, out = small_config(tmp_path, "egocentric_fisheye"), tmp_path / "out"
    overrides = {"sequence": {"length": 3, "step": 2}}
    proc = subprocess.run(worker_command(config, out, 3, 2, (0, 1), overrides), env=blender_env(),
                          cwd=str(REPO_ROOT), capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert run_checker(out).returncode == 0
    labs = labels(out)
    assert [lab["sequence"]["frame_in_sequence"] for lab in labs.values()] == [0, 1, 2]
    assert _video_frames(out / "sequences" / "seq000000.mp4") == 3
