"""Smoke tests of the real Blender binary (Debian's blender 3.4.1): blender -b --python FILE -- ARGS."""

import json
from pathlib import Path

import pytest

from datagen.core.blender_process import blender_command, run_blender
from tests.blender_checks import assert_checks

pytestmark = pytest.mark.blender_binary
SCRIPTS = Path(__file__).parent / "blender_scripts"


def test_binary_runs_compat_checks(tmp_path: Path) -> None:
    out = tmp_path / "checks.json"
    proc = run_blender(SCRIPTS / "compat_checks.py", ["--out", out], timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["version"][:2] == [3, 4], result  # the Debian bookworm binary
    assert_checks(result)


def test_failing_script_fails_the_process(tmp_path: Path) -> None:
    out = tmp_path / "checks.json"
    proc = run_blender(SCRIPTS / "compat_checks.py", ["--out", out, "--fail"], timeout=120)
    assert out.exists()  # the script ran up to the failure
    assert proc.returncode == 1
    assert "failing on purpose" in proc.stderr + proc.stdout


def test_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="needs a script file"):
        blender_command(tmp_path)


def test_bvh_forward_kinematics_matches_blender_34_importer(tmp_path: Path) -> None:
    """Oracle (a) on the Blender 3.4 binary: datagen.mocap runs inside it (numpy from the venv)."""
    from datagen.core.paths import data_dir
    from tests.bvh_oracle import assert_close

    files = sorted((data_dir() / "mocap").rglob("*.bvh"))
    assert len(files) >= 8
    out = tmp_path / "oracle.json"
    proc = run_blender(SCRIPTS / "bvh_oracle_run.py", ["--out", out, "--samples", "8", *files], timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    results = json.loads(out.read_text())
    assert [r["file"] for r in results] == [f.name for f in files]
    for result in results:
        assert result["blender"].startswith("3.4")
        assert_close(result)


def test_retarget_on_blender_34(tmp_path: Path) -> None:
    """Bake a retarget with the Blender 3.4 binary (no slotted actions) and check Blender's own pose."""
    from tests.retarget_checks import assert_report

    out = tmp_path / "retarget.json"
    bodies = ["mannequin", "makehuman", "quaternius"]
    proc = run_blender(SCRIPTS / "retarget_check.py", ["--out", out, "--clips", "2", *bodies], timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    reports = json.loads(out.read_text())
    assert [r["body"] for r in reports] == [b for b in bodies for _ in range(2)]
    for report in reports:
        assert_report(report)
