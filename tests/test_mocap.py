"""Tests for datagen.mocap (bpy-free): BVH and ASF/AMC readers, forward kinematics, errors, CLI.

Expected values are computed independently here: Euler angles with
scipy.spatial.transform.Rotation and a per-frame forward-kinematics loop,
then the Y-up -> Z-up map (x, y, z) -> (x, -z, y).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datagen import mocap
from datagen.core.paths import REPO_ROOT, data_dir
from datagen.mocap import CMU_SCALE, MocapError

FIXTURES = Path(__file__).parent / "data" / "mocap"
MOCAP = data_dir() / "mocap"
needs_data = pytest.mark.skipif(not MOCAP.is_dir(), reason=f"shared mocap data not found at {MOCAP}")


def to_world(v: np.ndarray) -> np.ndarray:
    """Independent Y-up -> Z-up map: (x, y, z) -> (x, -z, y)."""
    v = np.asarray(v, float)
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)


# --------------------------------------------------------------------- BVH writer for tests
@dataclasses.dataclass
class J:
    name: str
    parent: int
    offset: tuple[float, float, float]
    channels: list[str]
    end: tuple[float, float, float] | None = None


def bvh_text(
    joints: list[J], frames: np.ndarray, frame_time: float = 1 / 30, nl: str = "\n", ind: str = "\t"
) -> str:
    kids: dict[int, list[int]] = {}
    for i, j in enumerate(joints):
        kids.setdefault(j.parent, []).append(i)
    out = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        j = joints[i]
        pad = ind * depth
        out.append(f"{pad}{'ROOT' if j.parent < 0 else 'JOINT'} {j.name}")
        out.append(f"{pad}{{")
        out.append(f"{pad}{ind}OFFSET {j.offset[0]} {j.offset[1]} {j.offset[2]}")
        out.append(f"{pad}{ind}CHANNELS {len(j.channels)} {' '.join(j.channels)}")
        for k in kids.get(i, []):
            emit(k, depth + 1)
        if j.end is not None:
            out.extend([f"{pad}{ind}End Site", f"{pad}{ind}{{"])
            out.append(f"{pad}{ind * 2}OFFSET {j.end[0]} {j.end[1]} {j.end[2]}")
            out.append(f"{pad}{ind}}}")
        out.append(f"{pad}}}")

    for r in kids[-1]:
        emit(r, 0)
    out += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in frames]
    return nl.join(out) + nl


def expected_bvh_fk(joints: list[J], frames: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame FK with scipy Euler angles (intrinsic, channel order): world (F,J,3) and ends (F,E,3)."""
    F = len(frames)
    P = np.zeros((F, len(joints), 3))
    ends = []
    for f in range(F):
        col = 0
        G = [None] * len(joints)
        for i, j in enumerate(joints):
            rot_axes, rot_vals, pos = "", [], {}
            for c in j.channels:
                v = frames[f, col]
                col += 1
                if c.endswith("rotation"):
                    rot_axes += c[0].upper()
                    rot_vals.append(v)
                else:
                    pos["xyz".index(c[0].lower())] = v
            R = Rotation.from_euler(rot_axes, rot_vals, degrees=True).as_matrix() if rot_axes else np.eye(3)
            t = np.array([pos.get(k, 0.0) for k in range(3)]) if pos else np.array(j.offset, float)
            if j.parent < 0:
                G[i], P[f, i] = R, t
            else:
                G[i] = G[j.parent] @ R
                P[f, i] = P[f, j.parent] + G[j.parent] @ t
        ends.append([P[f, i] + G[i] @ np.array(j.end) for i, j in enumerate(joints) if j.end is not None])
    return to_world(P) * scale, to_world(np.array(ends)) * scale


