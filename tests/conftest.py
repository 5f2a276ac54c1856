"""Suite-wide pytest hooks: strict skips in CI.

With ``CI=true`` (CI sets it) a skipped test fails the run unless its node id is on
:data:`SKIP_ALLOWED` with the reason it may skip there. A missing package that the lock
files pin (bpy 4.2/5.0, mediapipe, ray, OpenEXR, pycocotools, torch) or missing shared data
is a broken install, never a reason to skip: such a skip turns into a failure naming the
test and the skip reason. Outside CI skips stay skips (a developer may run a partial set-up).
"""

from __future__ import annotations

import os
from typing import Any

import pytest

#: Node-id prefixes of tests that may skip in CI, each with its reason (none today: add a GPU-only test here).
SKIP_ALLOWED: dict[str, str] = {}


def strict_skips() -> bool:
    """True when skips must fail the run (``CI`` set to a true value, as CI does)."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def skip_allowed(nodeid: str) -> bool:
    """Whether ``nodeid`` (or a prefix of it: a file, a class) is on :data:`SKIP_ALLOWED`."""
    return any(nodeid == key or nodeid.startswith(key.rstrip(":") + "::") for key in SKIP_ALLOWED)


def _skip_reason(report: Any) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


def _fail_skip(report: Any) -> None:
    reason = _skip_reason(report)
    report.outcome = "failed"
    report.longrepr = (f"{report.nodeid} was skipped in CI ({reason}); a skip fails here unless the test is on "
                       "tests/conftest.py SKIP_ALLOWED with its reason")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    outcome = yield
    report = outcome.get_result()
    if (report.skipped and not hasattr(report, "wasxfail") and strict_skips()
            and not skip_allowed(report.nodeid)):
        _fail_skip(report)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Any:
    outcome = yield
    report = outcome.get_result()
    if report.skipped and strict_skips() and not skip_allowed(report.nodeid):
        _fail_skip(report)


@pytest.fixture()
def mannequin_scene():  # type: ignore[no-untyped-def]
    """A fresh Blender scene with a mannequin (seed 5), a grey world and Cycles at 2 spp: (scene, armature)."""
    bpy = pytest.importorskip("bpy")
    from datagen.blender.mannequin import build_mannequin
    from datagen.blender.render_setup import setup_cycles

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    arm = build_mannequin("Mannequin", rng=5)
    world = bpy.data.worlds.new("grey")
    world.color = (0.2, 0.2, 0.2)
    scene.world = world
    setup_cycles(scene, samples=2, denoise=False, seed=0)
    return scene, arm


@pytest.fixture(autouse=True, scope="session")
def _posesynth_cache(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """Built-in environments (scene.blend) are cached in this session's temporary folder, not the user's cache."""
    old = os.environ.get("POSESYNTH_CACHE_DIR")
    os.environ["POSESYNTH_CACHE_DIR"] = str(tmp_path_factory.getbasetemp() / "posesynth-cache")
    yield
    if old is None:
        os.environ.pop("POSESYNTH_CACHE_DIR", None)
    else:
        os.environ["POSESYNTH_CACHE_DIR"] = old
