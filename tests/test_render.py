"""Cycles rendering of exact pinhole and Kannala-Brandt images with label passes (bpy wheels and the 3.4 binary).

Run: ``.venv/bin/python -m pytest -q tests/test_render.py`` (bpy 5.0.1 + Blender 3.4 binary) and
``.venv-bpy42/bin/python -m pytest -q -m bpy tests/test_render.py`` (bpy 4.2).

The key check (tests/blender_scripts/render_check.py): emission markers at known 3D points over the whole
field of view, rendered through random paper-B fisheyes (up to 100 degrees off-axis on a 210 degree lens),
a pinhole with fx != fy and an off-centre principal point, and Cycles' native equidistant fisheye; their
image centroids must lie within 0.5 px (mean) and 1 px (max) of ``model.project``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).parent / "blender_scripts"


# =========================================================================== in-process (bpy wheel)


@pytest.mark.bpy
@pytest.mark.parametrize(("kind", "seed"), [("fisheye", 0), ("fisheye", 1), ("pinhole", 0), ("equidistant", 0)])
def test_markers_land_where_the_model_projects_them(kind: str, seed: int) -> None:
    pytest.importorskip("bpy")
    from tests.blender_scripts.render_check import assert_marker_check, run_marker_check

    out = run_marker_check(kind, seed)
    assert_marker_check(out)


def _own_images() -> list[str]:
    import bpy

    return sorted(i.name for i in bpy.data.images if i.type not in {"RENDER_RESULT", "COMPOSITING"})


@pytest.mark.bpy
def test_depth_is_camera_z_and_ray_distance_at_every_pixel_centre() -> None:
    """Camera inside a box: Cycles' Depth pass (z for pinhole, ray distance for panoramas) becomes both labels."""
    pytest.importorskip("bpy")
    from tests.blender_scripts.render_check import assert_depth_check, run_depth_check

    assert_depth_check(run_depth_check())


@pytest.mark.bpy
def test_mannequin_passes_and_scene_state_is_restored(mannequin_scene) -> None:  # type: ignore[no-untyped-def]
    import bpy

    from datagen.blender import compat
    from datagen.blender.mannequin import mannequin_mesh
    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import new_camera
    from datagen.bodies.body_model import PART_IDS
    from datagen.core.cameras import KannalaBrandt, Pinhole
    from datagen.core.geometry import look_at_world_to_camera, transform_points

    scene, arm = mannequin_scene
    mesh = mannequin_mesh(arm)
    vl = scene.view_layers[0]
    before = {"pass_index": mesh.pass_index, "use_pass_z": vl.use_pass_z,
              "use_pass_object_index": vl.use_pass_object_index, "materials": len(bpy.data.materials),
              "override": vl.material_override, "samples": scene.cycles.samples,
              "film": scene.render.film_transparent, "filter": scene.cycles.filter_width,
              "images": _own_images(), "node_groups": len(bpy.data.node_groups)}
    use_nodes = None if hasattr(scene, "compositing_node_group") else scene.use_nodes

    pin = Pinhole(fx=70.0, fy=80.0, cx=30.0, cy=34.0, width=64, height=72)
    w2c = look_at_world_to_camera([0.3, -3.0, 1.0], [0.0, 0.0, 0.9])
    res = render_camera(scene, w2c, pin, camera=new_camera(scene), persons=[arm], ray_distance=True)
    kb = KannalaBrandt(fx=22.0, fy=22.0, cx=31.0, cy=32.5, k=(0.03, -0.004), width=64, height=64, fov_deg=200.0)
    w2c_fish = look_at_world_to_camera([0.1, -0.8, 1.1], [0.0, 0.0, 0.9])
    res_fish = render_camera(scene, w2c_fish, kb, persons=[arm], supersample=1.0, ray_distance=True)

    for r, model, pose in ((res, pin, w2c), (res_fish, kb, w2c_fish)):
        H, W = model.height, model.width
        assert r["rgb"].shape == (H, W, 3) and r["rgb"].dtype == np.uint8
        assert r["depth"].shape == (H, W) and r["depth"].dtype == np.float32
        assert r["mask"].dtype == bool and 0.02 < r["mask"].mean() < 0.9
        assert set(np.unique(r["part_index"][r["mask"]])) <= set(PART_IDS.values())
        assert len(np.unique(r["part_index"][r["mask"]])) >= 8
        assert np.all(r["part_index"][~r["mask"]] == 0)
        assert np.all((r["object_index"] == 1) == r["mask"])
        assert np.all(np.isinf(r["depth"][~r["mask"]]))
        # depth on the person: between the nearest and farthest mesh vertex (camera z)
        co = np.array([v.co for v in mesh.data.vertices])
        z = transform_points(pose, co)[:, 2]
        d = r["depth"][r["mask"]]
        assert z.min() - 0.02 <= d.min() and d.max() <= z.max() + 0.02, (d.min(), d.max(), z.min(), z.max())
        assert np.all(r["ray_distance"][r["mask"]] >= d - 1e-5)
        t = r["timings"]
        assert t["render_s"] > 0 and t["label_render_s"] > 0 and t["overhead_s"] > 0
        assert r["info"]["depth"].startswith("camera_z")
    assert res_fish["info"]["render_camera"]["model"] == "cycles_fisheye_equidistant"

    # everything the renders touched is as it was
    assert mesh.pass_index == before["pass_index"]
    assert vl.use_pass_z == before["use_pass_z"] and vl.use_pass_object_index == before["use_pass_object_index"]
    assert len(bpy.data.materials) == before["materials"] and vl.material_override == before["override"]
    assert scene.cycles.samples == before["samples"] and scene.render.film_transparent == before["film"]
    assert scene.cycles.filter_width == pytest.approx(before["filter"])
    assert _own_images() == before["images"]  # the EXRs read back were removed
    assert len(bpy.data.node_groups) == before["node_groups"]
    tree = compat.compositor_tree(scene, create=False)  # 4.2 keeps the default tree use_nodes created, unused
    assert tree is None or not [n for n in tree.nodes if n.bl_idname == "CompositorNodeOutputFile"]
    if use_nodes is not None:
        assert scene.use_nodes == use_nodes


