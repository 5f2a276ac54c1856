"""Fixed samples of the shared data that tests use, so that no test grows with the data folder.

The data directory gains takes over time (206 CMU takes now); a test that trains or checks
"every clip found" would change its result and its run time with each new file. Tests take
these fixed lists instead.
"""

from __future__ import annotations

from pipeline.selfocc.stage3d import data

#: CMU training clips of estimator A's tests (the 14 non-held-out takes of the first data round).
SELFOCC_TRAIN_CLIPS: tuple[str, ...] = (
    "01_01", "07_01", "11_01", "131_04", "135_06", "13_14", "49_02", "49_08", "49_18", "49_19", "49_20",
    "martial_04", "npybvh_example", "salsa_10",
)


def selfocc_clips() -> tuple[list[data.ClipFile], list[data.ClipFile]]:
    """``(train, held_out)``: the fixed training sample and estimator A's held-out clips."""
    train, held = data.split_clips(data.discover_clips())
    by_id = {c.clip_id: c for c in train}
    missing = [cid for cid in SELFOCC_TRAIN_CLIPS if cid not in by_id]
    assert not missing, f"fixed test clips missing from the data directory: {missing}"
    return [by_id[cid] for cid in SELFOCC_TRAIN_CLIPS], held
