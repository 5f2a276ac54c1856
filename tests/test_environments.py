"""Environment scenes (scene.blend): the build script, config errors, collision-free placement with the camera
outside the furniture, joints hidden by an environment marked occluded, and the checker on a room dataset
with bpy 5.0, bpy 4.2 (run this file with .venv-bpy42 too) and the Blender 3.4 binary."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from datagen.core.paths import REPO_ROOT
from datagen.dataset.config import ConfigError, load_config
from datagen.dataset.environments import PLACEMENT_AREA, PLACEMENT_TRIES, check_blend_file
from datagen.dataset.sampling import plan_sample, resolve_clips
from tests.generate_checks import SMALL, labels, run_checker

BUILD_SCRIPT = REPO_ROOT / "blend_templates" / "build_environments.py"

ROOM = SMALL + """
[camera]
elevation_deg = [0.0, 30.0]
distance_m = [2.0, 3.5]

[scene]
blend = "room"
"""


def _config(tmp: Path, text: str, name: str = "env.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------------------------- bpy-free


def test_plans_keep_their_draws_and_add_the_placement_candidates(tmp_path: Path) -> None:
    plain = load_config(_config(tmp_path, SMALL, "plain.toml"))
    room = load_config(_config(tmp_path, ROOM.replace("[camera]\nelevation_deg = [0.0, 30.0]\n"
                                                      "distance_m = [2.0, 3.5]\n", ""), "room.toml"))
    clips = resolve_clips(plain)
    for index in range(4):
        a, b = plan_sample(plain, clips, 7, index), plan_sample(room, clips, 7, index)
        assert "scene" not in a
        scene = b.pop("scene")
        assert a == b  # stream 5 only: every other draw as it was
        assert scene["environment"] == "room" and scene["file"] is None
        assert np.array(scene["candidates"]).shape == (PLACEMENT_TRIES, 4)
        assert scene == plan_sample(room, clips, 7, index)["scene"]  # deterministic


def test_bad_scene_blend_values_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"scene.blend: .*nowhere.blend: file not found"):
        load_config(_config(tmp_path, '[scene]\nblend = "nowhere.blend"\n'))
    with pytest.raises(ConfigError, match=r"kitchen: file not found \(built-in environments: room, outdoor\)"):
        load_config(_config(tmp_path, '[scene]\nblend = "kitchen"\n'))
    (tmp_path / "fake.blend").write_text("not blender")
    with pytest.raises(ConfigError, match=r"fake.blend: not a Blender file"):
        load_config(_config(tmp_path, '[scene]\nblend = ["room", "fake.blend"]\n'))
    with pytest.raises(ConfigError, match=r"scene.blend must be"):
        load_config(_config(tmp_path, "[scene]\nblend = 3\n"))
    with pytest.raises(ConfigError, match=r"scene.blend must be"):
        load_config(_config(tmp_path, "[scene]\nblend = []\n"))
    cfg = load_config(_config(tmp_path, '[scene]\nblend = ["room", "outdoor"]\n'))
    assert cfg["scene"]["blend"] == ["room", "outdoor"]


# ----------------------------------------------------------------------------------------------- bpy


def _box(centre: tuple[float, float, float], size: tuple[float, float, float], heading: float, name: str) -> None:
    import bpy

    from datagen.blender.environment_builders import _boxes, _material

    coll = bpy.context.scene.collection
    mat = bpy.data.materials.get("TestGrey") or _material("TestGrey", (0.5, 0.5, 0.5), (0.4, 0.4, 0.4))
    _boxes(coll, name, [((0, 0, 0), size)], mat, centre, heading)


def _save_user_blend(path: Path, ring: bool = True, area: bool = True, compress: bool = False) -> Path:
    """A user's environment: a floor, (``ring``) a ring of 0.85 m high counters of radius 1.2 m around the
    origin, and (``area``) a 2 cm placement area at the origin."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    _box((0.0, 0.0, -0.05), (20.0, 20.0, 0.1), 0.0, "Floor")
    if ring:
        for k in range(12):
            a = 2 * math.pi * k / 12
            _box((1.25 * math.cos(a), 1.25 * math.sin(a), 0.425), (0.1, 0.72, 0.85), a, f"Counter{k}")
    if area:
        mesh = bpy.data.meshes.new(PLACEMENT_AREA)
        mesh.from_pydata([(-0.01, -0.01, 0), (0.01, -0.01, 0), (0.01, 0.01, 0), (-0.01, 0.01, 0)], [], [(0, 1, 2, 3)])
        bpy.context.scene.collection.objects.link(bpy.data.objects.new(PLACEMENT_AREA, mesh))
    cam = bpy.data.objects.new("UserCamera", bpy.data.cameras.new("UserCamera"))
    bpy.context.scene.collection.objects.link(cam)  # dropped on load
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False, compress=compress)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return path


