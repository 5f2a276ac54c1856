"""Pictorial-structure inference with paper A's self-occlusion step (pipeline/selfocc/front_end/pictorial.py).

Oracles:

* distance transform: a 2-D brute force over every (p, q) pair (not separable, no envelope);
* tree max-sum: exhaustive enumeration of every configuration of a 3-joint chain and a 4-joint
  branching tree on tiny maps, with the objective written out here independently;
* fit: samples drawn from known Gaussian springs (sampling tolerances of 6 standard errors);
* self-occlusion: a hand-made layout whose boxes and overlaps are worked out by hand, and a
  constructed crossing-limbs case.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.selfocc.front_end.distance_transform import generalized_distance_transform
from pipeline.selfocc.front_end.pictorial import infer, self_occlusion_step
from pipeline.selfocc.front_end.pictorial_model import PictorialModel, humaneva15_tree

NAMES, PARENTS = humaneva15_tree()
J = {n: i for i, n in enumerate(NAMES)}


def brute_gdt(f: np.ndarray, wx: float, wy: float, m: tuple[float, float]) -> np.ndarray:
    h, w = f.shape
    qy, qx = np.mgrid[0:h, 0:w]
    out = np.empty((h, w))
    for py in range(h):
        for px in range(w):
            out[py, px] = np.max(f - wx * (qx - px - m[0]) ** 2 - wy * (qy - py - m[1]) ** 2)
    return out


def random_map(rng: np.random.Generator, h: int, w: int, case: int) -> np.ndarray:
    f = rng.normal(size=(h, w)) * rng.uniform(0.1, 20.0)
    f[rng.random((h, w)) < 0.3] = -np.inf
    if case % 3 == 0:
        f[rng.integers(h)] = -np.inf  # an all -inf row
    if case % 4 == 1:
        f[:, rng.integers(w)] = -np.inf  # an all -inf column
    if case == 7:
        f[:] = -np.inf  # the whole map
    return f


# --------------------------------------------------------------------------- distance transform


@pytest.mark.parametrize("method", ["dense", "envelope", "auto"])
@pytest.mark.parametrize("case", range(12))
def test_gdt_equals_brute_force(method: str, case: int) -> None:
    rng = np.random.default_rng(100 + case)
    h, w = (int(v) for v in rng.integers(1, 11, size=2))
    f = random_map(rng, h, w, case)
    wx, wy = (float(v) for v in rng.uniform(0.0, 3.0, size=2))
    if case % 5 == 2:
        wx = 0.0  # no spring along x
    m = (float(rng.normal() * 3), float(rng.normal() * 3))
    msg, arg = generalized_distance_transform(f, wx, wy, m, method=method)
    ref = brute_gdt(f, wx, wy, m)
    assert msg.shape == (h, w) and arg.shape == (h, w) and arg.dtype == np.int64
    fin = np.isfinite(ref)
    assert np.array_equal(np.isfinite(msg), fin)
    np.testing.assert_allclose(msg[fin], ref[fin], rtol=1e-12, atol=1e-9)
    assert np.all((arg >= 0) & (arg < h * w))
    qy, qx = np.divmod(arg, w)
    py, px = np.mgrid[0:h, 0:w]
    attained = f[qy, qx] - wx * (qx - px - m[0]) ** 2 - wy * (qy - py - m[1]) ** 2
    np.testing.assert_allclose(attained[fin], ref[fin], rtol=1e-12, atol=1e-9)
    if not fin.any():  # all -inf: the argmax is the spring's prediction
        assert np.array_equal(qx, np.clip(np.rint(px + m[0]), 0, w - 1))
        assert np.array_equal(qy, np.clip(np.rint(py + m[1]), 0, h - 1))


@pytest.mark.parametrize("method", ["dense", "envelope"])
def test_gdt_on_a_larger_map(method: str) -> None:
    rng = np.random.default_rng(7)
    f = rng.normal(size=(37, 45)) * 5.0
    f[rng.random(f.shape) < 0.5] = -np.inf
    m = (2.3, -4.7)
    msg, arg = generalized_distance_transform(f, 0.05, 0.2, m, method=method)
    ref = brute_gdt(f, 0.05, 0.2, m)
    np.testing.assert_allclose(msg, ref, rtol=1e-12, atol=1e-9)
    qy, qx = np.divmod(arg, f.shape[1])
    py, px = np.mgrid[0 : f.shape[0], 0 : f.shape[1]]
    np.testing.assert_allclose(f[qy, qx] - 0.05 * (qx - px - m[0]) ** 2 - 0.2 * (qy - py - m[1]) ** 2, ref, atol=1e-9)


def test_gdt_rejects_bad_input() -> None:
    f = np.zeros((4, 4))
    with pytest.raises(ValueError, match="weight_x"):
        generalized_distance_transform(f, -1.0, 1.0, (0, 0))
    with pytest.raises(ValueError, match="weight_y"):
        generalized_distance_transform(f, 1.0, np.nan, (0, 0))
    with pytest.raises(ValueError, match="mean"):
        generalized_distance_transform(f, 1.0, 1.0, (0, np.inf))
    with pytest.raises(ValueError, match="score"):
        generalized_distance_transform(np.full((3, 3), np.nan), 1.0, 1.0, (0, 0))
    with pytest.raises(ValueError, match="score"):
        generalized_distance_transform(np.zeros(5), 1.0, 1.0, (0, 0))
    with pytest.raises(ValueError, match="method"):
        generalized_distance_transform(f, 1.0, 1.0, (0, 0), method="fast")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- tree max-sum


def config_value(maps: np.ndarray, parents, mean, prec, cfg, u: float) -> float:
    """Objective written out directly: u * sum unaries - sum springs, cfg = [(x, y), ...]."""
    total = u * sum(maps[i, y, x] for i, (x, y) in enumerate(cfg))
    for c, a in enumerate(parents):
        if a >= 0:
            dx = cfg[c][0] - cfg[a][0] - mean[c][0]
            dy = cfg[c][1] - cfg[a][1] - mean[c][1]
            total -= prec[c][0] * dx * dx + prec[c][1] * dy * dy
    return float(total)


def enumerate_max(maps: np.ndarray, parents, mean, prec, u: float) -> float:
    """Brute-force max over every configuration (broadcast over all J locations)."""
    nJ, h, w = maps.shape
    ys, xs = np.divmod(np.arange(h * w), w)
    total = 0.0
    for i in range(nJ):
        shape = [1] * nJ
        shape[i] = h * w
        total = total + u * maps[i].ravel().reshape(shape)
    for c, a in enumerate(parents):
        if a < 0:
            continue
        sc = [1] * nJ
        sc[c] = h * w
        sa = [1] * nJ
        sa[a] = h * w
        dx = xs.reshape(sc) - xs.reshape(sa) - mean[c][0]
        dy = ys.reshape(sc) - ys.reshape(sa) - mean[c][1]
        total = total - (prec[c][0] * dx**2 + prec[c][1] * dy**2)
    return float(np.max(total))


def humaneva_model(rng: np.random.Generator, scale: float = 1.0) -> PictorialModel:
    mean = rng.normal(size=(15, 2)) * 2.0 * scale
    prec = rng.uniform(0.05, 1.0, size=(15, 2))
    return PictorialModel(parents=tuple(PARENTS), mean=mean, precision=prec, joint_names=tuple(NAMES))


@pytest.mark.parametrize("method", ["dense", "envelope"])
@pytest.mark.parametrize("seed", range(4))
def test_chain_max_sum_equals_enumeration(method: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    chain = humaneva_model(rng).subtree(["l_hip", "l_knee", "l_ankle"])
    assert chain.parents == (-1, 0, 1) and chain.joint_names == ("l_hip", "l_knee", "l_ankle")
    maps = rng.normal(size=(3, 4, 5)) * 3.0
    maps[rng.random(maps.shape) < 0.25] = -np.inf
    maps[:, 0, 0] = rng.normal(size=3)  # every map keeps a finite cell
    u = float(rng.uniform(0.5, 2.0))
    res = infer(maps, chain, self_occlusion=False, unary_weight=u, method=method)
    cfg = [tuple(int(v) for v in p) for p in res.joints]
    best = enumerate_max(maps, chain.parents, chain.mean, chain.precision, u)
    got = config_value(maps, chain.parents, chain.mean, chain.precision, cfg, u)
    assert got == pytest.approx(best, rel=1e-12, abs=1e-9)
    assert res.value == pytest.approx(best, rel=1e-12, abs=1e-9)
    assert np.array_equal(res.scores, maps[np.arange(3), res.joints[:, 1].astype(int), res.joints[:, 0].astype(int)])


@pytest.mark.parametrize("seed", range(4))
def test_branching_tree_max_sum_equals_enumeration(seed: int) -> None:
    rng = np.random.default_rng(50 + seed)
    parents = (-1, 0, 0, 2)  # root with two children, one with a grandchild
    mean = rng.normal(size=(4, 2)) * 1.5
    prec = rng.uniform(0.1, 1.5, size=(4, 2))
    model = PictorialModel(parents=parents, mean=mean, precision=prec)
    maps = rng.normal(size=(4, 3, 4)) * 2.0
    maps[rng.random(maps.shape) < 0.2] = -np.inf
    maps[:, 2, 3] = rng.normal(size=4)
    for method in ("dense", "envelope"):
        res = infer(maps, model, self_occlusion=False, method=method)
        cfg = [tuple(int(v) for v in p) for p in res.joints]
        best = enumerate_max(maps, parents, model.mean, model.precision, 1.0)
        assert config_value(maps, parents, model.mean, model.precision, cfg, 1.0) == pytest.approx(best, abs=1e-9)


def test_full_tree_with_step_maximises_the_masked_objective() -> None:
    """With the step on, the result is still the exact max-sum of the maps it used (checked on a
    sub-tree small enough to enumerate, with one map forced to collide with another)."""
    rng = np.random.default_rng(3)
    sub = humaneva_model(rng).subtree(["thorax", "l_shoulder", "r_shoulder", "head"])
    centres = [(2, 3), (4, 4), (4, 4), (2, 0)]  # thorax, l_shoulder, r_shoulder, head (x, y)
    maps = np.stack([peak(c, 5.0, size=6, sd=0.8) for c in centres]) + 0.3 * rng.normal(size=(4, 6, 6))
    maps[2] = maps[1] - 0.5  # r_shoulder's map = a weaker copy of l_shoulder's (siblings, non-adjacent)
    res = infer(maps, sub, part_radius=0.0)
    assert res.broken_edges == [(2, 1)] and res.occluded.tolist() == [False, False, True, False]
    cfg = [tuple(int(v) for v in p) for p in res.joints]
    best = enumerate_max(res.maps, sub.parents, sub.mean, sub.precision, 1.0)
    assert config_value(res.maps, sub.parents, sub.mean, sub.precision, cfg, 1.0) == pytest.approx(best, abs=1e-9)
    assert np.isfinite(res.maps[2][cfg[2][1], cfg[2][0]])


def test_all_inf_map_takes_spring_prediction() -> None:
    model = layout_model()
    model.mean[J["r_wrist"]] += (0.3, -0.4)  # non-integer spring mean: the prediction is rounded
    maps = layout_maps()
    maps[J["r_wrist"]] = -np.inf  # a leaf without evidence
    for step in (False, True):
        res = infer(maps, model, self_occlusion=step)
        pred = np.clip(np.rint(res.joints[J["r_elbow"]] + model.mean[J["r_wrist"]]), 0, 63)
        assert np.array_equal(res.joints[J["r_wrist"]], pred)
        assert res.occluded.tolist() == [n == "r_wrist" for n in NAMES]
        assert res.scores[J["r_wrist"]] == -np.inf and np.isfinite(res.value)
    # an inner part without evidence: placed where its two springs (to the shoulder and the
    # wrist) are best, the rest fixed at their peaks (brute force over its cells)
    maps = layout_maps()
    e, s, w = J["r_elbow"], J["r_shoulder"], J["r_wrist"]
    maps[e] = -np.inf
    res = infer(maps, model)
    assert res.occluded.tolist() == [n == "r_elbow" for n in NAMES]
    others = [i for i in range(15) if i != e]
    assert np.array_equal(res.joints[others], TRUE[others])
    yy, xx = np.mgrid[0:64, 0:64]
    cost = model.precision[e, 0] * (xx - TRUE[s, 0] - model.mean[e, 0]) ** 2
    cost = cost + model.precision[e, 1] * (yy - TRUE[s, 1] - model.mean[e, 1]) ** 2
    cost = cost + model.precision[w, 0] * (TRUE[w, 0] - xx - model.mean[w, 0]) ** 2
    cost = cost + model.precision[w, 1] * (TRUE[w, 1] - yy - model.mean[w, 1]) ** 2
    x, y = res.joints[e].astype(int)
    assert cost[y, x] == pytest.approx(cost.min(), abs=1e-9)


# --------------------------------------------------------------------------- fitting and I/O


def test_fit_recovers_known_springs() -> None:
    rng = np.random.default_rng(5)
    N = 20000
    true_mean = rng.normal(size=(15, 2)) * 6.0
    true_sd = rng.uniform(0.8, 3.0, size=(15, 2))
    true_sd[J["l_wrist"]] = (0.05, 2.0)  # var 0.0025 < min_var along x
    x = np.zeros((N, 15, 2))
    x[:, 0] = rng.uniform(10, 50, size=(N, 2))
    for c in range(1, 15):  # parents come before children in HumanEva-15
        x[:, c] = x[:, PARENTS[c]] + true_mean[c] + rng.normal(size=(N, 2)) * true_sd[c]
    visible = rng.random((N, 15)) > 0.1
    x[~visible] = 1e6  # garbage where invisible must be ignored
    model = PictorialModel.fit(x, visible, min_var=0.25)
    assert model.parents == tuple(PARENTS) and model.joint_names == tuple(NAMES)
    n_used = (visible[:, 1:] & visible[:, [PARENTS[c] for c in range(1, 15)]]).sum(axis=0)
    se_mean = true_sd[1:] / np.sqrt(n_used)[:, None]
    assert np.all(np.abs(model.mean[1:] - true_mean[1:]) < 6 * se_mean)
    var = 1.0 / (2.0 * model.precision[1:])
    true_var = np.maximum(true_sd[1:] ** 2, 0.25)
    se_var = true_sd[1:] ** 2 * np.sqrt(2.0 / n_used)[:, None]
    assert np.all(np.abs(var - true_var) < 6 * se_var + 1e-12)
    assert model.precision[J["l_wrist"], 0] == pytest.approx(2.0)  # clamped: 1 / (2 * 0.25)
    assert np.all(model.mean[0] == 0) and np.all(model.precision[0] == 0)


def test_fit_errors_name_the_field() -> None:
    x = np.random.default_rng(0).normal(size=(10, 15, 2))
    with pytest.raises(ValueError, match="joints"):
        PictorialModel.fit(x[:, :14])
    with pytest.raises(ValueError, match="visible"):
        PictorialModel.fit(x, np.ones((10, 14), bool))
    with pytest.raises(ValueError, match="min_var"):
        PictorialModel.fit(x, min_var=0.0)
    vis = np.ones((10, 15), bool)
    vis[:, J["r_knee"]] = False
    with pytest.raises(ValueError, match="r_hip -> r_knee"):
        PictorialModel.fit(x, vis)


def test_arrays_round_trip(tmp_path) -> None:
    model = humaneva_model(np.random.default_rng(2))
    path = tmp_path / "ps.npz"
    np.savez(path, **model.to_arrays())
    with np.load(path, allow_pickle=False) as d:
        back = PictorialModel.from_arrays(d)
    assert back.parents == model.parents and back.joint_names == model.joint_names
    assert np.array_equal(back.mean, model.mean) and np.array_equal(back.precision, model.precision)
    arrays = model.to_arrays()
    assert all(a.dtype != object for a in arrays.values())
    for key, bad, match in [
        ("mean", None, "mean"),
        ("precision", np.ones((15, 3)), "precision"),
        ("precision", -np.ones((15, 2)), "precision"),
        ("parents", np.array([0.5] * 15), "parents"),
        ("parents", np.zeros(15, int), "root"),
        ("joint_names", np.array(["a"] * 15), "joint_names"),
    ]:
        d = dict(arrays)
        if bad is None:
            del d[key]
        else:
            d[key] = bad
        with pytest.raises(ValueError, match=match):
            PictorialModel.from_arrays(d)


def test_subtree_must_be_connected() -> None:
    model = humaneva_model(np.random.default_rng(0))
    with pytest.raises(ValueError, match="sub-tree"):
        model.subtree(["l_hip", "l_ankle"])
    with pytest.raises(ValueError, match="unknown joint"):
        model.subtree(["l_hip", "tail"])


# --------------------------------------------------------------------------- self-occlusion


def test_boxes_and_overlap_by_hand() -> None:
    """Top-5 cells, padded boxes and intersection over the smaller area, worked out by hand."""
    model = PictorialModel(parents=(-1, 2, 0), mean=np.zeros((3, 2)), precision=np.zeros((3, 2)))
    assert not model.adjacent(0, 1)  # 1 is 0's grandchild
    maps = np.zeros((3, 30, 30))
    maps[0, 20, 10:15] = 5.0  # a row of 5: box [8.5, 15.5] x [18.5, 21.5] with r = 1, area 21
    maps[1, 19:24, 13] = 5.0  # a column of 5: box [11.5, 14.5] x [17.5, 24.5], area 21
    # part 2: a constant map, top-5 by the lower flat index = cells (0..4, 0); box clipped at -0.5
    step = self_occlusion_step(maps, model, k=5, sigma=0.15, part_radius=1.0)
    np.testing.assert_allclose(step.boxes[0], [8.5, 18.5, 15.5, 21.5])
    np.testing.assert_allclose(step.boxes[1], [11.5, 17.5, 14.5, 24.5])
    np.testing.assert_allclose(step.boxes[2], [-0.5, -0.5, 5.5, 1.5])
    assert step.overlap[0, 1] == pytest.approx(9.0 / 21.0) and step.overlap[1, 0] == step.overlap[0, 1]
    assert step.overlap[0, 2] == 0.0 and np.all(np.diag(step.overlap) == 0)
    # 0 and 1 are not adjacent: 9/21 > 0.15, equal best scores (5 = 5) and equal top-k
    # means -> the higher index (1) is occluded on the 3 x 3 overlap cells x 12..14, y 19..21
    assert step.broken_edges == [(1, 0)] and step.occluded.tolist() == [False, True, False]
    lost = ~np.isfinite(step.maps[1])
    expect = np.zeros((30, 30), bool)
    expect[19:22, 12:15] = True
    assert np.array_equal(lost, expect)
    assert np.isfinite(step.maps[0]).all() and np.isfinite(step.maps[2]).all()
    # made adjacent (1 child of 0), the same pair is not examined
    chain = PictorialModel(parents=(-1, 0, 0), mean=np.zeros((3, 2)), precision=np.zeros((3, 2)))
    assert chain.adjacent(0, 1)
    step_adj = self_occlusion_step(maps, chain, part_radius=1.0)
    assert step_adj.broken_edges == [] and np.isfinite(step_adj.maps).all()


# A standing figure in a 64 x 64 map (x, y cells), joints well apart except along the tree.
LAYOUT = {
    "pelvis": (32, 34), "thorax": (32, 20), "head": (32, 10),
    "l_shoulder": (40, 20), "l_elbow": (48, 26), "l_wrist": (52, 34),
    "r_shoulder": (24, 20), "r_elbow": (16, 26), "r_wrist": (12, 34),
    "l_hip": (38, 36), "l_knee": (40, 46), "l_ankle": (41, 57),
    "r_hip": (26, 36), "r_knee": (24, 46), "r_ankle": (23, 57),
}  # fmt: skip
TRUE = np.array([LAYOUT[n] for n in NAMES], dtype=np.float64)


def peak(centre, amplitude: float, size: int = 64, sd: float = 1.5) -> np.ndarray:
    yy, xx = np.mgrid[0:size, 0:size]
    return amplitude - ((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2 * sd * sd)


def layout_model(wrist_precision: float = 0.001) -> PictorialModel:
    mean = np.zeros((15, 2))
    prec = np.full((15, 2), 0.05)
    for c, a in enumerate(PARENTS):
        if a >= 0:
            mean[c] = TRUE[c] - TRUE[a]
    prec[J["r_wrist"]] = wrist_precision  # a loose spring: the unary decides
    return PictorialModel(parents=tuple(PARENTS), mean=mean, precision=prec, joint_names=tuple(NAMES))


def layout_maps() -> np.ndarray:
    return np.stack([peak(TRUE[i], 10.0) for i in range(15)])


def test_non_overlapping_maps_unchanged_by_the_step() -> None:
    model = layout_model()
    maps = layout_maps()
    on, off = infer(maps, model, self_occlusion=True), infer(maps, model, self_occlusion=False)
    assert np.array_equal(on.joints, off.joints) and np.array_equal(on.joints, TRUE)
    assert on.broken_edges == [] and not on.occluded.any() and not off.occluded.any()
    np.testing.assert_array_equal(on.overlap, off.overlap)
    # adjacent parts do overlap (pelvis / hips) but are never examined
    assert on.overlap[J["pelvis"], J["l_hip"]] > 0.15
    nonadj = np.array([[not model.adjacent(i, j) and i != j for j in range(15)] for i in range(15)])
    assert on.overlap[nonadj].max() <= 0.15


@pytest.mark.parametrize("rule", ["part", "pixel"])
def test_crossing_limbs_resolved_by_the_step(rule: str) -> None:
    """The right wrist's detector fires strongly on the left wrist (amplitude 8 < the left's 10)
    and weakly (5) at its true place; its spring is loose. Without the step both wrists take the
    same cells; with it the right wrist is occluded there and moves to its true place."""
    model = layout_model()
    maps = layout_maps()
    maps[J["r_wrist"]] = np.maximum(peak(TRUE[J["l_wrist"]], 8.0), peak(TRUE[J["r_wrist"]], 5.0))
    off = infer(maps, model, self_occlusion=False)
    assert np.abs(off.joints[J["r_wrist"]] - off.joints[J["l_wrist"]]).max() <= 1
    assert np.array_equal(off.joints[J["l_wrist"]], TRUE[J["l_wrist"]])
    on = infer(maps, model, self_occlusion=True, occlusion_rule=rule)
    assert on.overlap[J["l_wrist"], J["r_wrist"]] == pytest.approx(1.0)
    assert on.occluded[J["r_wrist"]] and on.occluded.sum() == 1
    assert on.broken_edges == [(J["r_wrist"], J["l_wrist"])]
    assert np.abs(on.joints[J["r_wrist"]] - TRUE[J["r_wrist"]]).max() <= 1
    others = [i for i in range(15) if i != J["r_wrist"]]
    assert np.array_equal(on.joints[others], TRUE[others])
    assert on.scores[J["r_wrist"]] == pytest.approx(5.0, abs=0.5)


def test_infer_rejects_bad_input() -> None:
    model = layout_model()
    maps = layout_maps()
    with pytest.raises(ValueError, match="score_maps"):
        infer(maps[:14], model)
    with pytest.raises(ValueError, match="score_maps"):
        infer(np.where(maps > 9.9, np.nan, maps), model)
    with pytest.raises(ValueError, match="unary_weight"):
        infer(maps, model, unary_weight=0.0)
    with pytest.raises(ValueError, match="k must"):
        infer(maps, model, k=0)
    with pytest.raises(ValueError, match="sigma"):
        infer(maps, model, sigma=1.5)
    with pytest.raises(ValueError, match="occlusion_rule"):
        infer(maps, model, occlusion_rule="area")  # type: ignore[arg-type]


def test_double_counted_scores_fire_on_both_limbs() -> None:
    """The ablation's weak scores: a left part's map peaks on the right limb's evidence as well (and the right
    part's on the left's), centre parts keep their own peak; everything is blurred (lower, wider peaks)."""
    from datagen.mocap import load_target
    from pipeline.selfocc.front_end.detect import double_counted

    names = list(load_target("humaneva15").joint_names)
    hm = np.zeros((15, 32, 32), np.float32)
    lw, rw, head = names.index("l_wrist"), names.index("r_wrist"), names.index("head")
    hm[lw, 5, 20] = 1.0   # the left wrist's detector fires only on (x=20, y=5)
    hm[rw, 25, 8] = 1.0   # the right wrist's only on (x=8, y=25)
    hm[head, 3, 16] = 1.0
    weak = double_counted(hm, sigma=1.5)
    assert weak.shape == hm.shape
    for j in (lw, rw):  # both wrists now score both places equally
        assert np.isclose(weak[j, 5, 20], weak[j, 25, 8]) and weak[j, 5, 20] > 0.05
    assert np.unravel_index(np.argmax(weak[head]), (32, 32)) == (3, 16) and weak[head, 25, 8] == 0.0
    assert weak[head].max() < 1.0 and np.count_nonzero(weak[head] > 1e-3) > 1  # blurred
