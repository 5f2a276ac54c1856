"""Dataset generation end to end: presets on every Blender, the independent checker, sharding,
resume after a kill, the Ray backend with a killed worker, and bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from datagen.cli.generate import main
from datagen.core.blender_process import blender_env
from datagen.core.paths import REPO_ROOT
from datagen.dataset import reader as dataset_io
from datagen.dataset.generate import worker_command
from datagen.dataset.writer import make_manifest, write_manifest
from tests.generate_checks import PRESETS, labels, run_checker, small_config

# ----------------------------------------------------------------------------------------------- bpy wheels


def _check_sensor_label(lab: dict, preset: str) -> None:
    """Every effect on (``sensor="all"``): the label records each one and the shutter of the motion blur;
    the plain preset (the look of before: an ideal camera, no [sensor] section) records none."""
    s, m = lab["sensor"], lab["motion"]
    if preset == "external_pinhole_plain":
        assert s["exposure_ev"] == 0 and s["jpeg_quality"] == 0 and s["noise_gain"] == 0 and m["shutter_s"] == 0
        return
    assert s["order"][0] == "exposure" and s["jpeg_quality"] >= 60 and s["noise_gain"] > 0 and s["vignetting"] > 0
    assert s["exposure_ev"] != 0 and s["white_balance_k"] != 6500.0
    assert (s["chromatic_aberration_px"] > 0) == (not preset.startswith("external_pinhole"))
    assert 0.01 <= m["shutter_s"] <= 0.04 and m["shutter"] == pytest.approx(m["shutter_s"] * m["fps"])


@pytest.mark.bpy
@pytest.mark.parametrize("preset", PRESETS)
def test_presets_render_in_process_and_pass_the_checker(tmp_path: Path, preset: str) -> None:
    pytest.importorskip("bpy")
    out = tmp_path / "out"
    config = small_config(tmp_path, preset, sensor="all")  # every sensor effect and motion blur on
    assert main(["--config", str(config), "--out", str(out), "--num", "2", "--seed", "3"]) == 0
    proc = run_checker(out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert dataset_io.verify_dataset(out) == []
    labs = labels(out)
    assert len(labs) == 2
    for lab in labs.values():
        assert lab["camera"]["model"] == ("pinhole" if preset.startswith("external_pinhole") else "kannala_brandt")
        assert lab["scene"]["world"]["kind"] in ("procedural", "hdri", "hdri_procedural")
        assert lab["camera"]["rig"] == ("egocentric" if preset.startswith("ego") else "external")
        assert (np.array(lab["visibility"]) > 0).sum() >= 5  # the body is in view
        _check_sensor_label(lab, preset)
    from pycocotools.coco import COCO

    from datagen.dataset.coco import export_coco

    export_coco(out, tmp_path / "coco.json")
    coco = COCO(str(tmp_path / "coco.json"))
    assert len(coco.getImgIds()) == 2


# ----------------------------------------------------------------------------------------------- Blender binary


def _run_binary(config: Path, out: Path, num: int, seed: int, shard: str = "0/1", timeout: float = 600,
                ) -> subprocess.CompletedProcess[str]:
    i, n = (int(x) for x in shard.split("/"))
    return subprocess.run(worker_command(config, out, num, seed, (i, n)), env=blender_env(), cwd=str(REPO_ROOT),
                          capture_output=True, text=True, timeout=timeout, check=False)


@pytest.mark.blender_binary
@pytest.mark.parametrize("preset", PRESETS)
def test_presets_render_with_the_blender_34_binary(tmp_path: Path, preset: str) -> None:
    out = tmp_path / "out"
    proc = _run_binary(small_config(tmp_path, preset, sensor="all"), out, 2, 3)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    check = run_checker(out)
    assert check.returncode == 0, check.stdout + check.stderr
    for lab in labels(out).values():
        _check_sensor_label(lab, preset)
    assert dataset_io.read_manifest(out)["num_samples"] == 2
    for lab in labels(out).values():  # Blender 3.4's own bundled HDRIs
        hdri = lab["scene"]["world"]["hdri"]
        assert hdri is None or Path(hdri["path"]).is_file()


@pytest.mark.blender_binary
def test_sharding_gives_the_same_dataset(tmp_path: Path) -> None:
    config = small_config(tmp_path, "egocentric_fisheye")
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert _run_binary(config, whole, 4, 11).returncode == 0
    for shard in ("1/2", "0/2"):
        assert _run_binary(config, parts, 4, 11, shard).returncode == 0
    a, b = labels(whole), labels(parts)
    assert list(a) == list(b) == [f"{i:08d}" for i in range(4)]
    assert a == b  # labels identical, field by field
    for sid in a:
        ia = cv2.imread(str(whole / "images" / f"{sid}.png"))
        ib = cv2.imread(str(parts / "images" / f"{sid}.png"))
        assert np.array_equal(ia, ib), sid  # same Blender, same seed: identical pixels


def _wait_for(predicate, timeout: float) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if predicate():
            return True
        time.sleep(0.1)
    return False


@pytest.mark.blender_binary
def test_resume_after_a_kill_completes_the_set(tmp_path: Path) -> None:
    config, out, num = small_config(tmp_path, "external_pinhole"), tmp_path / "out", 5
    proc = subprocess.Popen(worker_command(config, out, num, 5, (0, 1)), env=blender_env(), cwd=str(REPO_ROOT),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        assert _wait_for(lambda: len(list((out / "labels").glob("*.json"))) >= 2, 300)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done_before = set(dataset_io.existing_ids(out))
    assert 2 <= len(done_before) < num
    before = {sid: (out / "labels" / f"{sid}.json").read_text() for sid in done_before}
    again = _run_binary(config, out, num, 5)
    assert again.returncode == 0, again.stderr[-3000:]
    assert dataset_io.existing_ids(out) == [f"{i:08d}" for i in range(num)]
    assert dataset_io.verify_dataset(out) == []
    for sid, text in before.items():  # finished samples were not redone
        assert (out / "labels" / f"{sid}.json").read_text() == text
    assert run_checker(out).returncode == 0


def _blender_pids(out: Path) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if cmd and cmd[0].endswith(b"blender") and str(out).encode() in cmd:
                pids.append(int(entry.name))
    return pids


@pytest.mark.blender_binary
def test_ray_backend_survives_a_killed_worker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capfd: pytest.CaptureFixture[str]) -> None:
    """A local Ray cluster (loopback only); one shard's Blender is SIGKILLed mid-run; the task is retried
    and the dataset still ends with every sample exactly once; no worker's Blender output reaches the
    terminal (it is in the shards' logs)."""
    ray = pytest.importorskip("ray")
    monkeypatch.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    from datagen.dataset.generate import generate

    config, out, num = small_config(tmp_path, "external_pinhole"), tmp_path / "out", 6
    killed: list[int] = []

    def killer() -> None:
        if _wait_for(lambda: len(list((out / "labels").glob("*.json"))) >= 1 and _blender_pids(out), 300):
            pid = _blender_pids(out)[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        summary = generate(config, out, num, seed=2, backend="ray", workers=2)
    finally:
        ray.shutdown()
    thread.join(timeout=5)
    assert killed, "no Blender worker was killed: the test did not test anything"
    assert summary["samples"] == num
    assert dataset_io.existing_ids(out) == [f"{i:08d}" for i in range(num)]
    assert dataset_io.verify_dataset(out) == []
    captured = capfd.readouterr()
    terminal = (captured.out + captured.err).splitlines()
    assert not [line for line in terminal if "Fra:" in line or "Saved:" in line or "Compositing" in line], terminal
    assert any(f"{num}/{num} samples" in line for line in terminal), terminal  # one count over all shards
    logs = sorted((out / "logs").glob("blender-shard-*-of-2.log"))
    assert len(logs) == 2 and all(log.stat().st_size > 0 for log in logs)
    assert run_checker(out).returncode == 0


# ----------------------------------------------------------------------------------------------- bad input


def test_bad_input_exits_with_clear_messages(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera]\nmodle = 'pinhole'\n")
    assert main(["--config", str(bad), "--out", str(tmp_path / "o"), "--num", "1"]) == 2
    assert "unknown key camera.modle" in capsys.readouterr().err
    empty = tmp_path / "empty.toml"
    empty.write_text(f"[motion]\nclips = [\"{tmp_path}/nothing/*.bvh\"]\n")
    assert main(["--config", str(empty), "--out", str(tmp_path / "o"), "--num", "1"]) == 2
    assert "no motion files" in capsys.readouterr().err
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert main(["--config", "external_pinhole", "--out", str(blocker / "sub"), "--num", "1"]) == 1
    err = capsys.readouterr().err
    assert "not writable" in err and str(blocker / "sub") in err
    impossible = tmp_path / "lens.toml"
    impossible.write_text("[camera]\nmodel = 'kannala_brandt'\nk2 = [-0.2, -0.1]\nfov_deg = 200.0\n")
    assert main(["--config", str(impossible), "--out", str(tmp_path / "o"), "--num", "1"]) == 2
    assert "non-monotonic" in capsys.readouterr().err
    # a dataset directory made with another config is not mixed into
    out = tmp_path / "ds"
    write_manifest(out, make_manifest(
        config={"other": 1}, seed=0, num_samples=1, joint_names=["a"], camera_models=["pinhole"],
        part_names=["background"], blender_version=None))
    assert main(["--config", "external_pinhole", "--out", str(out), "--num", "1"]) == 1
    assert "another config" in capsys.readouterr().err
    assert json.loads((out / "manifest.json").read_text())["config"] == {"other": 1}