@pytest.mark.bpy
def test_build_script_with_the_wheel(tmp_path: Path) -> None:
    """``python blend_templates/build_environments.py --out DIR``: the room and the outdoor ground."""
    pytest.importorskip("bpy")
    proc = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--out", str(tmp_path)], capture_output=True,
                          text=True, timeout=120, cwd=str(tmp_path), check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for name in ("room", "outdoor"):
        assert check_blend_file(tmp_path / f"{name}.blend") is None
    bad = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--out", str(tmp_path), "--names", "moon"],
                         capture_output=True, text=True, timeout=120, cwd=str(tmp_path), check=False)
    assert bad.returncode == 2 and "invalid choice: 'moon'" in bad.stderr


@pytest.mark.bpy
def test_builds_are_deterministic() -> None:
    """Two builds of each environment have the same objects, vertices and materials."""
    pytest.importorskip("bpy")
    import bpy

    from datagen.blender.environment import mesh_triangles
    from datagen.blender.environment_builders import build_environment

    for name in ("room", "outdoor"):
        builds = []
        for _ in range(2):
            bpy.ops.wm.read_factory_settings(use_empty=True)
            coll = build_environment(name)
            bpy.context.scene.collection.children.link(coll)
            objs = sorted(coll.all_objects, key=lambda o: o.name)
            meshes = [o for o in objs if o.type == "MESH"]
            verts, tris = mesh_triangles(meshes)
            builds.append(([o.name for o in objs], verts, tris, [m.active_material.name for m in meshes]))
        (n1, v1, t1, m1), (n2, v2, t2, m2) = builds
        assert n1 == n2 and m1 == m2 and np.array_equal(t1, t2) and np.array_equal(v1, v2)
        assert PLACEMENT_AREA in n1 and len(n1) > 20
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _world_bvh(obj: object) -> object:
    from mathutils.bvhtree import BVHTree

    from datagen.blender.environment import mesh_triangles

    v, t = mesh_triangles([obj])
    return BVHTree.FromPolygons([tuple(p) for p in v.tolist()], [tuple(f) for f in t.tolist()])


@pytest.mark.bpy
@pytest.mark.parametrize("env", ["room", "outdoor"])
def test_placements_are_collision_free_and_the_camera_outside_objects(tmp_path: Path, env: str) -> None:
    """Independent check over several seeds: the posed body's faces cut no environment object (floors excepted),
    the external camera is in no object's bounding box, and the pelvis is in the camera's line of sight
    or the placement says the camera fell back."""
    pytest.importorskip("bpy")
    import bpy
    from mathutils import Vector

    from datagen.blender.scene import SampleStage, camera_pose

    cfg = load_config(_config(tmp_path, ROOM.replace('blend = "room"', f'blend = "{env}"')))
    clips = resolve_clips(cfg)
    stage = SampleStage()
    positions = []
    for index in range(6):
        plan = plan_sample(cfg, clips, 11, index)
        sample = stage.build(plan)
        placement = sample.placement
        assert placement["environment"] == env and 0 <= placement["candidate"] < PLACEMENT_TRIES
        positions.append(placement["position_m"])
        objects = [o for o in stage.environments[env].objects if o.type == "MESH" and not o.hide_render]
        assert objects and all(o.pass_index == 0 for o in objects)
        body = [_world_bvh(m) for m in sample.meshes]
        pelvis = sample.joints_world[sample.joint_names.index("pelvis")]
        assert abs(pelvis[0] - placement["position_m"][0]) < 1e-6 and abs(pelvis[1] - placement["position_m"][1]) < 1e-6
        w2c = camera_pose(plan, sample)
        eye = -w2c[:3, :3].T @ w2c[:3, 3]
        for obj in objects:
            corners = np.array([tuple(c) for c in obj.bound_box])
            world = corners @ np.array(obj.matrix_world)[:3, :3].T + np.array(obj.matrix_world)[:3, 3]
            if world[:, 2].max() > 0.01:  # not the floor: the body must not cut it
                env_bvh = _world_bvh(obj)
                assert not any(b.overlap(env_bvh) for b in body), f"sample {index}: the body cuts {obj.name}"
            local = np.linalg.inv(np.array(obj.matrix_world)) @ np.array([*eye, 1.0])
            assert not np.all((local[:3] >= corners.min(0)) & (local[:3] <= corners.max(0))), \
                f"sample {index}: the camera is inside {obj.name}"
        if placement["camera_ok"]:
            d, dist = pelvis - eye, float(np.linalg.norm(pelvis - eye))
            hit = bpy.context.scene.ray_cast(bpy.context.evaluated_depsgraph_get(), Vector(eye.tolist()),
                                             Vector((d / dist).tolist()), distance=dist)
            assert not hit[0] or hit[4].name not in {o.name for o in objects}, \
                f"sample {index}: {hit[4].name} blocks the pelvis"
        assert stage.floor.hide_render  # the environment has its own floor
    assert len({tuple(np.round(p, 3)) for p in positions}) == len(positions)  # placements vary
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.bpy
def test_user_blend_checks(tmp_path: Path) -> None:
    """A .blend without the placement area is a ConfigError naming the file and the object; a compressed one
    (not readable without Blender) is refused when the worker loads it."""
    pytest.importorskip("bpy")
    from datagen.blender.environment import EnvironmentError, load_environment

    bad = _save_user_blend(tmp_path / "no_area.blend", area=False)
    with pytest.raises(ConfigError, match=rf"no_area.blend: no object named '{PLACEMENT_AREA}'"):
        load_config(_config(tmp_path, f'[scene]\nblend = "{bad}"\n'))
    packed = _save_user_blend(tmp_path / "packed.blend", area=False, compress=True)
    load_config(_config(tmp_path, '[scene]\nblend = "packed.blend"\n'))  # relative: the config's folder
    import bpy

    with pytest.raises(EnvironmentError, match=rf"packed.blend: no mesh object named '{PLACEMENT_AREA}'"):
        load_environment(bpy.context.scene, {"environment": "packed", "file": str(packed)})
    bpy.ops.wm.read_factory_settings(use_empty=True)


