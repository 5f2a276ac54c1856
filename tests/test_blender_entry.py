"""Blender entry scripts run as a user types them (datagen.blender.bootstrap).

``blender -b --python datagen/__main__.py -- ...`` with no ``PYTHONPATH`` and no
``--python-exit-code``: the script finds the project's ``.venv``, and every failure gives a
non-zero exit status. The bootstrap's path logic is also checked in plain Python on
made-up environment folders.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from datagen.blender import bootstrap
from datagen.core.blender_process import find_blender
from datagen.core.paths import REPO_ROOT

ENTRY_FILES = ("datagen/__init__.py", "datagen/__main__.py", "datagen/blender/__init__.py",
               "datagen/blender/bootstrap.py")


def clean_env() -> dict[str, str]:
    """The environment of a user's shell: no PYTHONPATH, no virtualenv activated."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}


def run_as_user(args: list[str], cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    """Run ``args`` in ``cwd`` as a shell would (PWD set: Blender resolves a relative --python path from it)."""
    return subprocess.run(args, cwd=cwd, env={**clean_env(), "PWD": str(cwd)}, capture_output=True, text=True,
                          timeout=timeout, check=False)


def entry_only_tree(root: Path) -> Path:
    """A checkout holding only the entry script and the bootstrap (no environment, no other modules)."""
    for rel in ENTRY_FILES:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO_ROOT / rel, root / rel)
    return root


# --------------------------------------------------------------------------- plain Python


def make_env(root: Path, name: str, minor: int) -> Path:
    site = root / name / "lib" / f"python3.{minor}" / "site-packages"
    site.mkdir(parents=True)
    return site


def test_finds_the_environment_of_this_python_version(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VIRTUAL_ENV", raising=False)
    make_env(tmp_path, ".venv", 10)
    other = make_env(tmp_path, ".venv-bpy42", 11)
    assert bootstrap.find_site_packages(tmp_path, (3, 11)) == other
    assert bootstrap.find_site_packages(tmp_path, (3, 10)) == tmp_path / ".venv/lib/python3.10/site-packages"
    assert bootstrap.find_site_packages(tmp_path, (3, 12)) is None
    first = make_env(tmp_path / "x", "active", 11)
    monkeypatch.setenv("VIRTUAL_ENV", str(tmp_path / "x" / "active"))
    assert bootstrap.find_site_packages(tmp_path, (3, 11)) == first  # an activated environment comes first


def test_message_names_the_python_and_what_to_run(tmp_path: Path) -> None:
    make_env(tmp_path, ".venv", 9)
    msg = bootstrap.no_environment_message(["numpy", "cv2"], tmp_path)
    tag = f"{sys.version_info.major}.{sys.version_info.minor}"
    assert f"runs Python {tag}" in msg and "cannot import numpy, cv2" in msg
    assert "bash scripts/setup.sh" in msg and "python3.9" in msg and str(tmp_path) in msg


def test_site_packages_go_right_after_the_repository_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    site = make_env(tmp_path, ".venv", sys.version_info.minor)
    (site / "extra.pth").write_text(str(tmp_path / "from_pth") + "\n")
    (tmp_path / "from_pth").mkdir()
    monkeypatch.setattr(sys, "path", ["/blender/scripts", str(tmp_path), "/blender/python/lib"])
    bootstrap.add_site_packages(site, tmp_path)
    assert sys.path == ["/blender/scripts", str(tmp_path), str(site), str(tmp_path / "from_pth"),
                        "/blender/python/lib"]


@pytest.mark.parametrize(("body", "status", "text"), [
    ("return 0", 0, ""), ("return 3", 3, ""), ("return None", 0, ""),
    ("import posesynth_no_such_module", 1, "ModuleNotFoundError"),
    ("raise RuntimeError('broken')", 1, "RuntimeError: broken"),
    ("raise SystemExit(2)", 2, ""),
])
def test_run_entry_exit_status(body: str, status: int, text: str) -> None:
    code = (f"import sys; sys.path.insert(0, {str(REPO_ROOT)!r})\nfrom datagen.blender.bootstrap import run_entry\n"
            f"def main():\n    {body}\nrun_entry(main)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == status, proc.stderr
    assert text in proc.stderr


# --------------------------------------------------------------------------- the Blender binary


@pytest.mark.blender_binary
def test_readme_line_bad_config_exits_2_without_exit_code_flag(tmp_path: Path) -> None:
    proc = run_as_user([find_blender(), "-b", "--python", "datagen/__main__.py", "--", "--config", "no_such_preset",
                        "--out", str(tmp_path / "out"), "--num", "1"], REPO_ROOT)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "no_such_preset: no such config file or preset" in proc.stderr


@pytest.mark.blender_binary
def test_no_matching_environment_exits_2_with_one_message(tmp_path: Path) -> None:
    tree = entry_only_tree(tmp_path / "checkout")
    proc = run_as_user([find_blender(), "-b", "--python", "datagen/__main__.py", "--", "--config", "external_pinhole",
                        "--out", str(tmp_path / "out"), "--num", "1"], tree)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith("PoseSynth:")]
    assert len(lines) == 1 and "bash scripts/setup.sh" in lines[0] and "cannot import numpy" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out").exists()


@pytest.mark.blender_binary
def test_import_failure_inside_blender_exits_1(tmp_path: Path) -> None:
    """The environment is found, but the checkout lacks datagen.cli: a traceback and status 1, not 0."""
    tree = entry_only_tree(tmp_path / "checkout")
    (tree / ".venv").symlink_to(REPO_ROOT / ".venv")
    proc = run_as_user([find_blender(), "-b", "--python", "datagen/__main__.py", "--", "--config", "external_pinhole",
                        "--out", str(tmp_path / "out"), "--num", "1"], tree)
    assert proc.returncode == 1, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "ModuleNotFoundError: No module named 'datagen.cli'" in proc.stderr


@pytest.mark.blender_binary
@pytest.mark.parametrize("script", ["blend_templates/build_mannequin.py", "blend_templates/build_bodies.py"])
def test_template_scripts_fail_non_zero_without_exit_code_flag(tmp_path: Path, script: str) -> None:
    """A template build with bad input fails the process (status 2 from argparse, not 0)."""
    proc = run_as_user([find_blender(), "-b", "--python", script, "--", "--no-such-option"], REPO_ROOT)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert ": error: " in proc.stderr
