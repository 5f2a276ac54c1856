"""Which motions a dataset uses: every shared take by default, CMU categories, balanced draws, held-out takes.

bpy-free. The checks read a fixed sample of the shared files (02_01, 06/06_12, 55/55_02, 93/93_06,
salsa_10), never all of them, so they do not grow with the data folder.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from datagen import mocap
from datagen.core.paths import data_dir
from datagen.dataset.config import load_config
from datagen.dataset.sampling import PlanError, held_out_takes, resolve_clips, sample_clip
from datagen.mocap.errors import MocapError
from datagen.mocap.index import categories_of, category_names, read_index, take_categories, take_id

SAMPLE = ["mocap/cmu_bvh_mb/02_01.bvh", "mocap/cmu_asfamc/06/06_12.amc", "mocap/cmu_asfamc/55/55_02.amc",
          "mocap/cmu_asfamc/93/93_06.amc", "mocap/cmu_bvh_daz/salsa_10.bvh"]


def test_take_ids_and_categories() -> None:
    assert [take_id(p) for p in ("02_01.bvh", "07_05-walk.amc", "06/06_12.amc", "49_08_cartwheel.amc",
                                 "salsa_10.bvh", "131_04.amc")] == ["02_01", "07_05", "06_12", "49_08",
                                                                    "salsa_10", "131_04"]
    assert categories_of("walk") == ["walk"]
    assert categories_of("Lambada dance") == ["dance"]
    assert categories_of("run, jump over obstacle") == ["run", "jump"]
    assert categories_of("genie (human subject)") == ["other"]
    assert category_names()[-1] == "other" and {"walk", "run", "dance", "sport"} <= set(category_names())


def test_the_cmu_index_gives_descriptions_and_categories(tmp_path: Path) -> None:
    index = read_index()
    assert index["02_01"] == "walk" and index["55_02"] == "lambada dance" and index["09_06"] == "run"
    root = data_dir()
    assert take_categories(root / SAMPLE[2], index) == ["dance"]  # from the index
    assert take_categories(root / SAMPLE[4], index) == ["dance"]  # salsa_10: not indexed, from its name
    bad = tmp_path / "index.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(MocapError, match="no 'MOTION,DESCRIPTION' header"):
        read_index(bad)


def test_every_shared_layout_is_used_by_default() -> None:
    clips = {str(p.relative_to(data_dir())) for p in resolve_clips(load_config())}
    assert set(SAMPLE) <= clips  # cgspeed BVH, CMU's SS/ layout, the DAZ BVHs
    for rel in SAMPLE[1:4]:  # the new subject folders load (ASF next to the AMC) and map to canonical joints
        motion = mocap.load(data_dir() / rel)
        names, canonical = mocap.to_canonical(motion)
        assert motion.num_frames > 100 and len(names) == len(mocap.canonical_joints())
        assert np.isfinite(canonical).all()


def test_categories_and_held_out_split_select_takes() -> None:
    cfg = load_config()
    cfg["motion"]["categories"] = ["dance"]
    dance = {take_id(p) for p in resolve_clips(cfg)}
    assert {"55_02", "93_06", "salsa_10"} <= dance and "02_01" not in dance
    assert all("dance" in take_categories(p) for p in resolve_clips(cfg))
    cfg["motion"].update(categories=[], split="test")
    test = {take_id(p) for p in resolve_clips(cfg)}
    assert test <= set(held_out_takes()) and {"02_01", "09_06"} <= test
    cfg["motion"]["split"] = "train"
    assert not {take_id(p) for p in resolve_clips(cfg)} & set(held_out_takes())
    cfg["motion"].update(split="test", categories=["dance"])
    with pytest.raises(PlanError, match=r"motion\.split = 'test' and motion\.categories = \['dance'\]"):
        resolve_clips(cfg)


def test_draws_are_balanced_by_take_or_category(tmp_path: Path) -> None:
    """Four takes (one in two formats), three of them walks: by file the two-format take gets 2/5 of the
    draws, by take 1/4, by category the one dance take 1/2."""
    clips = [tmp_path / n for n in ("walk_a.bvh", "walk_b.amc", "walk_b.bvh", "walk_c.bvh", "salsa_a.bvh")]
    cfg = load_config()
    n = 4000

    def shares(balance: str) -> dict[str, float]:
        cfg["motion"]["balance"] = balance
        count = Counter(take_id(sample_clip(cfg, clips, 5, i)) for i in range(n))
        return {k: v / n for k, v in count.items()}

    by_file, by_take, by_cat = shares("file"), shares("take"), shares("category")
    assert by_file["walk_b"] == pytest.approx(0.4, abs=0.03)
    assert all(v == pytest.approx(0.25, abs=0.03) for v in by_take.values())
    assert by_cat["salsa_a"] == pytest.approx(0.5, abs=0.03)
    assert by_cat["walk_b"] == pytest.approx(0.5 / 3, abs=0.03)
    # the same seed and index draw the same clip whatever else was drawn
    assert sample_clip(cfg, clips, 5, 17) == sample_clip(cfg, clips, 5, 17)
