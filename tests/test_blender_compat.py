"""The version shim on the bpy wheel this environment has (5.0.1 in .venv, 4.2 in .venv-bpy42)."""

import pytest

pytestmark = pytest.mark.bpy
bpy = pytest.importorskip("bpy")

from tests.blender_checks import assert_checks, run_checks  # noqa: E402


def test_compat_shim_on_this_bpy() -> None:
    out = run_checks()
    assert tuple(out["version"][:2]) == tuple(bpy.app.version[:2])
    assert_checks(out)


def test_only_compat_branches_on_version() -> None:
    """No module outside datagen/blender/compat.py looks at bpy.app.version."""
    from datagen.core.paths import REPO_ROOT

    offenders = []
    for folder in ("datagen", "pipeline", "addon", "demo"):
        for path in (REPO_ROOT / folder).rglob("*.py"):
            if path.name == "compat.py" and path.parent.name == "blender":
                continue
            if "app.version" in path.read_text(encoding="utf-8"):
                offenders.append(str(path.relative_to(REPO_ROOT)))
    assert offenders == []
