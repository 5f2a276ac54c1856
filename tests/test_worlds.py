"""Worlds and occluders: HDRI worlds that light and show, backplates composited behind the body, occluders
that hide joints (visibility 1), their plans (deterministic, own streams) and configs."""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from datagen.dataset.config import ConfigError, load_config
from datagen.dataset.sampling import plan_sample, resolve_clips
from datagen.dataset.scene_plan import BUNDLED_HDRIS, occluder_placement
from datagen.render.backplate import composite_over, fit_photo, srgb8_to_linear
from datagen.render.conversions import linear_to_srgb8
from tests.generate_checks import run_checker, small_config

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

# ----------------------------------------------------------------------------------------------- plans (bpy-free)


def test_world_and_occluder_plans_are_deterministic_and_leave_the_other_draws(tmp_path: Path) -> None:
    cfg = load_config(small_config(tmp_path, "external_pinhole"))
    plain = load_config("external_pinhole_plain")
    plain["motion"], plain["render"] = cfg["motion"], cfg["render"]
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 7, i) for i in range(60)]
    assert plans == [plan_sample(cfg, clips, 7, i) for i in range(60)]  # same seed, same plan
    assert plan_sample(cfg, clips, 7, 42) == plans[42]  # however sharded (no state between samples)
    kinds = {p["world"]["kind"] for p in plans}
    assert kinds == {"hdri", "hdri_procedural", "procedural"}  # no backplate without background.images_dir
    assert {p["world"]["hdri"]["name"] for p in plans if p["world"]["hdri"]} <= set(BUNDLED_HDRIS)
    assert 5 <= sum(bool(p["occluders"]) for p in plans) <= 35  # p = 0.3
    for p in plans:
        q = plan_sample(plain, clips, 7, p["index"])
        assert q["world"] == {"kind": "procedural", "hdri": None, "backplate": None, "light_scale": 1.0}
        assert q["occluders"] == []
        assert p["world"]["light_scale"] == (1.0 if p["world"]["kind"] == "procedural" else 0.35)
        strip = {k: v for k, v in p.items() if k not in ("world", "occluders")}
        assert strip == {k: v for k, v in q.items() if k not in ("world", "occluders")}
    ego = load_config(small_config(tmp_path, "egocentric_fisheye"))
    ego["occluders"]["p"] = 1.0
    assert all(plan_sample(ego, clips, 7, i)["occluders"] == [] for i in range(10))  # external rigs only


def test_backplates_are_planned_from_images_dir_and_configs_are_checked(tmp_path: Path) -> None:
    photos = tmp_path / "photos"
    photos.mkdir()
    for name in ("b.jpg", "a.png", "notes.txt"):
        (photos / name).write_bytes(b"x")
    path = tmp_path / "c.toml"
    path.write_text(f"[background]\nimages_dir = '{photos}'\n[world]\nkinds = {{ backplate = 1.0 }}\n"
                    "[motion]\nclips = ['mocap/cmu_bvh_mb/02_01.bvh']\n")
    cfg = load_config(path)
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 1, i) for i in range(6)]
    assert {Path(p["world"]["backplate"]["image"]).name for p in plans} == {"a.png", "b.jpg"}
    assert all(p["world"]["kind"] == "backplate" and not p["background"]["floor"] and p["world"]["hdri"]
               for p in plans)
    hdris = tmp_path / "hdris"
    hdris.mkdir()
    for name in ("b.hdr", "a.exr", "c.jpg"):
        (hdris / name).write_bytes(b"x")
    cfg["world"].update(hdri_dirs=[str(hdris)], kinds={"hdri": 1.0})
    names = {plan_sample(cfg, clips, 1, i)["world"]["hdri"]["name"] for i in range(8)}
    assert names == {str(hdris / "a.exr"), str(hdris / "b.hdr")}  # a user folder: its files' paths
    for bad, match in (("[world]\nkinds = { sky = 1.0 }\n", "world.kinds"),
                       ("[world]\nhdri_dirs = ['/no/such/dir']\n", "hdri_dirs"),
                       ("[occluders]\np = 1.5\n", "occluders.p"),
                       ("[occluders]\nshapes = ['torus']\n", "occluders.shapes"),
                       ("[background]\nimages_dir = '/no/such/dir'\n", "images_dir")):
        path.write_text(bad)
        with pytest.raises(ConfigError, match=match):
            load_config(path)


