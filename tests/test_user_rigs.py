"""The user's own rigged character (body.files): config, plans, bone-map lookup and detection (bpy-free);
import, normalisation, derived joints and bad input against an independent oracle, and datasets that pass
the checker, on the bpy wheels and the Blender 3.4 binary (tests/blender_scripts/user_rig_check.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from datagen.bodies.bone_map import BoneMapError, load_bone_map
from datagen.bodies.gltf import QUATERNIUS_FILE, read_gltf_skeleton
from datagen.bodies.user_rigs import (
    BONE_MAP_DIR_ENV,
    UserRigError,
    bone_map_file_for,
    choose_bone_map,
    detect_bone_map,
)
from datagen.core.blender_process import blender_env
from datagen.core.paths import REPO_ROOT, data_dir
from datagen.dataset.config import ConfigError, load_config
from datagen.dataset.console import status_path
from datagen.dataset.sampling import plan_sample
from tests.generate_checks import labels, run_checker, small_config

SCRIPT = REPO_ROOT / "tests" / "blender_scripts" / "user_rig_check.py"
RIGS = data_dir() / "bodies" / "makehuman" / "rigs"


def _rig_bones(name: str) -> list[str]:
    data = json.loads((RIGS / name).read_text())
    return list(data.get("bones", data))


def _config(tmp_path: Path, body: str, preset: str = "external_pinhole") -> Path:
    path = small_config(tmp_path, preset)
    path.write_text(path.read_text() + "\n[body]\n" + body + "\n")
    return path


# ----------------------------------------------------------------------------------------------- bpy-free


def test_config_resolves_and_checks_body_files(tmp_path: Path) -> None:
    (tmp_path / "chars").mkdir()
    (tmp_path / "chars" / "char.glb").write_bytes(b"x")
    (tmp_path / "maps").mkdir()
    cfg = load_config(_config(tmp_path, 'kinds = ["mannequin", "file"]\nfiles = ["chars/char.glb"]\n'
                                         'bone_map_dirs = ["maps"]'))
    assert cfg["body"]["files"] == [str((tmp_path / "chars" / "char.glb").resolve())]  # the config's folder
    assert cfg["body"]["bone_map_dirs"] == [str((tmp_path / "maps").resolve())]
    cases = {
        'kinds = ["file"]': "body.kinds has 'file' but body.files is empty",
        'files = ["chars/char.glb"]': "body.files is set but body.kinds",
        'kinds = ["file"]\nfiles = ["chars/char.obj"]': "chars/char.obj: unsupported file type '.obj'",
        'kinds = ["file"]\nfiles = ["chars/nothere.fbx"]': "chars/nothere.fbx: file not found",
        'kinds = ["file"]\nfiles = ["chars/char.glb"]\nbone_map_dirs = ["nomaps"]': "body.bone_map_dirs:",
        'kinds = ["robot"]': "body.kinds must be a non-empty list from mannequin, makehuman, quaternius, file",
    }
    for body, words in cases.items():
        path = _config(tmp_path, body)
        with pytest.raises(ConfigError) as info:
            load_config(path)
        assert words in str(info.value) and str(path) in str(info.value), (body, str(info.value))


def test_file_bodies_leave_the_other_draws_as_they_were(tmp_path: Path) -> None:
    for name in ("a.glb", "b.fbx"):
        (tmp_path / name).write_bytes(b"x")
    base = load_config(_config(tmp_path, 'kinds = ["mannequin", "makehuman"]'))
    files = load_config(_config(tmp_path, 'kinds = ["mannequin", "file"]\nfiles = ["a.glb", "b.fbx"]'))
    clips = [data_dir() / "mocap" / "cmu_bvh_mb" / "02_01.bvh"]
    drawn = set()
    for i in range(24):
        p0, p1 = plan_sample(base, clips, 5, i), plan_sample(files, clips, 5, i)
        k0, k1 = p0["body"].pop("kind"), p1["body"].pop("kind")
        p0["body"].pop("shape"), p1["body"].pop("shape")  # MakeHuman draws a shape, a file body none
        p0["body"].pop("clothes"), p1["body"].pop("clothes")  # and clothes
        assert (k0, k1) in (("mannequin", "mannequin"), ("makehuman", "file"))
        if k1 == "file":
            drawn.add(Path(p1["body"].pop("file")).name)
            assert p1["body"].pop("bone_map_dirs") == []
        assert p0 == p1
        assert plan_sample(files, clips, 5, i)["body"].get("file") == plan_sample(files, clips, 5, i)["body"].get(
            "file")
    assert drawn == {"a.glb", "b.fbx"}


def test_detection_of_known_rigs() -> None:
    assert detect_bone_map(_rig_bones("default.mhskel")).bone_map.name == "makehuman_default"
    assert detect_bone_map(_rig_bones("rig.game_engine.json")).bone_map.name == "makehuman_game_engine"
    assert detect_bone_map(_rig_bones("rig.cmu_mb.json")).bone_map.name == "makehuman_cmu_mb"
    quaternius = read_gltf_skeleton(data_dir() / QUATERNIUS_FILE).joint_names
    assert detect_bone_map(quaternius).bone_map.name == "quaternius"
    mixamo = [b for b in load_bone_map("mixamo").bones]
    for prefix in ("mixamorig:", "mixamorig_", "mixamorig1:", ""):
        fitted = detect_bone_map([prefix + b for b in mixamo] + [prefix + "Extra"])
        assert fitted.bone_map.name == "mixamo" and not fitted.missing
        assert fitted.rename.get(prefix + "Hips", "Hips") == "Hips"
        assert fitted.bone_map.bones[prefix + "Extra"] is None  # a bone the map does not list follows its parent
    for name in ("rigify", "vrm_humanoid"):  # the maps' own bones are detected as their rig
        assert detect_bone_map(list(load_bone_map(name).required)).bone_map.name == name
    with pytest.raises(UserRigError, match=r"char\.glb: no bone map found.*mixamo lacks 24 bones \(Hips"):
        detect_bone_map(["root", "thing"], where="char.glb: ")


def test_bone_map_lookup_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    char = tmp_path / "chars" / "hero.fbx"
    char.parent.mkdir()
    char.write_bytes(b"x")
    env_dir, arg_dir = tmp_path / "env", tmp_path / "arg"
    env_dir.mkdir()
    arg_dir.mkdir()
    monkeypatch.setenv(BONE_MAP_DIR_ENV, str(env_dir))
    assert bone_map_file_for(char) is None
    mixamo = (load_bone_map("mixamo").path).read_text()
    (env_dir / "hero.json").write_text(mixamo)
    assert bone_map_file_for(char) == env_dir / "hero.json"
    (arg_dir / "hero.bone_map.json").write_text(mixamo)
    assert bone_map_file_for(char, [arg_dir]) == arg_dir / "hero.bone_map.json"
    (char.parent / "hero.posesynth.json").write_text(mixamo)
    assert bone_map_file_for(char, [arg_dir]) == char.parent / "hero.posesynth.json"
    # a found map that does not fit names the file and every missing bone; a broken one names the file
    with pytest.raises(UserRigError, match=r"hero\.fbx: the rig lacks bones .*'Hips', 'Spine'"):
        choose_bone_map(char, ["Root", "Other"])
    (char.parent / "hero.posesynth.json").write_text("{")
    with pytest.raises(UserRigError, match=r"hero\.fbx: .*not valid JSON"):
        choose_bone_map(char, ["Root"])


def test_detect_entry_is_checked(tmp_path: Path) -> None:
    data = json.loads(load_bone_map("mixamo").path.read_text())
    for detect, words in (({"strip": "("}, "must be a regular expression"), ({"bones": []}, "'detect' must be"),
                          ({"required": "Hips"}, "must be a list of bone names")):
        data["detect"] = detect
        (tmp_path / "m.json").write_text(json.dumps(data))
        with pytest.raises(BoneMapError, match=words):
            load_bone_map(tmp_path / "m.json")


# ----------------------------------------------------------------------------------------------- bpy wheels


@pytest.fixture(scope="module")
def rig_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("bpy")
    out = tmp_path_factory.mktemp("rigs")
    # Made in a child process of this interpreter that leaves with os._exit: the bpy 4.2 wheel's glTF
    # exporter crashes the interpreter at exit (a segfault after a complete export, also for a bare
    # export script), which would fail the whole test run after every test passed.
    code = ("import os, sys; from pathlib import Path; sys.path.insert(0, sys.argv[1]); import bpy; "
            "from tests.blender_scripts.user_rig_check import make_rigs; make_rigs(Path(sys.argv[2])); "
            "sys.stdout.flush(); sys.stderr.flush(); os._exit(0)")
    proc = subprocess.run([sys.executable, "-c", code, str(REPO_ROOT), str(out)], capture_output=True, text=True,
                          timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


@pytest.mark.bpy
def test_user_rigs_in_this_bpy(rig_dir: Path) -> None:
    from tests.blender_scripts.user_rig_check import assert_rig_checks, check_rigs

    assert_rig_checks(check_rigs(rig_dir), rig_dir)


def _check_dataset(out: Path, n: int, derived: list[str]) -> list[dict[str, Any]]:
    proc = run_checker(out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    labs = list(labels(out).values())
    assert len(labs) == n
    for lab in labs:
        assert lab["body"]["derived_joints"] == derived, lab["body"]
        assert len(lab["joint_names"]) == 27
    return labs


@pytest.mark.bpy
# egocentric: seed 6, since with MakeHuman's mesh the head camera sees the pelvis and hips through the belly (the
# torso touches them: visibility 2) 37 cm in front of them, and two samples sit near the checker's 80 % depth rule
# (seed 3: 78 % for this rig, 81 % for the built-in MakeHuman body; seeds 4, 5, 6: 82, 82, 86 %)
@pytest.mark.parametrize("preset, file, seed", [("external_pinhole", "custom.glb", 3),
                                                ("external_fisheye", "custom.fbx", 3),
                                                ("egocentric_fisheye", "custom.blend", 6)])
def test_user_rig_datasets_pass_the_checker(tmp_path: Path, rig_dir: Path, preset: str, file: str,
                                            seed: int) -> None:
    from datagen.cli.generate import main

    out = tmp_path / "out"
    config = _config(tmp_path, f'kinds = ["file"]\nfiles = ["{rig_dir / file}"]', preset)
    assert main(["--config", str(config), "--out", str(out), "--num", "2", "--seed", str(seed)]) == 0
    for lab in _check_dataset(out, 2, ["neck", "l_toe", "r_toe"]):
        assert lab["body"]["kind"] == "file" and lab["body"]["file"] == str(rig_dir / file)
        assert lab["body"]["bone_map"] == "custom_test_rig"


@pytest.mark.bpy
def test_quaternius_and_detected_rigs_render_in_datasets(tmp_path: Path, rig_dir: Path) -> None:
    from datagen.cli.generate import main

    out = tmp_path / "q"
    config = _config(tmp_path, 'kinds = ["quaternius"]')
    assert main(["--config", str(config), "--out", str(out), "--num", "1", "--seed", "4"]) == 0
    _check_dataset(out, 1, ["neck", "l_toe", "r_toe"])
    out = tmp_path / "mixamo"
    config = _config(tmp_path, f'kinds = ["file", "makehuman"]\nfiles = ["{rig_dir / "hero_mixamo.fbx"}"]')
    assert main(["--config", str(config), "--out", str(out), "--num", "3", "--seed", "4"]) == 0
    proc = run_checker(out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bodies = {lab["body"]["kind"]: lab["body"] for lab in labels(out).values()}
    assert bodies["file"]["bone_map"] == "mixamo" and bodies["file"]["derived_joints"] == ["neck"]
    assert bodies["makehuman"]["derived_joints"] == []


@pytest.mark.bpy
def test_a_bad_character_file_stops_generation_with_its_name(tmp_path: Path, rig_dir: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    from datagen.cli.generate import main

    config = _config(tmp_path, f'kinds = ["file"]\nfiles = ["{rig_dir / "two_armatures.blend"}"]')
    assert main(["--config", str(config), "--out", str(tmp_path / "o"), "--num", "1"]) == 2
    err = capsys.readouterr().err
    assert "two_armatures.blend: the file has 2 armatures" in err
    assert not list((tmp_path / "o").glob("images/*.png"))


# ----------------------------------------------------------------------------------------------- Blender 3.4 binary


@pytest.mark.blender_binary
def test_user_rigs_and_datasets_in_blender_binary(tmp_path: Path) -> None:
    from datagen.core.blender_process import run_blender
    from datagen.dataset.generate import worker_command
    from tests.blender_scripts.user_rig_check import assert_rig_checks

    rigs = tmp_path / "rigs"
    proc = run_blender(SCRIPT, ["--dir", rigs, "--out", tmp_path / "r.json"], timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["version"][:2] == [3, 4]
    assert_rig_checks(result, rigs)

    def run(config: Path, out: Path, num: int) -> subprocess.CompletedProcess[str]:
        return subprocess.run(worker_command(config, out, num, 3, (0, 1)), env=blender_env(), cwd=str(REPO_ROOT),
                              capture_output=True, text=True, timeout=600, check=False)

    files = ", ".join(f'"{rigs / n}"' for n in ("custom.glb", "custom.fbx", "custom.blend"))
    out = tmp_path / "out"
    proc = run(_config(tmp_path, f'kinds = ["file"]\nfiles = [{files}]'), out, 3)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    labs = _check_dataset(out, 3, ["neck", "l_toe", "r_toe"])
    assert {Path(lab["body"]["file"]).name for lab in labs} == {"custom.glb", "custom.fbx", "custom.blend"}
    # bad input: exit 2, the shard's status file names the file (what check_shard reports)
    bad = tmp_path / "bad"
    proc = run(_config(tmp_path, f'kinds = ["file"]\nfiles = ["{rigs / "corrupt.fbx"}"]'), bad, 1)
    assert proc.returncode == 2, proc.stdout[-3000:] + proc.stderr[-3000:]
    status = json.loads(status_path(bad, (0, 1)).read_text())
    assert "corrupt.fbx: cannot read the file" in status["error"]


def test_derived_joint_rules_on_the_quaternius_skeleton() -> None:
    """The rules of datagen.bodies.derived_joints on Quaternius' joints (read without Blender) and a synthetic
    foot mesh: the upper neck at 0.513 of neck base -> head, the ball of the foot at 0.775 of heel -> tip."""
    import numpy as np

    from datagen.bodies.derived_joints import BALL_FRACTION, NECK_FRACTION, derive_joints

    sk = read_gltf_skeleton(data_dir() / QUATERNIUS_FILE)
    bone_map = load_bone_map("quaternius")
    heads = dict(sk.positions)
    children = {p: c for c, p in reversed(list(sk.parents.items())) if p is not None}
    tails = {b: sk.end_sites.get(b, heads[children[b]] if b in children else heads[b] + [0, 0, 0.05])
             for b in heads}
    tails["Chest"] = heads["Neck"]  # as datagen.blender.bodies._tail_targets does
    P = bone_map.canonical_positions(heads, tails)
    ankle, tip = P["l_ankle"], P["l_toe_tip"]
    d = (tip - ankle) * [1, 1, 0]
    d /= np.linalg.norm(d)
    heel = ankle - 0.06 * d
    foot = np.array([heel + s * (tip + 0.01 * d - heel) for s in np.linspace(0, 1, 50)])  # heel to 1 cm past the tip
    derived, missing = derive_joints(bone_map, heads, tails, sk.parents, foot, ["Foot.L"] * len(foot))
    assert missing == ["r_toe"] and list(derived) == ["neck", "l_toe"]  # no right-foot vertices here
    full = bone_map.canonical_positions(heads, tails)
    pos = {j: sum(w * (heads[b] if e == "head" else tails[b]) for w, e, b in t) for j, t in derived.items()}
    assert np.allclose(pos["neck"], full["spine_upper"] + NECK_FRACTION * (full["head"] - full["spine_upper"]))
    s_heel, s_tip = float((heel - ankle) @ d), float((tip + 0.01 * d - ankle) @ d)
    s_ball = s_heel + BALL_FRACTION * (s_tip - s_heel)
    assert float((pos["l_toe"] - ankle) @ d) == pytest.approx(s_ball, abs=1e-9)
    t = float((pos["l_toe"] - ankle) @ (tip - ankle)) / float((tip - ankle) @ (tip - ankle))
    assert np.allclose(pos["l_toe"], ankle + t * (tip - ankle))  # on the ankle -> toe-tip line
    assert sum(w for w, _, _ in derived["l_toe"]) == pytest.approx(1.0)
