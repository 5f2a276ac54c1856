"""Estimator A's real-photo evaluation: COCO/MPII readers, PCK, the MediaPipe front end.

Oracles: the raw COCO / MPII json read here with plain ``json`` (indices looked up by name in the
files' own keypoint lists / the MPII convention), hand-computed PCK cases, and the annotated
keypoints of real photos for MediaPipe.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from datagen import mocap
from datagen.core.paths import REPO_ROOT, data_path
from pipeline.common.metrics import HUMANEVA15, group_pck, pck
from pipeline.selfocc.evaluation.pck_tables import pck_table_markdown, write_pck_csv
from pipeline.selfocc.evaluation.photos import evaluate_photos, load_coco, load_mpii, pck_rows, read_rgb
from pipeline.selfocc.front_end.types import Detection2D

J = {name: i for i, name in enumerate(HUMANEVA15)}


def test_joint_order_is_humaneva15_file():
    assert tuple(mocap.load_target("humaneva15").joint_names) == HUMANEVA15


# ----------------------------------------------------------------------------- readers


def _raw_coco():
    raw = json.loads(data_path("images/coco/test_coco.json").read_text())
    names = raw["categories"][0]["keypoints"]
    return raw, {n: i for i, n in enumerate(names)}


def test_coco_reader_against_raw_json():
    raw, k = _raw_coco()
    skipped: list[dict] = []
    persons = load_coco(skipped=skipped)
    # independent count: labelled HumanEva-15 joints = 12 limb keypoints + derived pairs
    limbs = [f"{s}_{p}" for s in ("left", "right") for p in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")]
    pairs = [("left_hip", "right_hip"), ("left_shoulder", "right_shoulder"), ("left_ear", "right_ear")]
    expect_kept = []
    for a in raw["annotations"]:
        v = np.array(a["keypoints"]).reshape(17, 3)[:, 2] > 0
        n = sum(v[k[x]] for x in limbs) + sum(v[k[x]] and v[k[y]] for x, y in pairs)
        if n >= 8:
            expect_kept.append(a["id"])
    assert [p.person_id for p in persons] == expect_kept
    assert len(persons) == 12 and len(skipped) == 2
    assert {s["person_id"] for s in skipped} == {1202706, 508900}
    assert len(persons) + len(skipped) == len(raw["annotations"]) == 14

    by_id = {a["id"]: a for a in raw["annotations"]}
    images = {im["id"]: im["file_name"] for im in raw["images"]}
    for p in persons:
        a = by_id[p.person_id]
        kp = np.array(a["keypoints"], dtype=float).reshape(17, 3)
        assert p.image_path.name == images[a["image_id"]] and p.image_path.exists()
        x, y, w, h = a["bbox"]
        np.testing.assert_allclose(p.box, (x - 0.5, y - 0.5, x + w - 0.5, y + h - 0.5))
        # a known joint: the left wrist is COCO "left_wrist"
        if kp[k["left_wrist"], 2] > 0:
            np.testing.assert_array_equal(p.joints_2d[J["l_wrist"]], kp[k["left_wrist"], :2])
        assert p.visible[J["r_ankle"]] == (kp[k["right_ankle"], 2] > 0)
        # derived joints: midpoints, labelled only when both sources are
        for joint, (s1, s2) in zip(("pelvis", "thorax", "head"), pairs, strict=True):
            both = kp[k[s1], 2] > 0 and kp[k[s2], 2] > 0
            assert p.visible[J[joint]] == both
            if both:
                np.testing.assert_allclose(p.joints_2d[J[joint]], (kp[k[s1], :2] + kp[k[s2], :2]) / 2)
            else:
                assert np.isnan(p.joints_2d[J[joint]]).all()
        mid_sh = (kp[k["left_shoulder"], :2] + kp[k["right_shoulder"], :2]) / 2
        mid_hip = (kp[k["left_hip"], :2] + kp[k["right_hip"], :2]) / 2
        assert p.norm_length == pytest.approx(np.hypot(*(mid_sh - mid_hip)))
        assert math.isnan(p.head_length) and p.source == "coco"
    # the first annotation has all 17 labelled: (367, 81, 2) is its nose; ears at indices 3, 4
    first = persons[0]
    assert first.person_id == 442619 and first.visible.all()
    kp0 = np.array(raw["annotations"][0]["keypoints"], dtype=float).reshape(17, 3)
    np.testing.assert_allclose(first.joints_2d[J["head"]], (kp0[3, :2] + kp0[4, :2]) / 2)
    # a person with one ear unlabelled keeps an unlabelled head
    assert any(not p.visible[J["head"]] for p in persons)


def test_mpii_reader_against_raw_json():
    raw = json.loads(data_path("images/mpii/test_mpii.json").read_text())
    skipped: list[dict] = []
    persons = load_mpii(skipped=skipped)
    assert len(persons) == len(raw) == 5 and skipped == []
    # MPII order: 0 r_ankle 1 r_knee 2 r_hip 3 l_hip 4 l_knee 5 l_ankle 6 pelvis 7 thorax 8 upper_neck
    # 9 head_top 10 r_wrist 11 r_elbow 12 r_shoulder 13 l_shoulder 14 l_elbow 15 l_wrist (1-based px)
    src = {"r_ankle": 0, "r_knee": 1, "r_hip": 2, "l_hip": 3, "l_knee": 4, "l_ankle": 5, "pelvis": 6,
           "thorax": 7, "r_wrist": 10, "r_elbow": 11, "r_shoulder": 12, "l_shoulder": 13, "l_elbow": 14,
           "l_wrist": 15}
    for p, r in zip(persons, raw, strict=True):
        xy = np.array(r["joints"], dtype=float) - 1.0
        vis = np.array(r["joints_vis"]) > 0
        assert p.image_path.name == r["image"] and p.image_path.exists()
        for name, i in src.items():
            assert p.visible[J[name]] == vis[i]
            if vis[i]:
                np.testing.assert_allclose(p.joints_2d[J[name]], xy[i])
        assert p.visible[J["head"]] == (vis[8] and vis[9])
        np.testing.assert_allclose(p.joints_2d[J["head"]], (xy[8] + xy[9]) / 2)
        assert p.head_length == pytest.approx(np.hypot(*(xy[9] - xy[8])))
        assert p.norm_length == pytest.approx(np.hypot(*(xy[7] - xy[6])))
        side = 200.0 * r["scale"]
        x0, y0, x1, y1 = p.box
        assert x1 - x0 == pytest.approx(side) and y1 - y0 == pytest.approx(side)
        np.testing.assert_allclose(((x0 + x1) / 2, (y0 + y1) / 2), np.array(r["center"]) - 1.0)
    # 051423444.jpg has 14 labelled joints: both ankles missing (joints_vis 0)
    p2 = persons[2]
    assert p2.visible.sum() == 13 and not p2.visible[J["l_ankle"]] and not p2.visible[J["r_ankle"]]


def test_reader_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"image": "x.jpg", "joints": [[0, 0]] * 15, "joints_vis": [1] * 16,
                                "center": [0, 0], "scale": 1.0}]))
    with pytest.raises(ValueError, match=r"bad\.json.*'joints'"):
        load_mpii(bad)
    raw, _ = _raw_coco()
    raw["annotations"][0]["keypoints"] = raw["annotations"][0]["keypoints"][:-3]
    bad.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match=r"bad\.json: annotations\[0\].*51"):
        load_coco(bad)


# ----------------------------------------------------------------------------- PCK


def _pck_case():
    """Three persons, hand-checked: person 0 norm 10, person 1 norm 20, person 2 no norm."""
    n = 3
    gt = np.zeros((n, 15, 2))
    gt[:, :, 0] = np.arange(15) * 100.0  # joints far apart
    pred = gt.copy()
    vis = np.ones((n, 15), dtype=bool)
    norm = np.array([10.0, 20.0, np.nan])
    a = 0.5  # thresholds: 5 px and 10 px
    pred[0, J["head"]] += (3.0, 4.0)         # 5.0 px: exactly on the threshold -> hit
    pred[0, J["l_wrist"]] += (0.0, 6.0)      # 6 > 5 -> miss
    pred[0, J["r_wrist"]] = np.nan           # missing -> miss
    vis[0, J["l_ankle"]] = False
    pred[0, J["l_ankle"]] += 1000.0          # not labelled: ignored
    pred[1, J["l_wrist"]] += (9.9, 0.0)      # 9.9 <= 10 -> hit
    pred[1, J["r_wrist"]] += (0.0, 10.1)     # miss
    pred[1, J["l_knee"]] += (8.0, 6.0)       # 10.0 -> hit
    pred[2] += 1000.0                        # person without norm: not scored at all
    return pred, gt, vis, norm, a


def test_pck_hand_computed():
    pred, gt, vis, norm, a = _pck_case()
    r = pck(pred, gt, vis, norm, a)
    assert r["n_persons"] == 3 and r["n_persons_no_norm"] == 1
    assert r["counts"]["l_ankle"] == 1 and r["counts"]["head"] == 2 and r["counts"]["pelvis"] == 2
    assert r["per_joint"]["head"] == 1.0
    assert r["per_joint"]["l_wrist"] == 0.5   # person 0 miss, person 1 hit
    assert r["per_joint"]["r_wrist"] == 0.0   # NaN miss + 10.1 px miss
    assert r["per_joint"]["l_ankle"] == 1.0   # only person 1 counts
    assert r["n_counted"] == 29 and r["n_hits"] == 26
    assert r["mean"] == pytest.approx(26 / 29)
    g = group_pck(pred, gt, vis, norm, a)
    assert g["groups"]["wrists"] == pytest.approx(1 / 4)
    assert g["groups"]["ankles"] == 1.0 and g["counts"]["ankles"] == 3
    assert g["groups"]["head"] == 1.0 and g["groups"]["knees"] == 1.0
    assert g["total"] == pytest.approx((1 + 1 + 1 + 0.25 + 1 + 1 + 1) / 7)
    assert g["pooled"] == pytest.approx(22 / 25)  # 12 + 13 group joints (no pelvis/thorax), 3 wrist misses
    # a tighter alpha turns person 0's on-threshold head into a miss (person 1's is exact)
    assert pck(pred, gt, vis, norm, 0.49)["per_joint"]["head"] == 0.5


def test_pck_no_counted_joint_is_nan_and_shapes_checked():
    gt = np.zeros((1, 15, 2))
    r = pck(gt, gt, np.zeros((1, 15), bool), np.array([1.0]), 0.2)
    assert math.isnan(r["mean"]) and math.isnan(r["per_joint"]["head"])
    with pytest.raises(ValueError, match="visible"):
        pck(gt, gt, np.zeros((1, 14), bool), np.array([1.0]), 0.2)


def test_pck_table_and_csv(tmp_path):
    pred, gt, vis, norm, a = _pck_case()
    rows = {"case": group_pck(pred, gt, vis, norm, a), "strict": group_pck(pred, gt, vis, norm, 0.01)}
    md = pck_table_markdown(rows)
    lines = md.strip().splitlines()
    assert lines[0].startswith("| | Head | Shoulders | Elbows | Wrists | Hips | Knees | Ankles | Total")
    assert lines[2].split("|")[5].strip() == "25.0"        # wrists of "case"
    assert lines[2].split("|")[9].strip() == f"{100 * (6.25 / 7):.1f}"
    out = write_pck_csv(tmp_path / "pck.csv", rows)
    got = list(csv.DictReader(out.open()))
    assert [r["name"] for r in got] == ["case", "strict"]
    assert float(got[0]["wrists"]) == pytest.approx(0.25) and int(got[0]["persons"]) == 2
    assert float(got[1]["head"]) == pytest.approx(0.5) and int(got[0]["joints"]) == 25


# ----------------------------------------------------------------------------- Detection2D + evaluation plumbing


def test_detection2d_validates_and_serialises():
    j = np.arange(30, dtype=float).reshape(15, 2)
    j[3] = np.nan
    d = Detection2D(j, np.full(15, 0.5), (0, 0, 10, 10), "parts+selfocc", occluded=np.eye(15, dtype=bool)[2])
    back = json.loads(json.dumps(d.to_dict(), allow_nan=False))
    assert back["joints_2d"][3] == [None, None] and back["joints_2d"][1] == [2.0, 3.0]
    assert back["occluded"][2] is True and sum(back["occluded"]) == 1 and back["box"] == [0, 0, 10, 10]
    with pytest.raises(ValueError, match="scores"):
        Detection2D(j, np.full(15, 1.5), (0, 0, 1, 1), "parts")
    with pytest.raises(ValueError, match="front_end"):
        Detection2D(j, np.ones(15), (0, 0, 1, 1), "openpose")


def test_evaluate_photos_oracle_and_none_detectors():
    persons = load_mpii()

    def oracle(rgb, box):
        p = next(q for q in persons if q.box == box)
        assert rgb.shape[2] == 3 and rgb.dtype == np.uint8
        return Detection2D(np.nan_to_num(p.joints_2d), np.ones(15), box, "parts")

    res = evaluate_photos(oracle, persons)
    rows = pck_rows(res, "oracle")
    assert set(rows) == {"oracle MPII PCK@0.2 torso", "oracle MPII PCKh@0.5"}
    assert all(r["total"] == 1.0 and r["pooled"] == 1.0 for r in rows.values())
    none = pck_rows(evaluate_photos(lambda rgb, box: None, persons), "none")
    assert all(r["pooled"] == 0.0 for r in none.values())
    assert none["none MPII PCKh@0.5"]["per_joint"]["n_counted"] == sum(int(p.visible.sum()) for p in persons)


def test_datagen_and_photos_do_not_import_mediapipe():
    code = ("import sys, datagen, pipeline.selfocc.evaluation.photos, pipeline.selfocc.front_end.mediapipe_pose; "
            "assert 'mediapipe' not in sys.modules, 'mediapipe imported eagerly'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO_ROOT, timeout=60)


# ----------------------------------------------------------------------------- MediaPipe on real photos

try:
    import mediapipe  # noqa: F401

    HAVE_MP = True
except ImportError:  # pragma: no cover - depends on the environment
    HAVE_MP = False

needs_mp = pytest.mark.skipif(not HAVE_MP, reason="mediapipe is not importable (install: scripts/setup.sh)")


@needs_mp
def test_mediapipe_blank_image_is_none():
    from pipeline.selfocc.front_end.mediapipe_pose import detect_mediapipe

    assert detect_mediapipe(np.zeros((480, 640, 3), np.uint8)) is None
    assert detect_mediapipe(np.full((300, 300, 3), 128, np.uint8), box=(50, 50, 250, 250)) is None


@needs_mp
@pytest.mark.parametrize(("source", "person_id", "min_pck"), [
    # COCO 000000000785.jpg, a single skier: measured PCK@0.2 torso 15/15 (max error 14 px, torso 95 px)
    ("coco", 442619, 0.85),
    # MPII 052475643.jpg, two seated men side by side: the margin holds the other man, whom BlazePose
    # follows first; the retry on the bare box finds the labelled one (measured 15/15)
    ("mpii", 1, 0.85),
])
def test_mediapipe_on_real_person(source, person_id, min_pck):
    from pipeline.selfocc.front_end.mediapipe_pose import detect_mediapipe

    persons = load_coco() if source == "coco" else load_mpii()
    p = next(q for q in persons if q.person_id == person_id)
    rgb = read_rgb(p.image_path)
    det = detect_mediapipe(rgb, p.box)
    assert det is not None and det.front_end == "mediapipe" and not det.occluded.any()
    assert not det.low_confidence, det.reason
    x0, y0, x1, y1 = p.box
    tol = 0.05 * (x1 - x0)
    inside = ((det.joints_2d[:, 0] >= x0 - tol) & (det.joints_2d[:, 0] <= x1 + tol)
              & (det.joints_2d[:, 1] >= y0 - tol) & (det.joints_2d[:, 1] <= y1 + tol))
    assert inside.all(), det.joints_2d[~inside]
    assert ((det.scores >= 0) & (det.scores <= 1)).all()
    r = pck(det.joints_2d[None], p.joints_2d[None], p.visible[None], np.array([p.norm_length]), 0.2)
    assert r["mean"] >= min_pck, r["per_joint"]
    # the whole image without a box finds the same person for the single skier
    if source == "coco":
        full = detect_mediapipe(rgb)
        assert full is not None
        assert np.nanmedian(np.linalg.norm(full.joints_2d - p.joints_2d, axis=1)) < 0.2 * p.norm_length
