"""The embedded mannequin: body_model proportions (bpy-free), the Blender build (bpy), the binary and the template.

Run: ``.venv/bin/python -m pytest -q tests/test_mannequin.py`` (bpy 5.0.1 + Blender 3.4 binary) and
``.venv-bpy42/bin/python -m pytest -q -m bpy tests/test_mannequin.py`` (bpy 4.2).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from datagen.bodies import body_model as bm
from datagen.bodies.appearance import MONK_SKIN_TONES, sample_appearance, sample_skin_tone
from datagen.bodies.body_mesh import BodyMesh, build_body_mesh
from datagen.core.paths import REPO_ROOT, data_dir
from datagen.render.conversions import hex_to_linear, srgb_to_linear
from tests.script_loading import load_script

SCRIPTS = Path(__file__).parent / "blender_scripts"
BUILD_SCRIPT = REPO_ROOT / "blend_templates" / "build_mannequin.py"
BVH = data_dir() / "mocap" / "cmu_bvh_mb" / "02_01.bvh"
MIRROR = np.array([-1.0, 1.0, 1.0])


def _bvh_parents(text: str) -> dict[str, str | None]:
    """Joint -> parent from a BVH HIERARCHY, with a tiny independent parser (ROOT/JOINT/End Site/braces)."""
    parents: dict[str, str | None] = {}
    stack: list[str | None] = []
    pending: str | None = None
    hierarchy = text.split("MOTION")[0]
    for token in re.findall(r"\b(?:ROOT|JOINT)\s+\S+|End Site|[{}]", hierarchy):
        if token == "{":
            stack.append(pending)
        elif token == "}":
            stack.pop()
        elif token == "End Site":
            pending = None
        else:
            name = token.split()[1]
            parent = next((s for s in reversed(stack) if s is not None), None)
            parents[name] = parent
            pending = name
    return parents


# =========================================================================== body_model (bpy-free)


def test_joint_names_and_parents_match_cgspeed_bvh() -> None:
    if not BVH.exists():
        pytest.skip(f"{BVH} not in the data directory")
    parents = _bvh_parents(BVH.read_text(encoding="utf-8"))
    assert list(parents) == list(bm.JOINT_NAMES)
    assert parents == bm.PARENT_NAMES
    assert len(bm.JOINT_NAMES) == 31
    assert [bm.JOINT_NAMES[p] if p >= 0 else None for p in bm.PARENTS] == [parents[n] for n in bm.JOINT_NAMES]


@pytest.mark.parametrize("height", [1.4, 1.62, 1.75, 1.93, 2.1])
@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_proportions(height: float, seed: int | None) -> None:
    body = bm.make_body_model(height, seed)
    assert body.height == height
    assert abs(body.head_top[2] - height) <= 0.01 * height  # exact by construction
    assert body.joints[:, 2].min() > 0.0 and body.tails[:, 2].min() > 0.0  # nothing under the floor
    span = body.tail("LeftHandIndex1")[0] - body.tail("RightHandIndex1")[0]
    leg = body.joint("LeftUpLeg")[2]
    if seed is None:
        assert abs(span / height - 1.0) < 0.05
        assert abs(leg / height - 0.53) < 1e-9
    else:  # varied bodies stay within human ranges
        assert 0.95 < span / height < 1.10
    assert abs(leg / height - 0.53) <= 0.05 * 0.53 + 1e-12
    # anatomical order: knee between hip and ankle, elbow between shoulder and wrist, neck base above shoulders
    assert body.joint("LeftFoot")[2] < body.joint("LeftLeg")[2] < body.joint("LeftUpLeg")[2] < body.joint("Hips")[2]
    assert body.joint("LeftArm")[0] < body.joint("LeftForeArm")[0] < body.joint("LeftHand")[0]
    assert body.joint("Hips")[2] < body.joint("Spine")[2] < body.joint("Spine1")[2] < body.joint("Head")[2]
    # front is -Y (toes and thumbs point there), left is +X, T-pose arms horizontal
    assert body.tail("LeftToeBase")[1] < body.joint("LeftToeBase")[1] < body.joint("LeftFoot")[1]
    assert body.tail("LThumb")[1] < 0 and body.joint("LeftArm")[0] > 0 and body.joint("LeftUpLeg")[0] > 0
    assert body.joint("LeftArm")[2] == body.joint("LeftHand")[2] == body.tail("LeftHandIndex1")[2]


def test_segment_lengths_of_average_body() -> None:
    """Drillis & Contini fractions (Winter, Fig. 4.1) where the model uses them directly."""
    H = 1.75
    body = bm.make_body_model(H)
    j = body.joint
    assert abs((j("LeftUpLeg")[2] - j("LeftLeg")[2]) / H - 0.245) < 0.002  # thigh
    assert abs((j("LeftLeg")[2] - j("LeftFoot")[2]) / H - 0.246) < 0.002  # shank
    assert abs(j("LeftFoot")[2] / H - 0.039) < 1e-9  # ankle height
    assert abs((body.tail("LeftHandIndex1")[0] - j("LeftHand")[0]) / H - 0.108) < 1e-9  # hand
    foot = body.landmarks["heel_y"] - body.tail("LeftToeBase")[1]
    assert abs(foot / H - 0.152) < 1e-9
    assert abs(j("Spine1")[2] / H - 0.818) < 1e-9  # neck base at acromion height


@pytest.mark.parametrize("seed", [None, 3, 12345])
def test_mirror_symmetry_is_exact(seed: int | None) -> None:
    body = bm.make_body_model(1.8, seed)
    names = list(bm.JOINT_NAMES)
    for i, name in enumerate(names):
        k = names.index(bm.mirror_name(name))
        assert np.array_equal(body.joints[i], body.joints[k] * MIRROR), name
        assert np.array_equal(body.tails[i], body.tails[k] * MIRROR), name
        assert body.connected[i] == body.connected[k]
    centre = [n for n in names if bm.mirror_name(n) == n]
    assert all(body.joint(n)[0] == 0.0 for n in centre)


def test_seed_is_deterministic() -> None:
    a = bm.make_body_model(1.7, 42)
    b = bm.make_body_model(1.7, np.random.default_rng(42))
    c = bm.make_body_model(1.7, 43)
    assert np.array_equal(a.joints, b.joints) and np.array_equal(a.tails, b.tails)
    assert a.shape == b.shape and a.factors == b.factors
    assert a.seed == 42 and b.seed is None
    assert not np.array_equal(a.joints, c.joints)
    # the factors rebuild the same body (what the armature's posesynth_proportions stores)
    d = bm.make_body_model(1.7, factors=json.loads(json.dumps(a.factors)))
    assert np.array_equal(a.joints, d.joints) and a.shape == d.shape


def test_factors_stay_within_their_ranges() -> None:
    rng = np.random.default_rng(0)
    draws = [bm.sample_factors(rng) for _ in range(400)]
    for name, (limit, _std) in bm.FACTOR_SPREADS.items():
        values = np.array([d[name] for d in draws])
        assert np.all(np.abs(values - 1.0) <= limit + 1e-12), name
        assert values.std() > 0.2 * limit, name  # actually varied
    for seed in range(20):
        body = bm.make_body_model(1.75, seed)
        avg = bm.make_body_model(1.75)
        for key in ("thigh_r_top", "upper_arm_r_top", "torso_waist_hw"):
            assert abs(body.shape[key] / avg.shape[key] - 1.0) <= bm.GIRTH_LIMIT + 1e-9, key


@pytest.mark.parametrize("bad", [3.0, 1.0, 1.39, 2.11, float("nan"), float("inf"), "1.7", True, None])
def test_height_out_of_range_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="height"):
        bm.make_body_model(bad)  # type: ignore[arg-type]


def test_bad_factors_and_rng_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown proportion factors"):
        bm.make_body_model(1.75, factors={"tail": 1.0})
    with pytest.raises(ValueError, match="outside"):
        bm.make_body_model(1.75, factors={"leg": 1.5})
    with pytest.raises(TypeError, match="Generator"):
        bm.make_body_model(1.75, rng="seed")  # type: ignore[arg-type]


def test_bones_have_length_and_connect_where_child_starts_at_tail() -> None:
    body = bm.make_body_model(1.75, 5)
    lengths = np.linalg.norm(body.tails - body.joints, axis=1)
    assert lengths.min() > 0.02
    for i, p in enumerate(bm.PARENTS):
        if p >= 0:
            assert body.connected[i] == bool(np.array_equal(body.joints[i], body.tails[p]))
    connected = {n for n, c in zip(bm.JOINT_NAMES, body.connected, strict=True) if c}
    assert {"LeftUpLeg", "LeftLeg", "Spine", "Neck1", "Head", "LeftForeArm", "LeftHandIndex1"} <= connected
    # cgspeed zero offsets: these joints coincide with their parent, so they cannot connect
    for name in ("LHipJoint", "LowerBack", "Neck", "LeftShoulder", "LeftFingerBase", "LThumb"):
        assert np.array_equal(body.joint(name), body.joint(bm.PARENT_NAMES[name]))  # type: ignore[arg-type]
        assert name not in connected


def _signed_volumes(mesh: BodyMesh) -> dict[int, float]:
    v = mesh.vertices
    vols: dict[int, float] = {}
    for fc in mesh.faces:
        pid = int(mesh.part_ids[fc[0]])
        for k in range(1, len(fc) - 1):
            vols[pid] = vols.get(pid, 0.0) + float(np.dot(v[fc[0]], np.cross(v[fc[k]], v[fc[k + 1]]))) / 6.0
    return vols


@pytest.mark.parametrize("height,seed", [(1.75, None), (1.5, 8), (2.05, 9)])
def test_body_mesh(height: float, seed: int | None) -> None:
    body = bm.make_body_model(height, seed)
    mesh = build_body_mesh(body)
    V = len(mesh.vertices)
    assert 5000 <= V <= 20000
    assert mesh.weights.shape == (V, 31) and mesh.part_ids.shape == (V,)
    assert len(mesh.face_materials) == len(mesh.faces)
    assert np.abs(mesh.weights.sum(axis=1) - 1.0).max() < 1e-9 and mesh.weights.min() >= 0.0
    assert all(0 <= i < V for fc in mesh.faces for i in fc)
    z = mesh.vertices[:, 2]
    assert abs(z.min()) < 0.02 and abs(z.max() - height) < 0.01 * height
    assert sorted(set(mesh.part_ids.tolist())) == sorted(bm.PART_IDS.values())
    assert sorted(set(mesh.face_materials.tolist())) == list(range(len(bm.MATERIAL_GROUPS)))
    # closed shells with outward winding: positive volume per part; about 60-90 litres in all at 1.75 m
    vols = _signed_volumes(mesh)
    assert min(vols.values()) > 0
    assert 40.0 < sum(vols.values()) * 1000 * (1.75 / height) ** 3 < 110.0
    # the mesh is its own mirror image, and so are its weights (left bone <-> right bone)
    order = np.lexsort(mesh.vertices.T)
    mirrored = mesh.vertices * MIRROR
    morder = np.lexsort(mirrored.T)
    assert np.array_equal(mesh.vertices[order], mirrored[morder])  # exactly
    swap = [bm.JOINT_NAMES.index(bm.mirror_name(n)) for n in bm.JOINT_NAMES]
    assert np.abs(mesh.weights[order] - mesh.weights[morder][:, swap]).max() < 1e-9


def test_weights_blend_over_joints() -> None:
    body = bm.make_body_model(1.75)
    mesh = build_body_mesh(body)
    col = {n: i for i, n in enumerate(bm.JOINT_NAMES)}
    W = mesh.weights
    arm = mesh.part_ids == bm.PART_IDS["left_upper_arm"]
    elbow_x = body.joint("LeftForeArm")[0]
    near = arm & (np.abs(mesh.vertices[:, 0] - elbow_x) < 0.002)
    assert near.any()
    assert np.allclose(W[near, col["LeftArm"]], 0.5, atol=0.05) and np.allclose(W[near, col["LeftForeArm"]], 0.5,
                                                                               atol=0.05)
    mid = arm & (np.abs(mesh.vertices[:, 0] - 0.5 * (body.joint("LeftArm")[0] + elbow_x)) < 0.01)
    assert np.allclose(W[mid, col["LeftArm"]], 1.0)
    # head and feet are rigid; the hand's vertices only use hand-chain bones and the forearm
    assert np.allclose(W[mesh.part_ids == bm.PART_IDS["head"], col["Head"]], 1.0)
    hand = mesh.part_ids == bm.PART_IDS["left_hand"]
    used = {bm.JOINT_NAMES[i] for i in np.flatnonzero(W[hand].max(axis=0) > 0)}
    assert used == {"LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb"}
    # every bone drives some vertices
    assert (W.max(axis=0) > 0).all()


def test_mesh_is_deterministic_and_detail_scales() -> None:
    body = bm.make_body_model(1.75, 1)
    a, b = build_body_mesh(body), build_body_mesh(body)
    assert np.array_equal(a.vertices, b.vertices) and a.faces == b.faces and np.array_equal(a.weights, b.weights)
    coarse = build_body_mesh(body, detail=0.6)
    assert len(coarse.vertices) < 0.6 * len(a.vertices)
    with pytest.raises(ValueError, match="detail"):
        build_body_mesh(body, detail=0)


def test_skin_tones_and_appearance() -> None:
    lum = np.array([0.2126, 0.7152, 0.0722])
    lightest, darkest = (float(lum @ hex_to_linear(MONK_SKIN_TONES[i])) for i in (0, -1))
    assert lightest > 0.8 and darkest < 0.03
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(300):
        rgb, t = sample_skin_tone(rng)
        y = float(lum @ np.array(rgb))
        assert 0.0 <= t <= 1.0
        assert darkest * 0.9 <= y <= lightest * 1.1
        assert rgb[0] >= rgb[2]  # skin is warm: red above blue
        seen.append(y)
    assert max(seen) > 0.5 * lightest and min(seen) < 3 * darkest  # the whole range is drawn
    a, b, c = sample_appearance(3), sample_appearance(3), sample_appearance(4)
    assert a == b and a != c
    assert set(a.colours) == set(bm.MATERIAL_GROUPS) == set(a.roughness)
    assert all(0.0 <= x <= 1.0 for rgb in a.colours.values() for x in rgb)
    # the same int seed gives the body and its appearance independent streams
    assert sample_appearance(3).skin_tone_t != float(np.random.default_rng(3).uniform())
    assert srgb_to_linear((1.0, 0.5, 0.0)) == pytest.approx((1.0, 0.21404, 0.0), abs=1e-5)


def test_mirror_name() -> None:
    assert bm.mirror_name("LeftHandIndex1") == "RightHandIndex1"
    assert bm.mirror_name("RThumb") == "LThumb" and bm.mirror_name("LHipJoint") == "RHipJoint"
    assert bm.mirror_name("left_foot") == "right_foot" and bm.mirror_name("Spine1") == "Spine1"


# =========================================================================== Blender (bpy wheel)


def _load_build_script() -> ModuleType:
    return load_script(BUILD_SCRIPT)


@pytest.mark.bpy
def test_mannequin_in_this_bpy() -> None:
    pytest.importorskip("bpy")
    from tests.blender_scripts.mannequin_check import assert_mannequin_checks, run_mannequin_checks

    out = run_mannequin_checks(height=1.68, seed=7)
    assert_mannequin_checks(out)
    out_avg = run_mannequin_checks(height=1.9, seed=None)
    assert_mannequin_checks(out_avg)


@pytest.mark.bpy
def test_build_script_writes_a_blend_that_reopens(tmp_path: Path) -> None:
    bpy = pytest.importorskip("bpy")
    from tests.blender_scripts.mannequin_check import assert_blend_checks, check_blend

    out = tmp_path / "sub" / "mannequin.blend"
    written = _load_build_script().main(["--out", str(out), "--height", "1.81", "--seed", "5"])
    assert written == out.resolve() and out.is_file()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert "Mannequin" not in bpy.data.objects
    result = check_blend(str(out))
    assert_blend_checks(result, height=1.81, seed=5)
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.bpy
def test_build_script_cli_with_the_wheel(tmp_path: Path) -> None:
    """``python blend_templates/build_mannequin.py --out FILE.blend`` with this environment's bpy wheel."""
    pytest.importorskip("bpy")
    out = tmp_path / "m.blend"
    proc = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--out", str(out)], capture_output=True, text=True,
                          timeout=120, cwd=str(tmp_path), check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert out.is_file() and out.stat().st_size > 100_000
    bad = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--out", str(tmp_path / "x.txt")],
                         capture_output=True, text=True, timeout=120, cwd=str(tmp_path), check=False)
    assert bad.returncode != 0 and ".blend" in bad.stderr