OCCLUDED = """
[render]
width = 96
height = 96
samples = 4
denoise = false

[motion]
clips = ["mocap/cmu_bvh_mb/02_01.bvh"]

[body]
kinds = ["mannequin"]

[camera]
hfov_deg = [60.0, 60.0]
azimuth_deg = [0.0, 0.0]
elevation_deg = [0.0, 0.0]
distance_m = [3.0, 3.0]
roll_deg = [0.0, 0.0]
target_jitter_m = 0.0

[scene]
blend = "ring.blend"
"""


@pytest.mark.bpy
def test_joints_behind_furniture_are_occluded(tmp_path: Path) -> None:
    """A body standing in a ring of 0.85 m counters seen level from 3 m: knees and ankles are hidden (1), the
    head is seen (2); the counters are no person (mask 0) and their surface is the depth; the checker passes."""
    pytest.importorskip("bpy")
    from datagen.cli.generate import main

    _save_user_blend(tmp_path / "ring.blend")
    out = tmp_path / "out"
    assert main(["--config", str(_config(tmp_path, OCCLUDED)), "--out", str(out), "--num", "3", "--seed", "4"]) == 0
    check = run_checker(out)
    assert check.returncode == 0, check.stdout + check.stderr
    for lab in labels(out).values():
        names, vis = lab["joint_names"], lab["visibility"]
        assert lab["scene"]["environment"] == "ring" and lab["scene"]["file"] == str(tmp_path / "ring.blend")
        assert lab["scene"]["camera_ok"]
        for joint in ("l_knee", "r_knee", "l_ankle", "r_ankle"):
            assert vis[names.index(joint)] == 1, (joint, vis)
        assert vis[names.index("head")] == 2
        mask = cv2.imread(str(out / lab["mask"]), cv2.IMREAD_UNCHANGED)
        from datagen.dataset.reader import read_depth

        depth = read_depth(out / lab["depth"])
        u, v = (round(x) for x in lab["joints_2d"][names.index("l_ankle")])
        assert mask[v, u] == 0 and 0 < depth[v, u] < lab["joints_3d_cam"][names.index("l_ankle")][2] - 0.5


@pytest.mark.bpy
def test_room_dataset_passes_the_checker(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    from datagen.cli.generate import main

    out = tmp_path / "out"
    assert main(["--config", str(_config(tmp_path, ROOM)), "--out", str(out), "--num", "3", "--seed", "3"]) == 0
    check = run_checker(out)
    assert check.returncode == 0, check.stdout + check.stderr
    labs = labels(out)
    assert len(labs) == 3 and all(lab["scene"]["environment"] == "room" for lab in labs.values())
    assert json.loads((out / "manifest.json").read_text())["config"]["scene"]["blend"] == "room"


# ----------------------------------------------------------------------------------------------- Blender binary


@pytest.mark.blender_binary
def test_build_script_and_room_dataset_in_blender_binary(tmp_path: Path) -> None:
    """``blender -b --python blend_templates/build_environments.py -- --out DIR``, then a room dataset rendered
    by the 3.4 binary passes the checker."""
    from datagen.core.blender_process import blender_env, run_blender
    from datagen.dataset.generate import worker_command

    proc = run_blender(BUILD_SCRIPT, ["--out", tmp_path / "built"], timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for name in ("room", "outdoor"):
        assert check_blend_file(tmp_path / "built" / f"{name}.blend") is None
    out = tmp_path / "out"
    proc = subprocess.run(worker_command(_config(tmp_path, ROOM), out, 2, 3, (0, 1)), env=blender_env(),
                          cwd=str(REPO_ROOT), capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    check = run_checker(out)
    assert check.returncode == 0, check.stdout + check.stderr
    assert all(lab["scene"]["environment"] == "room" for lab in labels(out).values())