def test_occluders_fit_between_camera_and_body() -> None:
    spec = {"size_m": [1.0, 1.0, 1.0], "along": 0.5, "offset_m": [0.1, -0.2]}
    centre, size = occluder_placement(spec, np.array([0.0, 0.0, 3.0]))
    assert centre.tolist() == pytest.approx([0.1, -0.2, 1.5])
    radius = 0.5 * np.linalg.norm(size)
    assert centre[2] - radius >= 0.3 - 1e-9 and 3.0 - centre[2] - radius >= 0.35 - 1e-9
    assert occluder_placement(spec, np.array([0.0, 0.0, 0.6])) is None  # no room


def test_composite_over_gives_the_photo_where_nothing_was_rendered() -> None:
    rng = np.random.default_rng(0)
    photo = rng.integers(0, 256, (8, 10, 3), dtype=np.uint8)
    assert np.array_equal(linear_to_srgb8(srgb8_to_linear(photo)), photo)  # exact round trip
    render = np.zeros((8, 10, 3), np.float32)
    alpha = np.zeros((8, 10), np.float32)
    render[2, 3], alpha[2, 3] = (0.5, 0.25, 0.1), 1.0
    rgb, _ = composite_over(render, alpha, photo)
    assert np.array_equal(rgb[alpha == 0], photo[alpha == 0])
    assert rgb[2, 3].tolist() == linear_to_srgb8(np.array([[0.5, 0.25, 0.1]]))[0].tolist()
    big = rng.integers(0, 256, (30, 60, 3), dtype=np.uint8)
    assert fit_photo(big, 10, 8, (0.0, 0.5)).shape == (8, 10, 3)
    assert np.array_equal(fit_photo(photo, 10, 8), photo)


# ----------------------------------------------------------------------------------------------- renders (bpy)


def _config(tmp_path: Path, **world: Any) -> dict[str, Any]:
    cfg = load_config(small_config(tmp_path, "external_pinhole"))
    cfg["render"].update(width=96, height=96, samples=8)
    cfg["body"]["kinds"] = ["mannequin"]
    cfg["motion"]["clips"] = ["mocap/cmu_bvh_mb/02_01.bvh"]
    cfg["occluders"]["p"] = 0.0
    cfg["world"].update(world)
    return cfg


def _render(cfg: dict[str, Any], plan: dict[str, Any], out: Path, stage: Any) -> dict[str, Any]:
    from datagen.blender.worker import render_sample
    from datagen.dataset import reader

    render_sample(cfg, plan, out, stage)
    label = json.loads((out / "labels" / f"{plan['id']}.json").read_text())
    return {"label": label, "rgb": reader.read_image(out / label["image"]).astype(np.float64),
            "depth": reader.read_depth(out / label["depth"]), "mask": reader.read_mask(out / label["mask"])}


def _manifest(cfg: dict[str, Any], out: Path, n: int) -> None:
    from datagen.dataset import parts
    from datagen.dataset.writer import make_manifest, write_manifest
    from datagen.mocap import canonical_joints

    write_manifest(out, make_manifest(config=cfg, seed=0, num_samples=n, joint_names=list(canonical_joints()),
                                      camera_models=["pinhole"], part_names=list(parts.PART_NAMES),
                                      blender_version=None))


def _bright_azimuth(path: str) -> float:
    """Azimuth (radians, Blender's equirectangular mapping, before rotation) of an HDRI's brightest region."""
    import cv2

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)[..., :3].astype(np.float64)
    lum = cv2.GaussianBlur(img.sum(axis=-1), (0, 0), 5)
    _, col = np.unravel_index(np.argmax(lum), lum.shape)
    u = (col + 0.5) / lum.shape[1]
    return (0.5 - u) * 2 * math.pi  # Blender: d = (cos a, sin a, 0) has u = -a / 2 pi + 0.5


