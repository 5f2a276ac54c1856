"""The suite's strict-skip rule (tests/conftest.py): in CI a skip fails unless allow-listed."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import SKIP_ALLOWED, skip_allowed

HERE = Path(__file__).resolve().parent

SKIPPING = '''
import pytest
def test_skips():
    pytest.skip("a pinned package is missing")
def test_passes():
    pass
'''


def run_inner(tmp_path: Path, ci: str | None) -> subprocess.CompletedProcess[str]:
    """Run a tiny suite that has this repository's conftest and one skipping test."""
    (tmp_path / "tests").mkdir()
    shutil.copy(HERE / "conftest.py", tmp_path / "tests" / "conftest.py")
    (tmp_path / "tests" / "__init__.py").write_text("")
    (tmp_path / "tests" / "test_inner.py").write_text(SKIPPING)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, check=False)


@pytest.mark.parametrize("ci", ["true", "1"])
def test_skip_fails_in_ci(tmp_path: Path, ci: str) -> None:
    proc = run_inner(tmp_path, ci)
    assert proc.returncode == 1, proc.stdout
    assert "1 failed, 1 passed" in proc.stdout
    assert "test_skips was skipped in CI (Skipped: a pinned package is missing)" in proc.stdout


@pytest.mark.parametrize("ci", [None, "", "false"])
def test_skip_is_a_skip_outside_ci(tmp_path: Path, ci: str | None) -> None:
    proc = run_inner(tmp_path, ci)
    assert proc.returncode == 0, proc.stdout
    assert "1 passed, 1 skipped" in proc.stdout


def test_allow_list_matches_node_ids_and_has_reasons() -> None:
    assert all(isinstance(reason, str) and len(reason) > 10 for reason in SKIP_ALLOWED.values())
    SKIP_ALLOWED["tests/test_x.py::test_gpu"] = "needs a GPU: none in CI"
    try:
        assert skip_allowed("tests/test_x.py::test_gpu")
        assert skip_allowed("tests/test_x.py::test_gpu[cuda]") is False
        assert not skip_allowed("tests/test_x.py::test_gpu_other")
    finally:
        del SKIP_ALLOWED["tests/test_x.py::test_gpu"]
    assert not skip_allowed("tests/test_x.py::test_gpu")