# =========================================================================== Blender binary (3.4)


@pytest.mark.blender_binary
def test_mannequin_in_blender_binary(tmp_path: Path) -> None:
    from datagen.core.blender_process import run_blender
    from tests.blender_scripts.mannequin_check import assert_mannequin_checks

    out = tmp_path / "mannequin.json"
    proc = run_blender(SCRIPTS / "mannequin_check.py", ["--out", out, "--height", "1.68", "--seed", "7"], timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["version"][:2] == [3, 4], result["version"]  # the Debian bookworm binary
    assert_mannequin_checks(result)


@pytest.mark.blender_binary
def test_build_script_in_blender_binary(tmp_path: Path) -> None:
    """``blender -b --python blend_templates/build_mannequin.py -- --out FILE.blend``, then reopen the file."""
    from datagen.core.blender_process import run_blender
    from tests.blender_scripts.mannequin_check import assert_blend_checks

    blend = tmp_path / "template.blend"
    proc = run_blender(BUILD_SCRIPT, ["--out", blend, "--height", "1.62", "--seed", "3"], timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert blend.is_file()
    out = tmp_path / "blend.json"
    proc = run_blender(SCRIPTS / "mannequin_check.py", ["--out", out, "--blend", blend], timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["version"][:2] == [3, 4]
    assert_blend_checks(result, height=1.62, seed=3)