ORDERS_SKELETON = [
    J("root", -1, (0, 0, 0), ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]),
    J("a_xyz", 0, (1.0, 2.0, 0.5), ["Xrotation", "Yrotation", "Zrotation"]),
    J("b_zxy", 1, (0.0, 3.0, -1.0), ["Zrotation", "Xrotation", "Yrotation"], end=(0.5, 1.0, 0.0)),
    J("c_yzx", 0, (-2.0, -1.0, 0.3), ["Yrotation", "Zrotation", "Xrotation"]),
    J("d_pos", 3, (0.0, -4.0, 0.0), ["Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation"]),
    J("e_one", 4, (0.0, -2.0, 1.0), ["Xrotation"], end=(0.0, 0.0, 2.0)),
    J("f_none", 0, (0.0, 5.0, 0.0), [], end=(0.0, 1.0, 0.0)),
]


def random_frames(joints: list[J], n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cols = []
    for j in joints:
        for c in j.channels:
            cols.append(rng.uniform(-170, 170, n) if c.endswith("rotation") else rng.uniform(-5, 5, n))
    return np.round(np.stack(cols, axis=1), 6)  # the BVH text holds 6 decimals


def write(tmp_path: Path, name: str, text: str, newline: str = "") -> Path:
    p = tmp_path / name
    with open(p, "w", newline=newline) as fh:
        fh.write(text)
    return p


# --------------------------------------------------------------------------- BVH
def test_channel_orders_match_scipy(tmp_path: Path) -> None:
    frames = random_frames(ORDERS_SKELETON, 6)
    p = write(tmp_path, "orders.bvh", bvh_text(ORDERS_SKELETON, frames))
    m = mocap.load(p, scale=0.5)
    exp_p, exp_e = expected_bvh_fk(ORDERS_SKELETON, frames, 0.5)
    assert m.joint_names == [j.name for j in ORDERS_SKELETON]
    assert list(m.parents) == [j.parent for j in ORDERS_SKELETON]
    np.testing.assert_allclose(m.positions(), exp_p, atol=1e-9)
    np.testing.assert_allclose(m.end_site_positions(), exp_e, atol=1e-9)
    assert m.end_site_names == ["b_zxy_end", "e_one_end", "f_none_end"]
    # local rotations are scipy's, expressed in the Z-up world basis
    A = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    R_src = Rotation.from_euler("ZXY", frames[:, 3:6], degrees=True).as_matrix()
    np.testing.assert_allclose(m.local_rotations[:, 0], A @ R_src @ A.T, atol=1e-12)
    R_src = Rotation.from_euler("ZXY", frames[:, 9:12], degrees=True).as_matrix()
    np.testing.assert_allclose(m.local_rotations[:, 2], A @ R_src @ A.T, atol=1e-12)
    assert m.fps == 30.0 and m.num_frames == 6


def test_channel_order_matters(tmp_path: Path) -> None:
    """Same numbers under XYZ and ZXY orders give different poses (order is not ignored)."""
    base = [
        J("r", -1, (0, 0, 0), ["Xrotation", "Yrotation", "Zrotation"]),
        J("c", 0, (0, 1, 0), [], end=(1, 0, 0)),
    ]
    other = [
        J("r", -1, (0, 0, 0), ["Zrotation", "Xrotation", "Yrotation"]),
        J("c", 0, (0, 1, 0), [], end=(1, 0, 0)),
    ]
    fr = np.array([[30.0, 40.0, 50.0]])
    m1 = mocap.load(write(tmp_path, "a.bvh", bvh_text(base, fr)), scale=1.0)
    m2 = mocap.load(write(tmp_path, "b.bvh", bvh_text(other, fr)), scale=1.0)
    # XYZ file: X=30, Y=40, Z=50 -> Rx(30) Ry(40) Rz(50); ZXY file: Z=30, X=40, Y=50 -> Rz(30) Rx(40) Ry(50)
    r1 = Rotation.from_euler("XYZ", [30, 40, 50], degrees=True).as_matrix()
    r2 = Rotation.from_euler("ZXY", [30, 40, 50], degrees=True).as_matrix()
    np.testing.assert_allclose(m1.positions()[0, 1], to_world(r1 @ [0, 1, 0]), atol=1e-12)
    np.testing.assert_allclose(m2.positions()[0, 1], to_world(r2 @ [0, 1, 0]), atol=1e-12)
    assert np.linalg.norm(m1.positions()[0, 1] - m2.positions()[0, 1]) > 0.1


def test_fixture_names_positions_and_end_sites() -> None:
    m = mocap.load(FIXTURES / "tiny_robot.bvh", scale=1.0)
    assert m.joint_names == ["base", "arm_upper", "slider", "leg"]  # spaces joined with "_" (as Blender)
    assert list(m.parents) == [-1, 0, 1, 0]
    assert m.fps == 25.0 and m.num_frames == 3 and m.duration == pytest.approx(0.12)
    P = m.positions()
    # frame 1 is all-zero rotations: the root at (0, 20, 0) src -> (0, 0, 20) world
    np.testing.assert_allclose(P[1, 0], [0, 0, 20])
    np.testing.assert_allclose(P[1, 1], [0, 0, 30])
    # slider has position channels (0, 8, 0) in frame 1, replacing its OFFSET (Blender semantics)
    np.testing.assert_allclose(P[1, 2], [0, 0, 38])
    np.testing.assert_allclose(m.end_site_positions()[1], [[0, -5, 38], [2, 0, 7]])
    # frame 0: slider channels Zrotation=90, position (0, 9, 1), in the arm's frame
    G = m.global_rotations()
    np.testing.assert_allclose(P[0, 2], P[0, 1] + G[0, 1] @ to_world([0.0, 9.0, 1.0]), atol=1e-12)
    # ... and its end site is rotated by the slider's own 90 degrees about source Z
    R_slider = Rotation.from_euler("Z", 90, degrees=True).as_matrix()
    A = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    np.testing.assert_allclose(
        m.end_site_positions()[0, 0], P[0, 2] + G[0, 1] @ A @ R_slider @ [0.0, 0.0, 5.0], atol=1e-12
    )


def test_rotations_are_orthonormal_and_fk_consistent() -> None:
    m = mocap.load(FIXTURES / "tiny_robot.bvh")
    G = m.global_rotations()
    np.testing.assert_allclose(G @ np.swapaxes(G, -1, -2), np.broadcast_to(np.eye(3), G.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(G), 1.0, atol=1e-12)
    P = m.positions()
    np.testing.assert_allclose(P[:, 3] - P[:, 0], np.einsum("fab,b->fa", G[:, 0], m.offsets[3]), atol=1e-12)
    assert not P.flags.writeable


def test_crlf_tabs_spaces_identical(tmp_path: Path) -> None:
    frames = random_frames(ORDERS_SKELETON, 4, seed=3)
    lf = mocap.load(write(tmp_path, "lf.bvh", bvh_text(ORDERS_SKELETON, frames)))
    crlf_path = write(tmp_path, "crlf.bvh", bvh_text(ORDERS_SKELETON, frames, nl="\r\n", ind="  "))
    assert b"\r\n" in crlf_path.read_bytes()
    crlf = mocap.load(crlf_path)
    cr = mocap.load(write(tmp_path, "cr.bvh", bvh_text(ORDERS_SKELETON, frames, nl="\r", ind="    ")))
    for other in (crlf, cr):
        assert other.joint_names == lf.joint_names
        np.testing.assert_array_equal(other.positions(), lf.positions())
        np.testing.assert_array_equal(other.end_site_positions(), lf.end_site_positions())


def test_scale_default_override_and_auto(tmp_path: Path) -> None:
    p = FIXTURES / "tiny_robot.bvh"
    m_cmu = mocap.load(p)
    m_1 = mocap.load(p, scale=1.0)
    assert m_cmu.scale == pytest.approx(0.0254 / 0.45) == CMU_SCALE
    np.testing.assert_allclose(m_cmu.positions(), m_1.positions() * CMU_SCALE)
    assert mocap.load(p, scale="cm").scale == 0.01
    with pytest.raises(MocapError, match="unknown scale"):
        mocap.load(p, scale="furlong")


def test_slice_and_duration() -> None:
    m = mocap.load(FIXTURES / "tiny_robot.bvh")
    s = m.slice(1, None, 1)
    assert s.num_frames == 2 and list(s.frame_ids) == [1, 2]
    np.testing.assert_array_equal(s.positions(), m.positions()[1:])
    s2 = m.slice(0, 3, 2)
    assert s2.num_frames == 2 and s2.fps == pytest.approx(12.5) and list(s2.frame_ids) == [0, 2]
    np.testing.assert_array_equal(s2.positions(), m.positions()[::2])
    assert m.duration == pytest.approx(3 / 25)


# ----------------------------------------------------------------- BVH bad input
GOOD = (FIXTURES / "tiny_robot.bvh").read_text()
GOOD_LINES = GOOD.splitlines()
FIRST_FRAME_LINE = GOOD_LINES.index("MOTION") + 4  # 1-based number of the first frame line


def bad_case(tmp_path: Path, text: str) -> tuple[Path, MocapError]:
    p = write(tmp_path, "bad.bvh", text)
    with pytest.raises(MocapError) as ei:
        mocap.load(p)
    assert str(p) in str(ei.value), str(ei.value)
    assert "Traceback" not in str(ei.value)
    return p, ei.value


def replace_line(lineno: int, new: str) -> str:
    lines = list(GOOD_LINES)
    lines[lineno - 1] = new
    return "\n".join(lines) + "\n"


def test_bad_truncated_fewer_frames(tmp_path: Path) -> None:
    text = "\n".join(GOOD_LINES[:-1]) + "\n"  # declares 3 frames, has 2
    _, e = bad_case(tmp_path, text)
    assert "truncated" in str(e) and "Frames: 3" in str(e) and "2 frame lines" in str(e)
    assert e.line == FIRST_FRAME_LINE + 2


def test_bad_truncated_mid_line(tmp_path: Path) -> None:
    text = "\n".join(GOOD_LINES[:-1]) + "\n" + GOOD_LINES[-1][:20]
    _, e = bad_case(tmp_path, text)
    assert e.line == FIRST_FRAME_LINE + 2 and f"line {FIRST_FRAME_LINE + 2}" in str(e)
    assert "values, expected 15" in str(e) and "truncated" in str(e)


def test_bad_wrong_channel_count(tmp_path: Path) -> None:
    ln = FIRST_FRAME_LINE + 1
    _, e = bad_case(tmp_path, replace_line(ln, GOOD_LINES[ln - 1] + " 7.0"))
    assert e.line == ln and f"line {ln}" in str(e) and "16 values, expected 15" in str(e)


def test_bad_non_numeric(tmp_path: Path) -> None:
    ln = FIRST_FRAME_LINE + 2
    _, e = bad_case(tmp_path, replace_line(ln, GOOD_LINES[ln - 1].replace("33.0", "3x3")))
    assert e.line == ln and "'3x3'" in str(e) and "not a number" in str(e)


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf"])
def test_bad_nan(tmp_path: Path, bad: str) -> None:
    ln = FIRST_FRAME_LINE
    _, e = bad_case(tmp_path, replace_line(ln, GOOD_LINES[ln - 1].replace("45.0", bad)))
    assert e.line == ln and "not finite" in str(e)


def test_bad_missing_hierarchy(tmp_path: Path) -> None:
    _, e = bad_case(tmp_path, GOOD.replace("HIERARCHY", "HIERARCHIE"))
    assert e.line == 1 and "HIERARCHY" in str(e)


def test_bad_missing_motion(tmp_path: Path) -> None:
    cut = GOOD_LINES.index("MOTION")
    _, e = bad_case(tmp_path, "\n".join(GOOD_LINES[:cut]) + "\n")
    assert "no MOTION section" in str(e)


def test_bad_unknown_channel(tmp_path: Path) -> None:
    ln = next(i for i, s in enumerate(GOOD_LINES, 1) if "Zrotation Xposition" in s)
    _, e = bad_case(tmp_path, replace_line(ln, GOOD_LINES[ln - 1].replace("Xposition", "Wposition")))
    assert e.line == ln and "unknown channel 'Wposition'" in str(e) and "slider" in str(e)


def test_bad_channels_count_word(tmp_path: Path) -> None:
    ln = next(i for i, s in enumerate(GOOD_LINES, 1) if "CHANNELS 2" in s)
    _, e = bad_case(tmp_path, replace_line(ln, GOOD_LINES[ln - 1].replace("CHANNELS 2", "CHANNELS 3")))
    assert e.line == ln + 1 and "unknown channel" in str(e)  # 3rd channel name is 'End' on the next line


def test_bad_extra_frames_and_header(tmp_path: Path) -> None:
    _, e = bad_case(tmp_path, GOOD + GOOD_LINES[-1] + "\n")
    assert e.line == FIRST_FRAME_LINE + 3 and "declared" in str(e)
    _, e = bad_case(tmp_path, GOOD.replace("Frames: 3", "Frames: three"))
    assert e.line == FIRST_FRAME_LINE - 2 and "three" in str(e)
    _, e = bad_case(tmp_path, GOOD.replace("Frame Time: 0.04", "Frame Time: 0"))
    assert e.line == FIRST_FRAME_LINE - 1
    ln = GOOD_LINES.index("MOTION")  # drop the last closing brace of the hierarchy
    _, e = bad_case(tmp_path, "\n".join(GOOD_LINES[: ln - 1] + GOOD_LINES[ln:]) + "\n")
    assert "not closed" in str(e)
    _, e = bad_case(tmp_path, GOOD.replace("OFFSET 2.0 -1.0 0.0", "OFFSET 2.0 -1.0 zero"))
    assert "'zero'" in str(e) and e.line == next(
        i for i, s in enumerate(GOOD_LINES, 1) if "2.0 -1.0 0.0" in s
    )


def test_bad_empty_and_missing_file(tmp_path: Path) -> None:
    _, e = bad_case(tmp_path, "")
    assert "empty" in str(e)
    _, e = bad_case(tmp_path, "  \n\n")
    assert "empty" in str(e)
    missing = tmp_path / "nope.bvh"
    with pytest.raises(MocapError, match="not found") as ei:
        mocap.load(missing)
    assert str(missing) in str(ei.value)
    with pytest.raises(MocapError, match="unknown motion file type"):
        mocap.load(write(tmp_path, "x.fbx", "data"))
    assert issubclass(MocapError, ValueError)


# ---------------------------------------------------------------------- ASF/AMC
def expected_asf_fk() -> tuple[np.ndarray, np.ndarray]:
    """Independent FK for tests/data/mocap/03.asf + 03_01-test.amc (scipy, extrinsic = first listed first)."""
    bones = {  # name: parent, direction, length, axis, dof
        "spine": ("root", [0, 1, 0], 4.0, [0, 0, 10], "xyz"),
        "arm": ("spine", [1, 0, 0], 3.0, [20, -30, 45], "zx"),
        "hipbone": ("root", [0.6, -0.8, 0], 2.5, [0, 0, 0], ""),
        "shin": ("hipbone", [0, -1, 0], 5.0, [0, 15, 0], "x"),
    }
    amc = [
        {"root": [1.0, 17.0, -2.0, 10.0, -20.0, 5.0], "spine": [5, 10, -15], "arm": [30, -45], "shin": [60]},
        {"root": [1.5, 17.5, -2.5, 0.0, 90.0, 0.0], "spine": [0, 0, 0], "arm": [-10, 20], "shin": [0]},
    ]
    order = ["root", "spine", "arm", "hipbone", "shin"]
    P = np.zeros((2, 5, 3))
    ends = np.zeros((2, 2, 3))
    for f, fr in enumerate(amc):
        G = {"root": Rotation.from_euler("xyz", fr["root"][3:], degrees=True).as_matrix()}
        start = {"root": np.array(fr["root"][:3])}
        end = {"root": start["root"]}
        for b in order[1:]:
            par, d, length, axis, dof = bones[b]
            C = Rotation.from_euler("xyz", axis, degrees=True).as_matrix()
            M = Rotation.from_euler(dof, fr[b], degrees=True).as_matrix() if dof else np.eye(3)
            G[b] = G[par] @ C @ M @ C.T
            start[b] = end[par]
            end[b] = start[b] + G[b] @ (np.array(d) / np.linalg.norm(d) * length)
        P[f] = [start[b] for b in order]
        ends[f] = [end["arm"], end["shin"]]
    s = 0.0254 / 0.45
    return to_world(P) * s, to_world(ends) * s


def test_asf_amc_fk_matches_independent() -> None:
    m = mocap.load(FIXTURES / "03_01-test.amc")  # finds 03.asf next to it
    assert m.format == "asf/amc"
    assert m.joint_names == ["root", "spine", "arm", "hipbone", "shin"]
    assert list(m.parents) == [-1, 0, 1, 0, 3]
    assert list(m.frame_ids) == [1, 2] and m.fps == 120.0
    assert m.end_site_names == ["arm_end", "shin_end"]
    P, E = expected_asf_fk()
    np.testing.assert_allclose(m.positions(), P, atol=1e-12)
    np.testing.assert_allclose(m.end_site_positions(), E, atol=1e-12)
    # same through load(asf, amc=...) and load(amc, asf=...)
    m2 = mocap.load(FIXTURES / "03.asf", amc=FIXTURES / "03_01-test.amc")
    m3 = mocap.load(FIXTURES / "03_01-test.amc", asf=FIXTURES / "03.asf")
    np.testing.assert_array_equal(m2.positions(), m.positions())
    np.testing.assert_array_equal(m3.positions(), m.positions())
    rest = mocap.load(FIXTURES / "03.asf")
    assert rest.num_frames == 1 and rest.format == "asf"
    np.testing.assert_allclose(rest.positions()[0], rest.rest_positions(), atol=1e-12)


def test_find_asf_rules(tmp_path: Path) -> None:
    for n in ["07-walk.asf", "49.asf", "490.asf", "131-dance.asf", "135-martialArts.asf", "135_other.asf"]:
        (tmp_path / n).write_text("x")
    f = mocap.find_asf
    assert f(tmp_path / "07_05-walk.amc").name == "07-walk.asf"
    assert f(tmp_path / "49_08_cartwheel.amc").name == "49.asf"  # exact name wins, 490.asf never matches
    assert f(tmp_path / "131_04-dance.amc").name == "131-dance.asf"
    with pytest.raises(MocapError, match="several ASF candidates") as ei:
        f(tmp_path / "135_06-martialArts.amc")
    assert "135-martialArts.asf" in str(ei.value) and "135_other.asf" in str(ei.value)
    (tmp_path / "07.asf").write_text("x")
    assert f(tmp_path / "07_05-walk.amc").name == "07.asf"  # exact subject name preferred
    with pytest.raises(MocapError, match=r"no ASF skeleton found.*50\.asf") as ei:
        f(tmp_path / "50_01.amc")
    assert str(tmp_path / "50_01.amc") in str(ei.value)


AMC_GOOD = (FIXTURES / "03_01-test.amc").read_text().splitlines()


def amc_case(tmp_path: Path, lines: list[str]) -> MocapError:
    (tmp_path / "03.asf").write_text((FIXTURES / "03.asf").read_text())
    p = tmp_path / "03_01-bad.amc"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(MocapError) as ei:
        mocap.load(p)
    assert str(p) in str(ei.value)
    return ei.value


def amc_line(prefix: str, nth: int = 0) -> int:
    return [i for i, s in enumerate(AMC_GOOD) if s.startswith(prefix)][nth]


def test_amc_unknown_bone(tmp_path: Path) -> None:
    lines = list(AMC_GOOD)
    i = amc_line("arm", 1)
    lines[i] = lines[i].replace("arm", "lhumerus")
    e = amc_case(tmp_path, lines)
    assert e.line == i + 1 and "'lhumerus'" in str(e) and "03.asf" in str(e)


def test_amc_wrong_value_count(tmp_path: Path) -> None:
    lines = list(AMC_GOOD)
    i = amc_line("arm")
    lines[i] = "arm 30.0 -45.0 1.0"
    e = amc_case(tmp_path, lines)
    assert e.line == i + 1 and "3 values, expected 2 (rz rx)" in str(e)
    lines = list(AMC_GOOD)
    i = amc_line("root", 1)
    lines[i] = "root 1 2 3"
    e = amc_case(tmp_path, lines)
    assert e.line == i + 1 and "expected 6" in str(e)


def test_amc_bad_numbers_and_missing_bone(tmp_path: Path) -> None:
    lines = list(AMC_GOOD)
    i = amc_line("shin", 1)
    lines[i] = "shin abc"
    e = amc_case(tmp_path, lines)
    assert e.line == i + 1 and "'abc'" in str(e)
    lines[i] = "shin nan"
    e = amc_case(tmp_path, lines)
    assert e.line == i + 1 and "not finite" in str(e)
    lines = [s for k, s in enumerate(AMC_GOOD) if k != amc_line("spine", 1)]
    e = amc_case(tmp_path, lines)
    assert "'spine' is missing in frame 2" in str(e)
    e = amc_case(tmp_path, ["# only a comment", ":DEGREES"])
    assert "no frames" in str(e)


def test_asf_errors(tmp_path: Path) -> None:
    text = (FIXTURES / "03.asf").read_text().splitlines()
    i = next(k for k, s in enumerate(text) if "direction 1 0 0" in s)
    bad = text[:i] + text[i + 1 :]
    p = tmp_path / "bad.asf"
    p.write_text("\n".join(bad))
    with pytest.raises(MocapError, match="has no 'direction'") as ei:
        mocap.load(p)
    assert str(p) in str(ei.value) and ei.value.field == "direction" and ei.value.line is not None
    bad = [s.replace("dof rz rx", "dof rz rw") for s in text]
    p.write_text("\n".join(bad))
    with pytest.raises(MocapError, match="unsupported dof 'rw'") as ei:
        mocap.load(p)
    assert ei.value.line == next(k for k, s in enumerate(text, 1) if "dof rz rx" in s)
    bad = [s.replace("hipbone shin", "hipbone tibia") for s in text]
    p.write_text("\n".join(bad))
    with pytest.raises(MocapError, match="unknown bone 'tibia'"):
        mocap.load(p)


# --------------------------------------------------------------------- real data
@needs_data
def test_real_bvh_shape() -> None:
    path = MOCAP / "cmu_bvh_mb" / "01_01.bvh"  # its parse time: benchmarks/estimator_speed.py
    m = mocap.load(path)
    P = m.positions()
    assert P.shape == (2752, 31, 3) and m.fps == 120.0
    assert m.duration == pytest.approx(2752 / 120)
    assert m.joint_names[:3] == ["Hips", "LHipJoint", "LeftUpLeg"] and "LFingers" in m.joint_names
    # frame 0 root: BVH (9.3722, 17.8693, -17.3198) CMU units -> world (x, -z, y) metres
    np.testing.assert_allclose(P[0, 0], np.array([9.3722, 17.3198, 17.8693]) * CMU_SCALE, atol=1e-9)
    # a standing person: head top about 1.5 m above the toes in the reference frame 0, Z is up
    E = m.end_site_positions()
    head_top = E[0, m.end_site_names.index("Head_end"), 2]
    toe = E[0, m.end_site_names.index("LeftToeBase_end"), 2]
    assert 1.3 < head_top - toe < 1.8


@needs_data
def test_scale_auto_on_real_files() -> None:
    assert mocap.load(MOCAP / "cmu_bvh_daz" / "salsa_10.bvh", scale="auto").scale == 0.01
    assert mocap.load(MOCAP / "cmu_bvh_mb" / "07_01.bvh", scale="auto").scale == CMU_SCALE
    assert mocap.load(MOCAP / "cmu_asfamc" / "09_06-run.amc", scale="auto").scale == CMU_SCALE


# --------------------------------------------------------------------------- CLI
def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "datagen.mocap", *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_cli_info_fixture_without_mapping() -> None:
    r = run_cli("info", str(FIXTURES / "tiny_robot.bvh"), "--scale", "1")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "joints: 4" in out and "frames: 3" in out and "fps: 25" in out and "duration: 0.120 s" in out
    assert "arm_upper  parent base" in out and "base  (root)" in out and "leg  parent base" in out
    assert "mapping: none" in out
    # no mapping: 95th percentile of the vertical extent of joints and end sites
    m = mocap.load(FIXTURES / "tiny_robot.bvh", scale=1.0)
    P = m.positions(end_sites=True)
    exp = np.percentile(P[..., 2].max(1) - P[..., 2].min(1), 95)
    assert f"standing height: {exp:.3f} m" in out


def test_cli_info_json_with_mapping() -> None:
    r = run_cli("info", str(FIXTURES / "03_01-test.amc"), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["frames"] == 2 and info["fps"] == 120.0 and len(info["joints"]) == 5
    assert info["joints"][2] == {"index": 2, "name": "arm", "parent": "spine"}
    assert info["mapping"] is None


@needs_data
def test_cli_info_real_with_and_without_mapping_option() -> None:
    path = str(MOCAP / "cmu_bvh_mb" / "npybvh_example.bvh")
    r = run_cli("info", path)
    assert r.returncode == 0, r.stderr
    assert "joints: 31" in r.stdout and "frames: 75" in r.stdout and "fps: 120" in r.stdout
    assert "duration: 0.625 s" in r.stdout and "mapping: cmu_bvh_mb (auto-detected)" in r.stdout
    h = float(r.stdout.split("standing height: ")[1].split()[0])
    assert 1.2 < h < 1.8
    r2 = run_cli("info", path, "--mapping", "cmu_bvh_mb", "--json")
    assert r2.returncode == 0 and json.loads(r2.stdout)["standing_height_m"] == pytest.approx(h, abs=1e-3)
    r3 = run_cli("info", path, "--mapping", "cmu_asf")
    assert r3.returncode == 2 and "Traceback" not in r3.stderr
    assert "lfemur" in r3.stderr and "rtibia" in r3.stderr  # lists the joints it misses


def test_cli_errors_exit_2(tmp_path: Path) -> None:
    bad = write(tmp_path, "bad.bvh", replace_line(FIRST_FRAME_LINE, "1 2 3"))
    r = run_cli("info", str(bad))
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and str(bad) in r.stderr and f"line {FIRST_FRAME_LINE}" in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    r = run_cli("info", str(tmp_path / "missing.bvh"))
    assert r.returncode == 2 and "not found" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("info")
    assert r.returncode == 2  # argparse usage error


def test_leading_reference_frames_are_found() -> None:
    """cgspeed BVHs start with a T-pose frame, Daz-friendly ones with a T-pose and a blend; AMC with motion."""
    from datagen.core.paths import data_dir

    root = data_dir() / "mocap"
    assert mocap.load(root / "cmu_bvh_mb" / "02_01.bvh").leading_reference_frames() == 1
    assert mocap.load(root / "cmu_bvh_daz" / "salsa_10.bvh").leading_reference_frames() == 5
    assert mocap.load(root / "cmu_asfamc" / "35_01.amc").leading_reference_frames() == 0
