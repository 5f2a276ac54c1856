"""Tests for the skeleton mappings (datagen/mocap/skeletons/*.json, datagen.mocap.skeleton), bpy-free.

Includes ORACLE (b): CMU take 01_01 as ASF/AMC and as cgspeed BVH.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from datagen import mocap
from datagen.core.paths import data_dir
from datagen.mocap import Motion, SkeletonError
from datagen.mocap.skeleton import BUILTIN_DIR

FIXTURES = Path(__file__).parent / "data" / "mocap"
MOCAP = data_dir() / "mocap"
needs_data = pytest.mark.skipif(not MOCAP.is_dir(), reason=f"shared mocap data not found at {MOCAP}")

XR16 = (
    "Head Neck LeftArm LeftForeArm LeftHand RightArm RightForeArm RightHand "
    "LeftUpLeg LeftLeg LeftFoot LeftToeBase RightUpLeg RightLeg RightFoot RightToeBase"
).split()
XR16_FROM = (
    "head neck l_shoulder l_elbow l_wrist r_shoulder r_elbow r_wrist "
    "l_hip l_knee l_ankle l_toe r_hip r_knee r_ankle r_toe"
).split()
HE15 = (
    "pelvis thorax head l_shoulder l_elbow l_wrist r_shoulder r_elbow r_wrist "
    "l_hip l_knee l_ankle r_hip r_knee r_ankle"
).split()
HE15_FROM = ["spine_upper" if n == "thorax" else n for n in HE15]  # HumanEva thorax = base of the neck

REAL = {  # file -> expected auto-detected mapping
    "cmu_bvh_mb/01_01.bvh": "cmu_bvh_mb_fairmotion",
    "cmu_bvh_mb/02_01.bvh": "cmu_bvh_mb",
    "cmu_bvh_mb/07_01.bvh": "cmu_bvh_mb",
    "cmu_bvh_mb/13_14.bvh": "cmu_bvh_mb",
    "cmu_bvh_mb/49_02.bvh": "cmu_bvh_mb",
    "cmu_bvh_mb/npybvh_example.bvh": "cmu_bvh_mb",
    "cmu_bvh_daz/martial_04.bvh": "cmu_bvh_daz",
    "cmu_bvh_daz/salsa_10.bvh": "cmu_bvh_daz",
    "cmu_asfamc/01_01.amc": "cmu_asf",
    "cmu_asfamc/07_05-walk.amc": "cmu_asf",
    "cmu_asfamc/49_08_cartwheel.amc": "cmu_asf",
}


def tiny_motion() -> Motion:
    """Hand-made 3-joint chain, one frame, rotated 90 degrees about world Z at the root."""
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    L = np.broadcast_to(np.eye(3), (1, 3, 3, 3)).copy()
    L[0, 0] = Rz
    offs = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    return Motion(
        joint_names=["root", "mid", "tip"],
        parents=np.array([-1, 0, 1]),
        offsets=offs,
        local_rotations=L,
        translations=offs[None].copy(),
        fps=30.0,
        source="tiny",
        scale=0.5,
        end_site_parents=np.array([2]),
        end_site_offsets=np.array([[0.0, 0.0, 0.5]]),
    )


def full_mapping(**over: object) -> dict:
    """A source mapping for tiny_motion() covering every canonical joint."""
    joints = {c: "root" for c in mocap.canonical_joints()}
    joints.update(over)  # type: ignore[arg-type]
    return {"kind": "source", "name": "tiny_user", "skeleton": ["root", "mid", "tip"], "joints": joints}


# ------------------------------------------------------------------ files
def test_builtin_files_load_and_cover_canonical() -> None:
    canon = mocap.canonical_joints()
    assert len(canon) == len(set(canon)) == 27
    parents = mocap.canonical_parents()
    assert parents[0] == -1 and all(0 <= p < i for i, p in enumerate(parents) if i)
    sources = mocap.list_mappings(kind="source")
    assert set(sources) >= {"cmu_bvh_mb", "cmu_bvh_mb_fairmotion", "cmu_asf", "cmu_bvh_daz"}
    assert set(mocap.list_mappings(kind="target")) >= {"xr_egopose16", "humaneva15"}
    for name in sources:
        m = mocap.load_mapping(name)
        assert isinstance(m, mocap.SourceMapping) and m.canonical_names == canon
    for p in BUILTIN_DIR.glob("*.json"):
        json.loads(p.read_text())  # strict JSON


def test_target_sets_order_and_values() -> None:
    rng = np.random.default_rng(1)
    canon = mocap.canonical_joints()
    X = rng.normal(size=(4, 2, len(canon), 3))  # any leading dims
    for target, names, src in (("xr_egopose16", XR16, XR16_FROM), ("humaneva15", HE15, HE15_FROM)):
        out_names, Y = mocap.to_target(X, target)
        assert out_names == names
        assert Y.shape == (4, 2, len(names), 3)
        np.testing.assert_array_equal(Y, X[..., [canon.index(s) for s in src], :])
    t = mocap.load_target("xr_egopose16")
    assert t.parents[t.joint_names.index("LeftForeArm")] == t.joint_names.index("LeftArm")
    with pytest.raises(SkeletonError, match=r"shape \(\.\.\., 27, 3\)"):
        mocap.to_target(X[..., :5, :], "humaneva15")


# ------------------------------------------------------------ user files
def test_user_mapping_found_in_dir_and_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = tmp_path / "skel"
    d.mkdir()
    (d / "tiny_user.json").write_text(
        json.dumps(
            full_mapping(head={"joint": "tip"}, l_wrist={"end_site": "tip"}, pelvis={"mean": ["root", "tip"]})
        )
    )
    m = tiny_motion()
    with pytest.raises(SkeletonError, match="no skeleton mapping fits"):
        mocap.detect_mapping(m)
    assert mocap.detect_mapping(m, dirs=d).name == "tiny_user"
    monkeypatch.setenv(mocap.SKELETON_DIR_ENV, str(d))
    assert mocap.detect_mapping(m).name == "tiny_user"
    names, C = mocap.to_canonical(m)
    P = m.positions()
    np.testing.assert_allclose(C[0, names.index("head")], P[0, 2])
    np.testing.assert_allclose(C[0, names.index("l_wrist")], m.end_site_positions()[0, 0])
    np.testing.assert_allclose(C[0, names.index("pelvis")], (P[0, 0] + P[0, 2]) / 2)
    # a user file shadows a built-in one of the same name
    (d / "humaneva15.json").write_text(
        json.dumps({"kind": "target", "joints": [{"name": "only_head", "from": "head"}]})
    )
    assert mocap.load_target("humaneva15").joint_names == ["only_head"]
    monkeypatch.delenv(mocap.SKELETON_DIR_ENV)
    assert mocap.load_target("humaneva15").joint_names == HE15


def test_offset_spec_rotates_with_joint(tmp_path: Path) -> None:
    # offset [1, 0, 0] (file units, file Y-up axes) on 'mid', whose world rotation is Rz(90): +x -> +y world
    p = tmp_path / "m.json"
    p.write_text(
        json.dumps(
            full_mapping(
                head={"joint": "mid", "offset": [1.0, 0.0, 0.0]},
                head_top={"end_site": "tip", "offset": [0.0, 2.0, 0.0]},
            )
        )
    )
    m = tiny_motion()
    names, C = mocap.to_canonical(m, p)
    P = m.positions()
    np.testing.assert_allclose(C[0, names.index("head")], P[0, 1] + [0.0, 0.5, 0.0], atol=1e-12)
    # file +Y (up) -> world +Z, times scale 0.5
    np.testing.assert_allclose(
        C[0, names.index("head_top")], m.end_site_positions()[0, 0] + [0, 0, 1.0], atol=1e-12
    )


def test_mapping_errors_list_joints(tmp_path: Path) -> None:
    data = full_mapping()
    for k in ("l_knee", "r_toe_tip", "neck"):
        del data["joints"][k]
    data["joints"]["tail"] = "root"
    data["joints"]["wing"] = "root"
    p = tmp_path / "broken.json"
    p.write_text(json.dumps(data))
    with pytest.raises(SkeletonError) as ei:
        mocap.load_mapping(p)
    msg = str(ei.value)
    assert str(p) in msg and "leaves canonical joints unmapped: neck, l_knee, r_toe_tip" in msg
    assert "names joints that are not canonical: tail, wing" in msg
    # referencing joints the motion lacks: all of them are listed
    p2 = tmp_path / "misfit.json"
    p2.write_text(json.dumps(full_mapping(l_knee="knee_L", r_knee="knee_R", head={"end_site": "mid"})))
    with pytest.raises(SkeletonError) as ei:
        mocap.to_canonical(tiny_motion(), p2)
    msg = str(ei.value)
    assert str(p2) in msg and "knee_L, knee_R" in msg and "end site in the motion: mid" in msg
    # malformed JSON: file and line
    p3 = tmp_path / "syntax.json"
    p3.write_text('{\n  "kind": "source",\n  "joints": {,}\n}\n')
    with pytest.raises(SkeletonError) as ei:
        mocap.load_mapping(p3)
    assert ei.value.line == 3 and str(p3) in str(ei.value)
    p4 = tmp_path / "spec.json"
    p4.write_text(json.dumps(full_mapping(head={"mean": []})))
    with pytest.raises(SkeletonError, match="non-empty list") as ei:
        mocap.load_mapping(p4)
    assert ei.value.field == "head"
    with pytest.raises(SkeletonError, match="no skeleton mapping named 'nope'"):
        mocap.load_mapping("nope")


def test_extends_and_cycles(tmp_path: Path) -> None:
    (tmp_path / "base_map.json").write_text(json.dumps(full_mapping()))
    (tmp_path / "child.json").write_text(
        json.dumps({"kind": "source", "extends": "base_map", "joints": {"head": "tip"}})
    )
    m = mocap.load_mapping("child", dirs=tmp_path)
    assert m.joints["head"][0].name == "tip" and m.joints["neck"][0].name == "root"
    assert m.skeleton == ("root", "mid", "tip")
    (tmp_path / "a.json").write_text(json.dumps({"kind": "source", "extends": "b", "joints": {}}))
    (tmp_path / "b.json").write_text(json.dumps({"kind": "source", "extends": "a", "joints": {}}))
    with pytest.raises(SkeletonError, match="cycle"):
        mocap.load_mapping("a", dirs=tmp_path)


# ------------------------------------------------------------ real data
@needs_data
@pytest.mark.parametrize("rel", sorted(REAL))
def test_detect_and_canonical_anatomy(rel: str) -> None:
    """Auto-detection picks the right naming; the canonical rest skeleton is anatomically ordered."""
    m = mocap.load(MOCAP / rel, scale="auto")
    assert mocap.detect_mapping(m).name == REAL[rel]
    rest = m.rest_pose()
    names, C = mocap.to_canonical(rest)
    c = {n: C[0, i] for i, n in enumerate(names)}
    z = {n: v[2] for n, v in c.items()}
    # up the body (Z up, metres)
    assert z["head_top"] > z["head"] > z["neck"] > z["spine_upper"] >= z["spine_mid"] > z["spine_lower"]
    assert z["spine_lower"] > z["pelvis"] > z["l_knee"] > z["l_ankle"] > z["l_toe"] - 0.02
    # left is +x (the subject faces -y in the world, i.e. +z in the Y-up file)
    for part in ("shoulder", "elbow", "wrist", "hand_tip", "hip", "knee", "ankle", "toe", "toe_tip"):
        assert c[f"l_{part}"][0] > c[f"r_{part}"][0] + 0.02, part
    assert c["l_clavicle"][0] >= c["r_clavicle"][0]  # CMU: both clavicles start at the top of the thorax
    assert c["l_toe_tip"][1] < c["l_ankle"][1]  # toes point forward (-y)
    height = z["head_top"] - min(z["l_toe_tip"], z["l_toe"])
    assert 1.3 < height < 1.8, height
    # plausible limb lengths (metres)
    assert 0.3 < np.linalg.norm(c["l_knee"] - c["l_hip"]) < 0.55
    assert 0.2 < np.linalg.norm(c["l_elbow"] - c["l_shoulder"]) < 0.4


def kabsch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t (no scale) minimising |R A + t - B| over point sets (N, 3)."""
    ca, cb = A.mean(0), B.mean(0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca


LOWER = (  # canonical joints at or below spine_mid: not affected by the MB BVH's missing thorax bone
    "pelvis spine_lower spine_mid l_hip l_knee l_ankle l_toe l_toe_tip r_hip r_knee r_ankle r_toe r_toe_tip"
).split()


@needs_data
def test_oracle_asf_amc_vs_bvh_01_01() -> None:
    """ORACLE (b): 01_01 as ASF/AMC and as cgspeed BVH give the same canonical trajectories.

    Frame correspondence (checked below): the BVH has one extra frame at the start; BVH frame 0 is a
    reference pose that is not in the AMC (root at AMC frame 1's position, zero root rotation, legs and
    arms near a T-pose); BVH frame k (k >= 1) = AMC frame number k = AMC index k - 1. After the unit
    conversion the rigid (Kabsch, no scale) alignment is the identity.

    The cgspeed MB BVH drops two ASF bone lengths: 'thorax' (Neck and both shoulders sit at Spine1) and
    'lwrist'/'rwrist' (LeftFingerBase sits at LeftHand). So the canonical joints at or below spine_mid
    agree within 2 cm (measured 0), the joints above are offset by the thorax bone (2.06488 CMU units =
    0.1166 m for subject 01), and with those two bone lengths set to zero in the ASF Motion every
    canonical joint agrees within 2 cm (measured about 5 micrometres).
    """
    amc = mocap.load(MOCAP / "cmu_asfamc" / "01_01.amc")
    bvh = mocap.load(MOCAP / "cmu_bvh_mb" / "01_01.bvh")
    assert (amc.num_frames, bvh.num_frames) == (2751, 2752)
    assert list(amc.frame_ids[:2]) == [1, 2]
    names, ca = mocap.to_canonical(amc)
    names_b, cb = mocap.to_canonical(bvh)
    assert names == names_b
    low = [names.index(n) for n in LOWER]
    sub = np.arange(0, 2751, 7)
    # frame correspondence: BVH offset 1 fits far better than 0 or 2
    errs = {o: np.abs(ca[sub][:, low] - cb[sub + o][:, low]).max() for o in (0, 1, 2)}
    assert errs[1] < 1e-3 < errs[0] and errs[1] < 1e-3 < errs[2], errs
    # BVH frame 0: the root where AMC frame 1 has it, no root rotation
    np.testing.assert_allclose(bvh.positions()[0, 0], amc.positions()[0, 0], atol=1e-4)
    np.testing.assert_allclose(bvh.local_rotations[0, 0], np.eye(3), atol=1e-12)
    cb = cb[1:]
    # rigid alignment (no scale) over all frames of the lower-body joints
    R, t = kabsch(ca[:, low].reshape(-1, 3), cb[:, low].reshape(-1, 3))
    ca_al = ca @ R.T + t
    np.testing.assert_allclose(R, np.eye(3), atol=1e-4)
    assert np.linalg.norm(t) < 1e-3
    err_low = np.linalg.norm(ca_al[:, low] - cb[:, low], axis=-1)
    assert err_low.max() < 0.02, err_low.max()
    # upper body: offset by exactly the thorax bone
    thorax_len = 2.06488 * mocap.CMU_SCALE
    up = [names.index(n) for n in ("spine_upper", "neck", "head", "head_top", "l_shoulder", "r_wrist")]
    d_up = np.linalg.norm(ca_al[:, up] - cb[:, up], axis=-1)
    np.testing.assert_allclose(d_up, thorax_len, atol=1e-3)
    # collapse the thorax and wrist bones in the ASF motion: now every canonical joint matches
    T, offs = amc.translations.copy(), amc.offsets.copy()
    for bone in ("thorax", "lwrist", "rwrist"):
        for child in amc.children(amc.joint_index(bone)):
            T[:, child] = 0.0
            offs[child] = 0.0
    collapsed = dataclasses.replace(amc, translations=T, offsets=offs)
    _, cc = mocap.to_canonical(collapsed)
    err_all = np.linalg.norm(cc @ R.T + t - cb, axis=-1)
    assert err_all.max() < 0.02, err_all.max()
    assert err_all.max() < 1e-3  # in fact the two files agree to the 4 decimals they store
    # every one of the 31 joints matches one to one (same order, ASF bone start = BVH joint)
    np.testing.assert_allclose(collapsed.positions(), bvh.positions()[1:], atol=1e-3)
    print(
        f"oracle (b): lower-body max {err_low.max() * 1000:.4f} mm, collapsed-ASF all-joint max "
        f"{err_all.max() * 1000:.4f} mm, thorax offset {thorax_len * 1000:.1f} mm"
    )


def test_detection_tie_prefers_first_directory(tmp_path: Path) -> None:
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    data = full_mapping()
    (second / "aaa_map.json").write_text(json.dumps({**data, "name": "aaa_map"}))
    (first / "zzz_map.json").write_text(json.dumps({**data, "name": "zzz_map"}))
    assert mocap.detect_mapping(tiny_motion(), dirs=[first, second]).name == "zzz_map"
    assert mocap.detect_mapping(tiny_motion(), dirs=[second, first]).name == "aaa_map"
