"""What makes a dataset sample cheap, checked against the slow ways it replaces (bpy wheels, the 3.4 binary).

* Part labels from the beauty render's Material Index pass (materials split by part) equal those of
  the separate emission-override render, on a pinhole and a fisheye, and the image does not change.
* One :class:`SampleStage` per worker: a plan built after others gives the joints of a plan built on
  a fresh stage, and the data blocks do not pile up.
* Render devices: ``cpu``, ``auto`` (falls back to the CPU without a GPU, and says so), ``gpu`` refused
  before anything is rendered (in process and in a Blender binary worker), bad names refused.
* Quiet output: Blender's lines go to the dataset's log, the terminal gets a progress line and the summary.

Speed itself is measured by ``benchmarks/datagen_throughput.py`` (figures in docs/rendering.md), not here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datagen.core.paths import REPO_ROOT
from datagen.dataset import console
from tests.generate_checks import small_config

# =========================================================================== part labels


@pytest.mark.bpy
def test_parts_from_material_index_equal_the_label_render(mannequin_scene) -> None:  # type: ignore[no-untyped-def]
    from datagen.blender.mannequin import mannequin_mesh
    from datagen.blender.render import render_camera
    from datagen.blender.render_passes import face_values, parts_in_material_index, split_materials_by_part
    from datagen.blender.render_setup import new_camera
    from datagen.core.cameras import KannalaBrandt, Pinhole
    from datagen.core.geometry import look_at_world_to_camera

    scene, arm = mannequin_scene
    mesh_obj = mannequin_mesh(arm)
    views = [(Pinhole(fx=150.0, fy=140.0, cx=60.0, cy=66.0, width=120, height=128),
              look_at_world_to_camera([0.6, -2.6, 1.2], [0.0, 0.0, 0.9]), new_camera(scene, "pin")),
             (KannalaBrandt(fx=40.0, fy=40.0, cx=63.5, cy=63.5, k=(0.02, -0.005, 0.0, 0.0), width=128, height=128,
                            fov_deg=190.0),
              look_at_world_to_camera([0.1, -0.9, 1.2], [0.0, 0.0, 0.8]), new_camera(scene, "fish"))]
    before = [render_camera(scene, w2c, m, camera=cam, persons=[arm], passes=("rgb", "mask", "parts"),
                            supersample=1.2) for m, w2c, cam in views]
    assert all(b["timings"]["label_render_s"] > 0 for b in before)  # the second render ran
    part_of_face = face_values(mesh_obj.data, "part_id")
    n_slots = len(mesh_obj.material_slots)
    assert not parts_in_material_index([arm])
    new = split_materials_by_part(mesh_obj)
    assert parts_in_material_index([arm])
    assert len(new) > n_slots and len(mesh_obj.material_slots) == len(new)
    slot = np.zeros(len(mesh_obj.data.polygons), dtype=np.int64)
    mesh_obj.data.polygons.foreach_get("material_index", slot)
    np.testing.assert_array_equal([new[s].pass_index for s in slot], part_of_face)
    after = [render_camera(scene, w2c, m, camera=cam, persons=[arm], passes=("rgb", "mask", "parts"),
                           supersample=1.2) for m, w2c, cam in views]
    for b, a in zip(before, after, strict=True):
        assert a["timings"]["label_render_s"] == 0.0  # no second render
        assert len(np.unique(b["part_index"])) >= 6 and (b["part_index"] > 0).sum() > 800
        np.testing.assert_array_equal(a["part_index"], b["part_index"])
        np.testing.assert_array_equal(a["mask"], b["mask"])
        assert np.abs(a["rgb"].astype(int) - b["rgb"].astype(int)).max() <= 1  # the same shaders


# =========================================================================== one stage per worker


@pytest.mark.bpy
def test_a_stage_gives_the_joints_of_a_fresh_scene_and_does_not_pile_up(tmp_path: Path) -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender.scene import SampleStage
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config(small_config(tmp_path, "external_pinhole"))
    cfg["body"]["kinds"] = ["mannequin", "makehuman"]
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 4, i) for i in range(12)]
    by_kind = {k: [p for p in plans if p["body"]["kind"] == k][:2] for k in ("mannequin", "makehuman")}
    assert all(len(v) == 2 for v in by_kind.values()), "the seed gives both kinds twice"
    order = [by_kind["makehuman"][0], by_kind["mannequin"][0], by_kind["makehuman"][1], by_kind["mannequin"][1],
             by_kind["makehuman"][0]]
    stage = SampleStage()
    joints, counts = [], []
    for plan in order * 3:
        sample = stage.build(plan)
        joints.append(sample.joints_world.copy())
        counts.append({name: len(getattr(bpy.data, name)) for name in
                       ("objects", "meshes", "materials", "armatures", "images", "lights", "node_groups")})
    for k in range(len(joints)):  # the same plan again on a used stage: the same joints
        np.testing.assert_array_equal(joints[k], joints[k % len(order)])
    # nothing piles up: after the first pass (templates built, the light pool at its largest) every
    # pass leaves the same data blocks behind at every step
    assert counts[len(order):2 * len(order)] == counts[2 * len(order):], counts
    for k in (1, 2):  # a plan built on the used stage = on a fresh one
        fresh = SampleStage().build(order[k])
        np.testing.assert_array_equal(fresh.joints_world, joints[k])


# =========================================================================== render devices


@pytest.mark.bpy
def test_render_device_choice_and_refusals() -> None:
    pytest.importorskip("bpy")
    from datagen.blender import compat
    from datagen.blender.render_setup import RenderDeviceError, resolve_device

    backend, names = compat.cycles_gpu_devices()
    assert resolve_device("cpu").device == "CPU"
    auto = resolve_device("auto")
    assert auto.requested == "auto"
    if backend is None:
        assert auto.device == "CPU" and "no GPU" in auto.describe()
        with pytest.raises(RenderDeviceError, match=r'render\.device = "gpu".*finds no'):
            resolve_device("gpu")
        with pytest.raises(RenderDeviceError, match="no OPTIX GPU"):
            resolve_device("gpu", "optix")
    else:  # a machine with a GPU: auto takes it
        assert (auto.device, auto.backend, list(auto.names)) == ("GPU", backend, names)
    with pytest.raises(ValueError, match=r"render\.device must be"):
        resolve_device("tpu")
    with pytest.raises(ValueError, match=r"render\.gpu_backend must be"):
        resolve_device("gpu", "vulkan")


def _gpu_config(tmp_path: Path) -> Path:
    config = small_config(tmp_path, "external_pinhole")
    config.write_text(config.read_text().replace("[render]\n", '[render]\ndevice = "gpu"\n', 1))
    return config


@pytest.mark.bpy
def test_gpu_without_a_gpu_exits_2_before_rendering(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("bpy")
    from datagen.blender import compat
    from datagen.cli.generate import main

    out = tmp_path / "out"
    code = main(["--config", str(_gpu_config(tmp_path)), "--out", str(out), "--num", "1"])
    if compat.cycles_gpu_devices()[0] is not None:
        assert code == 0
        return
    assert code == 2
    assert 'render.device = "gpu"' in capsys.readouterr().err
    assert not list((out / "labels").glob("*.json"))  # nothing was rendered
    assert "finds no" in console.read_status(console.status_path(out, (0, 1)))["error"]


@pytest.mark.blender_binary
def test_gpu_without_a_gpu_in_a_blender_worker_is_an_input_error(tmp_path: Path) -> None:
    from datagen.dataset.generate import WorkerInputError, prepare, run_shard_in_blender

    config, out = _gpu_config(tmp_path), tmp_path / "out"
    prepare(config, out, 1, 0)
    with pytest.raises(WorkerInputError, match=r'render\.device = "gpu"'):
        run_shard_in_blender(config, out, 1, 0, (0, 1), timeout=300)
    assert not list((out / "labels").glob("*.json"))
    assert console.log_path(out, (0, 1)).stat().st_size > 0  # Blender's own output is in the log


# =========================================================================== output


@pytest.mark.bpy
def test_generation_output_is_a_progress_line_not_blender_noise(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-m", "datagen", "--config", str(small_config(tmp_path, "external_pinhole")),
                           "--out", str(out), "--num", "3", "--seed", "1"], cwd=str(REPO_ROOT), env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = (proc.stdout + proc.stderr).splitlines()
    for noise in ("Saved:", "Fra:", "CUEW", "Compositing"):
        assert not any(noise in line for line in lines), (noise, lines)
    log = console.log_path(out, (0, 1))
    assert f"Blender log: {log}" in lines
    assert any(line.startswith("rendering on CPU") for line in lines) or any("GPU" in x for x in lines)
    assert any("3/3 samples" in line for line in lines)
    assert proc.stdout.splitlines()[-1].startswith("3 samples in ")  # the summary
    assert len(lines) <= 8, lines
    text = log.read_text(errors="replace")
    assert "Saved" in text or "Fra:" in text  # Blender's lines went to the log
    manifest = (out / "manifest.json").read_text()
    assert '"render_devices"' in manifest and '"requested": "auto"' in manifest


@pytest.mark.bpy
def test_gpu_check_refuses_without_a_gpu() -> None:
    pytest.importorskip("bpy")
    from datagen.blender import compat

    has_gpu = compat.cycles_gpu_devices()[0] is not None
    proc = subprocess.run([sys.executable, "benchmarks/gpu_check.py", "--num", "1", "--size", "32", "--samples", "1",
                           "--presets", "external_pinhole"], cwd=str(REPO_ROOT), capture_output=True, text=True,
                          timeout=600, check=False)
    if has_gpu:
        assert proc.returncode == 0 and "img/s" in proc.stdout, proc.stdout + proc.stderr
    else:
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert "finds no" in proc.stdout