@pytest.mark.bpy
def test_hdri_worlds_show_and_light_the_body(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    from datagen.blender.scene import SampleStage
    from datagen.blender.worlds import hdri_path

    cfg = _config(tmp_path)
    cfg["lights"]["count"] = [0, 0]  # the HDRI alone lights the body
    cfg["background"]["floor"] = False
    base = plan_sample(cfg, resolve_clips(cfg), 3, 0)
    stage = SampleStage()

    def render(name: str, rotation: float, index: int) -> dict[str, Any]:
        plan = copy.deepcopy(base)
        plan.update(index=index, id=f"{index:08d}")
        plan["world"] = {"kind": "hdri", "hdri": {"name": name, "rotation": rotation, "strength": 1.0},
                         "backplate": None}
        return _render(cfg, plan, tmp_path / "out", stage)

    az = _bright_azimuth(str(hdri_path("sunset")))
    first = render("sunset", 0.0, 0)
    w2c = np.array(first["label"]["camera"]["world_to_camera"])
    right = w2c[0, :3]  # the camera's x axis (image right) in world
    cam_az = math.atan2(right[1], right[0])
    # the Mapping node rotates the lookup vector by +rotation: the sun shows at world azimuth az - rotation
    lit = {side: render("sunset", az - (cam_az + (0.0 if side == "right" else math.pi)), i)
           for i, side in ((1, "right"), (2, "left"))}
    night = render("night", 0.0, 3)
    assert first["label"]["scene"]["world"]["hdri"]["name"] == "sunset"
    assert Path(first["label"]["scene"]["world"]["hdri"]["path"]).is_file()
    bg = [(r["rgb"][r["mask"] == 0]).mean(axis=0) for r in (first, lit["right"], night)]
    assert np.abs(bg[0] - bg[1]).max() > 3 and np.abs(bg[0] - bg[2]).max() > 10  # rotation and HDRI show
    for side, r in lit.items():  # the body is brighter on the side the sun is on
        person = r["mask"] > 0
        cols = np.nonzero(person)[1]
        mid = np.median(cols)
        lum = r["rgb"].sum(axis=-1)
        left_half = lum[person & (np.arange(96)[None, :] < mid)].mean()
        right_half = lum[person & (np.arange(96)[None, :] > mid)].mean()
        assert (right_half > left_half) == (side == "right"), (side, left_half, right_half)
    assert night["rgb"][night["mask"] > 0].mean() < lit["right"]["rgb"][lit["right"]["mask"] > 0].mean()


@pytest.mark.bpy
def test_backplates_show_the_photo_where_the_mask_is_empty(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    import cv2

    from datagen.blender.scene import SampleStage

    photos = tmp_path / "photos"
    photos.mkdir()
    yy, xx = np.mgrid[0:96, 0:96]
    photo = np.stack([xx * 2.5, yy * 2.5, 128 + 60 * np.sin(xx / 7.0)], axis=-1).clip(0, 255).astype(np.uint8)
    cv2.imwrite(str(photos / "plate.png"), photo[..., ::-1])
    cfg = _config(tmp_path, kinds={"backplate": 1.0})
    cfg["background"]["images_dir"] = str(photos)
    plan = plan_sample(cfg, resolve_clips(cfg), 3, 0)
    out = tmp_path / "out"
    r = _render(cfg, plan, out, SampleStage())
    assert r["label"]["scene"]["world"]["kind"] == "backplate"
    assert r["label"]["scene"]["world"]["backplate"]["image"] == str(photos / "plate.png")
    assert not r["label"]["scene"]["floor"]
    empty = r["mask"] == 0
    # 2 px away from the body's edge (Cycles' 1.5 px pixel filter spreads coverage past the mask)
    far = cv2.erode(empty.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert 0.3 < far.mean() < 0.995 and (r["mask"] > 0).sum() > 50
    assert np.array_equal(r["rgb"][far], photo[far].astype(np.float64))  # the photo's own pixels
    assert (r["rgb"][empty] == photo[empty]).all(axis=-1).mean() > 0.95
    assert (r["depth"][empty] == 0).all()  # nothing there: depth 0
    _manifest(cfg, out, 1)
    check = run_checker(out)
    assert check.returncode == 0, check.stdout + check.stderr


@pytest.mark.bpy
def test_occluders_hide_joints(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    from datagen.blender.scene import SampleStage

    cfg = _config(tmp_path)
    plan = plan_sample(cfg, resolve_clips(cfg), 3, 0)
    out = tmp_path / "out"
    stage = SampleStage()
    clear = _render(cfg, plan, out, stage)
    plan = copy.deepcopy(plan)
    plan.update(index=1, id="00000001")
    plan["occluders"] = [{"shape": "box", "size_m": [0.5, 0.5, 0.7], "along": 0.55, "offset_m": [0.0, 0.0],
                          "yaw": 0.4, "colour": [0.4, 0.3, 0.2], "roughness": 0.6}]
    hidden = _render(cfg, plan, out, stage)
    names = hidden["label"]["joint_names"]
    pelvis = names.index("pelvis")
    assert clear["label"]["visibility"][pelvis] == 2 and hidden["label"]["visibility"][pelvis] == 1
    u, v = np.rint(hidden["label"]["joints_2d"][pelvis]).astype(int)
    z = hidden["label"]["joints_3d_cam"][pelvis][2]
    assert hidden["mask"][v, u] == 0 and 0 < hidden["depth"][v, u] < z - 0.3  # the box's surface, not the person
    occ = hidden["label"]["scene"]["occluders"]
    assert occ["count"] == 1 and occ["items"][0]["shape"] == "box"
    n_hidden = sum(a == 2 and b == 1 for a, b in zip(clear["label"]["visibility"], hidden["label"]["visibility"],
                                                     strict=True))
    assert n_hidden >= 3
    _manifest(cfg, out, 2)
    check = run_checker(out)
    assert check.returncode == 0, check.stdout + check.stderr


@pytest.mark.bpy
def test_resident_images_equal_the_file_and_survive_renders(tmp_path: Path) -> None:
    """Skins, clothes and HDRIs are decoded once: the in-memory image has the file's pixels (byte and float),
    colour space and alpha mode, keeps them through a render (Blender frees file-backed ones), is reused,
    and a missing or unreadable file is named."""
    bpy = pytest.importorskip("bpy")
    from datagen.blender import compat
    from datagen.blender.images import SOURCE_KEY, resident_image
    from datagen.blender.render_setup import setup_cycles
    from datagen.blender.worlds import hdri_path
    from datagen.core.paths import data_dir

    bpy.ops.wm.read_factory_settings(use_empty=True)
    png = next(iter(sorted((data_dir() / "bodies/makehuman/skins").rglob("*diffuse*.png"))))
    for path in (png, hdri_path("city")):
        img = resident_image(path)
        ref = bpy.data.images.load(str(path), check_existing=False)
        w, h = ref.size
        a, b = np.empty(w * h * 4, np.float32), np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(a)
        ref.pixels.foreach_get(b)
        assert tuple(img.size) == (w, h) and img.is_float == ref.is_float
        assert img.colorspace_settings.name == ref.colorspace_settings.name and img.alpha_mode == ref.alpha_mode
        np.testing.assert_array_equal(a, b)
        assert img[SOURCE_KEY] == str(Path(path).resolve()) and resident_image(path) == img  # made once
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add()
    mat = bpy.data.materials.new("m")
    compat.ensure_material_nodes(mat)
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = resident_image(png)
    file_img = bpy.data.images.load(str(png), check_existing=False)
    mat.node_tree.nodes.new("ShaderNodeTexImage").image = file_img
    bpy.context.object.data.materials.append(mat)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location = (0, 0, 3)
    scene.camera = cam
    setup_cycles(scene, samples=1, denoise=False, seed=0)
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.render.filepath = str(tmp_path / "r.png")
    file_img.pixels[0]  # loaded before the render ...
    bpy.ops.render.render(write_still=True)
    assert tex.image.has_data and not file_img.has_data  # ... freed by it; the resident one is kept
    with pytest.raises(FileNotFoundError, match=r"nope\.png"):
        resident_image(tmp_path / "nope.png")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(FileNotFoundError, match=r"bad\.png"):
        resident_image(tmp_path / "bad.png")