@pytest.mark.bpy
def test_camera_settings_and_refusals(mannequin_scene) -> None:  # type: ignore[no-untyped-def]
    from datagen.blender import compat
    from datagen.blender.render import render_passes
    from datagen.blender.render_setup import configure_camera, new_camera
    from datagen.core.cameras import KannalaBrandt, Pinhole
    from datagen.core.geometry import look_at_world_to_camera, world_to_camera_from_blender
    from datagen.render.blender_pinhole import blender_pinhole_params
    from datagen.render.warp import EquidistantRender

    scene, _ = mannequin_scene
    cam = new_camera(scene)
    assert cam.data.clip_start == pytest.approx(0.01) and scene.camera == cam
    pin = Pinhole(fx=52.0, fy=71.0, cx=27.2, cy=26.9, width=64, height=48)
    w2c = look_at_world_to_camera([1.0, -2.0, 1.5], [0.0, 0.0, 1.0], roll=0.3)
    configure_camera(scene, cam, pin, w2c)
    p = blender_pinhole_params(pin)
    assert cam.data.type == "PERSP" and cam.data.sensor_fit == "HORIZONTAL"
    assert cam.data.lens == pytest.approx(p.lens_mm, rel=1e-6)
    assert cam.data.shift_x == pytest.approx(p.shift_x, abs=1e-7)
    assert (scene.render.resolution_x, scene.render.resolution_y) == (64, 48)
    assert scene.render.pixel_aspect_x == pytest.approx(71.0 / 52.0, rel=1e-6)
    assert np.allclose(world_to_camera_from_blender(np.array(cam.matrix_world)), w2c, atol=1e-6)
    configure_camera(scene, cam, EquidistantRender(96, 230.0))
    assert cam.data.type == "PANO" and compat.get_panorama(cam.data, "panorama_type") == "FISHEYE_EQUIDISTANT"
    assert compat.get_panorama(cam.data, "fisheye_fov") == pytest.approx(np.radians(230.0), rel=1e-6)
    assert cam.data.shift_x == 0.0 and scene.render.resolution_x == 96 == scene.render.resolution_y
    kb = KannalaBrandt(fx=22.0, fy=22.0, cx=31.0, cy=32.5, k=(0.03, -0.004), width=64, height=64, fov_deg=200.0)
    with pytest.raises(ValueError, match="render_kannala_brandt"):
        render_passes(scene, cam, kb)
    with pytest.raises(ValueError, match="unknown pass"):
        render_passes(scene, cam, pin, passes=("rgb", "normals"))


# =========================================================================== the Blender 3.4 binary


@pytest.mark.blender_binary
def test_markers_in_blender_binary(tmp_path: Path) -> None:
    from datagen.core.blender_process import run_blender
    from tests.blender_scripts.render_check import assert_depth_check, assert_marker_check

    out = tmp_path / "render.json"
    proc = run_blender(SCRIPTS / "render_check.py", ["--out", out, "--kinds", "fisheye", "pinhole", "equidistant",
                                                      "--seeds", "0", "1", "--depth"], timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    results = json.loads(out.read_text())
    assert len(results) == 7
    for result in results:
        assert result["version"][:2] == [3, 4], result["version"]
    for result in results[:-1]:
        assert_marker_check(result)
    assert_depth_check(results[-1])
