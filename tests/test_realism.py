"""The sim-to-real measurement: LSP-extended reader, the arms' configs, the runner end to end at a tiny size.

Oracles: ``joints.mat`` read here with :func:`scipy.io.loadmat` and indexed by the LSP joint order of
SOURCES.md; the arm configs compared with each other key by key (each ablation differs from (b) only
in its factor); the runner's datasets read back from disk (labels say what each arm randomised).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.io import loadmat

from datagen.core.paths import data_path
from datagen.dataset.config import load_config
from pipeline.common.metrics import HUMANEVA15
from pipeline.selfocc.evaluation.photos import load_lspet, pck_rows
from pipeline.selfocc.evaluation.realism import ARM_DIR, ARMS, Recipe, run
from pipeline.selfocc.evaluation.realism_report import write_report

J = {name: i for i, name in enumerate(HUMANEVA15)}
#: SOURCES.md's LSP order: right ankle, right knee, right hip, left hip, left knee, left ankle, right wrist,
#: right elbow, right shoulder, left shoulder, left elbow, left wrist, neck, head top.
LSP = {"r_ankle": 0, "r_knee": 1, "r_hip": 2, "l_hip": 3, "l_knee": 4, "l_ankle": 5, "r_wrist": 6, "r_elbow": 7,
       "r_shoulder": 8, "l_shoulder": 9, "l_elbow": 10, "l_wrist": 11, "neck": 12, "head_top": 13}


def test_lspet_reader_against_the_raw_mat() -> None:
    raw = loadmat(str(data_path("images/lspet/joints.mat")))["joints"]
    skipped: list[dict] = []
    persons = load_lspet(skipped=skipped)
    assert len(persons) + len(skipped) == 370  # im00031 .. im00400
    assert [p.person_id for p in persons] == sorted(p.person_id for p in persons)
    assert all(31 <= p.person_id <= 400 for p in persons)
    assert all(s["labelled"] < 8 for s in skipped)
    for p in persons[::37]:
        col = raw[:, :, p.person_id - 1]
        vis = col[:, 2] > 0.5
        assert p.image_path.name == f"im{p.person_id:05d}.jpg"
        for name in ("l_knee", "r_wrist", "l_shoulder", "r_ankle"):
            if vis[LSP[name]]:
                np.testing.assert_allclose(p.joints_2d[J[name]], col[LSP[name], :2] - 1.0)
            else:
                assert not p.visible[J[name]] and np.isnan(p.joints_2d[J[name]]).all()
        if vis[12] and vis[13]:
            np.testing.assert_allclose(p.joints_2d[J["head"]], (col[12, :2] + col[13, :2]) / 2 - 1.0)
        if vis[[2, 3, 8, 9]].all():
            pelvis, thorax = (col[2, :2] + col[3, :2]) / 2 - 1, (col[8, :2] + col[9, :2]) / 2 - 1
            assert p.norm_length == pytest.approx(float(np.linalg.norm(thorax - pelvis)))
        x0, y0, x1, y1 = p.box  # the labelled joints lie inside the box
        xy = col[vis, :2] - 1.0
        assert (xy[:, 0] > x0).all() and (xy[:, 0] < x1).all() and (xy[:, 1] > y0).all() and (xy[:, 1] < y1).all()


def test_lspet_oracle_detector_scores_one() -> None:
    persons = load_lspet()[:20]
    n = len(persons)
    gt = np.stack([p.joints_2d for p in persons])
    result = {"pred": gt + 0.5, "gt": gt, "visible": np.stack([p.visible for p in persons]),
              "norm": np.array([p.norm_length for p in persons]), "head_norm": np.full(n, np.nan),
              "source": ["lspet"] * n}
    row = pck_rows(result, "oracle")["oracle LSPET PCK@0.2 torso"]
    assert row["total"] == pytest.approx(1.0)


def test_lspet_bad_file_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "joints.mat"
    bad.write_bytes(b"not a mat file")
    with pytest.raises(ValueError, match=r"joints\.mat"):
        load_lspet(bad)


#: The config sections each ablation of (b) turns off, and nothing else.
FACTORS = {"b_no_backgrounds": {"world", "background"}, "b_no_bodies": {"body"}, "b_no_sensor": {"sensor"}}


def _configs(tmp_path: Path) -> dict[str, dict]:
    (tmp_path / "backplates").mkdir()
    for arm in ARMS:
        (tmp_path / f"{arm}.toml").write_text((ARM_DIR / f"{arm}.toml").read_text())
    return {arm: load_config(tmp_path / f"{arm}.toml") for arm in ARMS}


def test_each_ablation_differs_from_b_only_in_its_factor(tmp_path: Path) -> None:
    cfg = _configs(tmp_path)
    b, a = cfg["b_full"], cfg["a_plain"]
    for arm, sections in FACTORS.items():
        differ = {s for s in b if cfg[arm][s] != b[s]}
        assert differ == sections, arm
        for s in sections - {"background"}:  # the factor turned off is (a)'s setting
            assert cfg[arm][s] == a[s], (arm, s)
    same = {"render", "camera", "motion", "lights", "scene", "sequence"}
    assert all(cfg[arm][s] == b[s] for arm in cfg for s in same)
    assert b["motion"]["split"] == "train" and b["world"]["kinds"]["backplate"] > 0
    assert any(b["sensor"][k] > 0 for k in b["sensor"] if k.endswith("_p")) and not any(
        a["sensor"][k] for k in a["sensor"] if k.endswith("_p"))


def test_runner_renders_trains_scores_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "realism"
    recipe = Recipe(renders=2, steps=2, batch_size=2, backplates=4)
    arms = ["a_plain", "b_full"]
    summary = run(out, recipe, arms, jobs=2, max_photos=2, mediapipe=False, say=lambda m: None)
    assert len(list((out / "backplates").glob("*.png"))) == 4
    for arm in arms:
        labels = sorted((out / arm / "labels").glob("*.json"))
        assert len(labels) == 2
        meta = json.loads((out / "models" / arm / "part_detector.json").read_text())
        assert meta["step"] == 2 and meta["data"]["samples"] == 2
        assert summary["arms"][arm]["persons"] == 6  # 2 of each photo set
        assert set(summary["arms"][arm]["rows"]) >= {"LSPET PCK@0.2 torso", "COCO PCK@0.2 torso", "MPII PCK@0.2 torso"}
    plain = [json.loads(f.read_text()) for f in (out / "a_plain" / "labels").glob("*.json")]
    assert all(lab["scene"]["world"]["kind"] == "procedural" and lab["scene"]["occluders"]["count"] == 0
               for lab in plain)
    report = write_report(summary, out, tmp_path / "docs" / "realism_report.md", "python -m pipeline.selfocc.realism")
    text = report.read_text()
    assert "(a) plain" in text and "(b) new randomisation" in text and "## Goals" in text
    for suffix in ("_per_group.png", "_renders.jpg", "_per_joint.csv"):
        assert (tmp_path / "docs" / f"realism_report{suffix}").stat().st_size > 0
    # a second run finds everything done: no new training command, the same figures
    again = run(out, recipe, arms, jobs=1, max_photos=2, mediapipe=False, say=lambda m: None)
    assert (out / "logs" / "a_plain.train.log").read_text().count("$ ") == 1
    assert again["arms"] == json.loads(json.dumps(summary["arms"]))
