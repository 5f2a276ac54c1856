"""ORACLE (a) on this bpy wheel: our BVH forward kinematics against Blender's own BVH importer (tests/bvh_oracle.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datagen import mocap
from datagen.core.paths import data_dir
from tests.bvh_oracle import assert_close, compare_with_importer, ensure_importer, import_bvh

pytestmark = pytest.mark.bpy
bpy = pytest.importorskip("bpy")

MOCAP = data_dir() / "mocap"
BVH_FILES = sorted(MOCAP.rglob("*.bvh")) if MOCAP.is_dir() else []


def _import(path: Path, scale: float):
    return import_bvh(path, scale)


def test_every_shared_bvh_is_checked() -> None:
    assert len(BVH_FILES) >= 8, f"expected the 8 shared BVH files under {MOCAP}, found {len(BVH_FILES)}"


def test_importer_available() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ensure_importer()


@pytest.mark.parametrize("path", BVH_FILES, ids=[p.name for p in BVH_FILES])
def test_fk_matches_blender_importer(path: Path) -> None:
    result = compare_with_importer(path)
    print(f"{path.name}: max head {result['head_m'] * 1e3:.4f} mm, end site {result['end_site_m'] * 1e3:.4f} mm, "
          f"rot {result['rotation']:.2e}")
    assert_close(result)


def test_blender_frame_numbering_is_start_plus_index() -> None:
    """Off-by-one guard: scene frame 1 is BVH frame 0 and differs from BVH frame 1."""
    path = MOCAP / "cmu_bvh_mb" / "01_01.bvh"
    if not path.exists():
        pytest.skip("01_01.bvh not present")
    m = mocap.load(path)
    arm = _import(path, m.scale)
    P = m.positions()
    for scene_frame, bvh_frame in ((1, 0), (2, 1), (m.num_frames, m.num_frames - 1)):
        bpy.context.scene.frame_set(scene_frame)
        heads = np.array([arm.pose.bones[n].head for n in m.joint_names])
        np.testing.assert_allclose(heads, P[bvh_frame], atol=1e-5)
        wrong = P[bvh_frame + 1] if bvh_frame + 1 < m.num_frames else P[bvh_frame - 1]
        assert np.abs(heads - wrong).max() > 1e-4
