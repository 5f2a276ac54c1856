"""Paper A's 3D stage (pipeline/selfocc): data, GMM view classifier, Twin GP + cascade, lifting.

Closed forms used:

* TGP with ONE training pair (x1, y1), Gaussian kernels, regularisers lambda_x, lambda_y: with
  k = k_x(x, x1), u = k / (1 + lambda_x), eta = 1 + lambda_x - k u and a = 1 + lambda_y, the
  objective depends on y only through b = k_y(y, y1) in (0, 1]:
  f(b) = -2 u b - eta log(a - b^2 / a), convex, with minimiser the root of u b^2 + eta b - u a^2 = 0,
  b* = (-eta + sqrt(eta^2 + 4 u^2 a^2)) / (2 u) (for lambda -> 0, b* = k: the output lies as many
  output-kernel widths from y1 as the input lies input-kernel widths from x1). The minimisers are
  the sphere |y - y1| = w_y sqrt(-2 log b*); the gradient is radial, so BFGS started at y0 stays
  on the line through y1 and y0 and ends at y1 +- R* (y0 - y1) / |y0 - y1|.
* The TGP objective equals 2 eta KL(N_Y || N_X) up to a constant (checked against a direct KL).
* A linear map y = A x with wide kernels and small regularisers: TGP reproduces training
  outputs at training inputs and is close to A x (and to the GP mean) in between.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import check_grad
from scipy.stats import multivariate_normal

from pipeline.common.metrics import mpjpe, procrustes_align
from pipeline.selfocc.stage3d import data, lift
from pipeline.selfocc.stage3d.estimator import SelfOcc3D, SelfOcc3DConfig, evaluate
from pipeline.selfocc.stage3d.twin_gp import CascadedTGP, TwinGP, gaussian_kernel, tgp_objective
from pipeline.selfocc.stage3d.view_classifier import GaussianMixture, ViewClassifier, circular_view_error
from tests.data_sample import selfocc_clips

# --------------------------------------------------------------------------- shared small data sets


@pytest.fixture(scope="module")
def clips() -> tuple[list[data.ClipFile], list[data.ClipFile]]:
    return selfocc_clips()


@pytest.fixture(scope="module")
def train(clips) -> data.ViewSet:
    return data.build_view_set(clips[0], frames_per_clip=40, seed=0)


@pytest.fixture(scope="module")
def heldout(clips, train) -> data.ViewSet:
    return data.build_view_set(clips[1], frames_per_clip=5, seed=1, base=train.base, global_base=train.global_base)


@pytest.fixture(scope="module")
def stage(train) -> SelfOcc3D:
    return SelfOcc3D(SelfOcc3DConfig(n_components=8)).fit(train)


def camera_frame_view(points_cam0: np.ndarray, offset: int, distance: float) -> np.ndarray:
    """Joints of a view-0 camera-frame pose (pelvis on the optical axis) in the view ``offset`` camera."""
    rel = points_cam0 - points_cam0[0]
    return rel @ data.relative_view_rotation(offset).T + np.array([0.0, 0.0, distance])


# --------------------------------------------------------------------------- data


def test_clips_and_held_out_split(clips) -> None:
    tr, te = clips
    assert {c.clip_id for c in te} == set(data.HELD_OUT_CLIPS)
    assert not {c.clip_id for c in tr} & set(data.HELD_OUT_CLIPS)
    assert any(c.fmt == "bvh" for c in te) and any(c.fmt == "asf/amc" for c in te)
    ids = [c.clip_id for c in tr + te]
    assert len(ids) == len(set(ids))  # 01_01 once (ASF/AMC preferred over its BVH)
    assert data.clip_id_of("07_05-walk.amc") == "07_05" and data.clip_id_of("49_08_cartwheel.amc") == "49_08"


def test_view_set_geometry(train) -> None:
    names = train.joint_names
    assert len(names) == 15 and train.bones.shape == (14, 2) and train.features.shape[-1] == 42
    body = train.poses_body
    assert np.allclose(body[:, train.root], 0.0)
    hips = body[:, names.index("l_hip")] - body[:, names.index("r_hip")]
    assert np.all(hips[:, 0] > 0) and np.allclose(np.arctan2(hips[:, 1], hips[:, 0]), 0.0, atol=1e-9)
    # pelvis on the optical axis at the camera distance; the pinhole projection of every view
    assert np.allclose(train.joints_cam[:, :, train.root], [0.0, 0.0, train.distance])
    K = train.camera.intrinsic_matrix()
    p = train.joints_cam[5, 3]
    assert np.allclose((p / p[:, 2:]) @ K.T[:, :2], train.pixels[5, 3])
    # seen from the front (view 0) the person's left shoulder is on the image right
    ls, rs = names.index("l_shoulder"), names.index("r_shoulder")
    assert np.mean(train.pixels[0, :, ls, 0] > train.pixels[0, :, rs, 0]) > 0.95
    assert np.mean(train.pixels[8, :, ls, 0] < train.pixels[8, :, rs, 0]) > 0.95


def test_relative_view_rotation_matches_the_rig(train) -> None:
    for k in (1, 3, -2, 8):
        R = data.relative_view_rotation(k)
        a = np.radians(22.5 * k)
        assert np.allclose(R, [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]], atol=1e-12)
        for v in (0, 5, 13):
            src = train.joints_cam[v, :4] - train.joints_cam[v, :4, :1]
            dst = train.joints_cam[(v + k) % 16, :4] - train.joints_cam[(v + k) % 16, :4, :1]
            assert np.allclose(src @ R.T, dst, atol=1e-9)


def test_polar_normalisation_round_trip(train) -> None:
    rng = np.random.default_rng(3)
    pix = train.pixels[:, rng.choice(train.n_poses, 10)].reshape(-1, 15, 2)
    pix = pix + rng.normal(scale=3.0, size=pix.shape)
    for base in (train.base[2], train.global_base):
        f, root, s = data.normalise(pix, train.bones, base)
        assert np.allclose(data.denormalise(f, train.bones, 15, root, s), pix, atol=1e-9)
        # translation and scale invariance of the features
        f2, _, s2 = data.normalise(pix * 2.5 + np.array([40.0, -7.0]), train.bones, base)
        assert np.allclose(f2, f, atol=1e-12) and np.allclose(s2, s / 2.5)
        # scale fitted to the base: lengths match the base skeleton in least squares
        ln = f[:, :14]
        assert np.allclose(np.einsum("nb,nb->n", ln - base, ln), 0.0, atol=1e-9)
    lengths, angles = data.polar(pix, train.bones)
    assert np.allclose(data.from_polar(lengths, angles, train.bones, 15, pix[:, 0]), pix)
    assert np.allclose(np.mean(train.base, axis=1), 1.0)


# --------------------------------------------------------------------------- Twin GP


def test_tgp_single_pair_closed_form() -> None:
    x1, y1 = np.array([0.3, -0.2]), np.array([1.0, 2.0, -1.0])
    wx, wy = 0.7, 0.4
    rng = np.random.default_rng(0)
    for lam in (1e-8, 1e-2):
        m = TwinGP(width_x=wx, width_y=wy, reg_x=lam, reg_y=lam, knn=None, gtol=1e-10).fit(x1[None], y1[None])
        for x in (np.array([0.8, 0.1]), np.array([-0.4, 0.5])):
            k = float(gaussian_kernel(x1, x, wx)[0, 0])
            u, a = k / (1 + lam), 1 + lam
            eta = 1 + lam - k * u
            b = (-eta + np.sqrt(eta ** 2 + 4 * u * u * a * a)) / (2 * u)
            if lam < 1e-6:
                assert b == pytest.approx(k, rel=1e-6)
            radius = wy * np.sqrt(-2 * np.log(b))
            y0 = y1 + rng.normal(size=3)
            y, info = m.predict_one(x, y0)
            # on the line through y1 and y0 (either side: the objective is symmetric about y1)
            direction = (y0 - y1) / np.linalg.norm(y0 - y1)
            assert np.linalg.norm(y - y1) == pytest.approx(radius, abs=1e-5), info
            assert abs(abs(direction @ (y - y1)) - radius) < 1e-5


def test_tgp_objective_is_the_kl_divergence_and_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(80, 4))
    Y = np.tanh(X @ rng.normal(size=(4, 3)))
    m = TwinGP(knn=30, reg_x=1e-3, reg_y=1e-3).fit(X, Y)
    for _ in range(3):
        x = rng.normal(size=4)
        q = m.query(x)
        assert len(q.index) == 30
        ya, yb = rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.5
        dL = tgp_objective(ya, q)[0] - tgp_objective(yb, q)[0]
        dKL = 2 * q.eta * (m.kl(x, ya) - m.kl(x, yb))
        assert dL == pytest.approx(dKL, rel=1e-7, abs=1e-10)
        for y in (ya, yb, Y[q.index[0]] + 0.01):
            g = tgp_objective(y, q)[1]
            h = 1e-6
            fd = np.array([(tgp_objective(y + h * e, q)[0] - tgp_objective(y - h * e, q)[0]) / (2 * h)
                           for e in np.eye(3)])
            assert np.allclose(g, fd, rtol=1e-6, atol=1e-8), (g, fd)
            assert check_grad(lambda v, q=q: tgp_objective(v, q)[0], lambda v, q=q: tgp_objective(v, q)[1], y) < 1e-4


def test_tgp_linear_map_interpolates_and_approaches_the_gp() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 2))
    X = rng.uniform(-1, 1, size=(300, 3))
    Y = X @ A
    m = TwinGP(width_scale=1.0, reg_x=1e-6, reg_y=1e-6, knn=50).fit(X, Y)
    assert np.abs(m.predict(X[:20]) - Y[:20]).max() < 2e-3       # interpolates the training data
    Xt = rng.uniform(-0.8, 0.8, size=(30, 3))
    P = m.predict(Xt)
    gp = np.array([m.query(x).u @ m.query(x).Y for x in Xt])
    spread = np.ptp(Y, axis=0).max()
    assert np.abs(P - Xt @ A).max() < 0.01 * spread
    assert np.abs(P - gp).max() < 0.01 * spread
    assert np.abs(m.ridge_predict(Xt) - Xt @ A).max() < 1e-3      # the (linear) ridge start


def test_cascade_order_and_synthetic_views_beat_the_input(train, heldout) -> None:
    casc = CascadedTGP(16, width_scale=1.0, knn=60).fit(train.features)
    assert casc.offsets() == [1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6, -6, 7, -7, 8]
    assert CascadedTGP(16, route="forward").offsets() == list(range(1, 16))
    errs, ident = {}, {}
    for i in range(0, heldout.n_poses, 2):
        for v0 in (0, 6):
            views = casc.synthesise(heldout.features[v0, i], v0)
            assert sorted(views) == sorted(casc.offsets())
            for off in (1, 4, -4, 8):
                truth = data.denormalise(heldout.features[(v0 + off) % 16, i], train.bones, 15)
                pred = data.denormalise(views[off], train.bones, 15)
                same = data.denormalise(heldout.features[v0, i], train.bones, 15)
                errs.setdefault(off, []).append(np.linalg.norm(pred - truth, axis=1).mean())
                ident.setdefault(off, []).append(np.linalg.norm(same - truth, axis=1).mean())
    for off in errs:  # base units: mean bone length 1
        ratio = 0.8 if off == 1 else 0.6
        assert np.mean(errs[off]) < ratio * np.mean(ident[off]), (off, np.mean(errs[off]), np.mean(ident[off]))
    assert np.mean(errs[4]) < 0.4


# --------------------------------------------------------------------------- view classifier


def test_gmm_em_recovers_separated_components_and_is_deterministic() -> None:
    rng = np.random.default_rng(0)
    means = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 0.0], [-5.0, 4.0, 3.0]])
    X = np.concatenate([rng.normal(m, [0.5, 1.0, 0.3], size=(300, 3)) for m in means])
    for cov in ("diag", "full"):
        g = GaussianMixture(3, cov, reg_covar=1e-6, seed=4).fit(X)
        order = np.argsort(g.means_[:, 0] + 0.1 * g.means_[:, 1])
        assert np.allclose(g.means_[order], means[[2, 0, 1]], atol=0.15)
        assert np.allclose(g.weights_, 1 / 3, atol=0.02)
        g2 = GaussianMixture(3, cov, reg_covar=1e-6, seed=4).fit(X)
        assert np.array_equal(g.means_, g2.means_)
    g1 = GaussianMixture(1, "full", reg_covar=0.0).fit(X)
    ref = multivariate_normal(X.mean(0), np.cov(X.T, bias=True)).logpdf(X[:5])
    assert np.allclose(g1.score_samples(X[:5]), ref)
    gd = GaussianMixture(1, "diag", reg_covar=0.0).fit(X)
    ref = multivariate_normal(X.mean(0), np.diag(X.var(0))).logpdf(X[:5])
    assert np.allclose(gd.score_samples(X[:5]), ref)
    assert GaussianMixture(50).fit(X[:20]).n_components_ == 10


def test_view_classifier_recovers_held_out_views(train, heldout) -> None:
    vc = ViewClassifier(n_components=8, seed=0).fit(train.class_features)
    X = heldout.class_features.reshape(-1, 42)
    truth = np.repeat(np.arange(16), heldout.n_poses)
    labels, post = vc.classify(X)
    err = circular_view_error(labels, truth, 16)
    assert np.mean(err <= 1) > 0.9 and np.mean(err == 0) > 0.6
    assert np.allclose(post.sum(1), 1.0) and np.array_equal(labels, vc.predict(X))
    again = ViewClassifier(n_components=8, seed=0).fit(train.class_features)
    assert np.array_equal(again.log_likelihood(X[:5]), vc.log_likelihood(X[:5]))


# --------------------------------------------------------------------------- lifting steps


def test_bone_angle_limits(train) -> None:
    lim = lift.BoneAngleLimits.fit(train.poses_body, train.bones)
    d = train.poses_body[:, train.bones[:, 1]] - train.poses_body[:, train.bones[:, 0]]
    assert lim.allowed(d).all()                      # every training direction is inside
    assert lim.elevation_bounds_deg().shape == (14, 24, 2)
    # a bone seen only within 20 degrees of +z (body up): up allowed, down and sideways not
    rng = np.random.default_rng(0)
    tilt, az = np.radians(rng.uniform(0, 20, 500)), rng.uniform(-np.pi, np.pi, 500)
    dirs = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], axis=1)
    poses = np.zeros((500, 2, 3))
    poses[:, 1] = dirs
    one = lift.BoneAngleLimits.fit(poses, np.array([[0, 1]]), dilate=1)
    test = np.array([[[0, 0, 1.0]], [[0, 0, -1.0]], [[1.0, 0, 0]], [[0, np.sin(0.2), np.cos(0.2)]]])
    assert one.allowed(test)[:, 0].tolist() == [True, False, False, True]
    lo, hi = np.nanmin(one.elevation_bounds_deg()[0, :, 0]), np.nanmax(one.elevation_bounds_deg()[0, :, 1])
    assert 45.0 <= lo <= 60.0 and hi == 90.0


def test_factorisation_is_exact_for_orthographic_views(train) -> None:
    P = train.joints_cam[0, 7] - train.joints_cam[0, 7, 0]
    n0 = P[:, :2]
    offs = [1, -1, 4, -4, 7]
    views = [(P @ data.relative_view_rotation(k).T)[:, :2] * 3.0 for k in offs]   # another scale
    scaled = [v * lift.scale_view(v, n0, train.bones) for v in views]
    dz, ln = lift.factorise_depths(n0, scaled, [data.relative_view_rotation(k) for k in offs], train.bones)
    true = P[train.bones[:, 1]] - P[train.bones[:, 0]]
    assert np.allclose(dz, true[:, 2], atol=1e-9) and np.allclose(ln, np.linalg.norm(true, axis=1), atol=1e-9)


def test_perspective_reconstruction_is_exact_off_centre(train) -> None:
    K = train.camera.intrinsic_matrix()
    P = train.joints_cam[3, 11] + np.array([0.9, -0.3, 1.0])      # off the optical axis
    pix = (P / P[:, 2:]) @ K.T[:, :2]
    n, R_c = lift.centre_on_root(pix, K)
    assert np.allclose(n[0], 0.0, atol=1e-12) and np.allclose(R_c @ R_c.T, np.eye(3))
    Pv = P @ R_c.T                                                  # the virtual camera's frame
    lengths = np.linalg.norm(P[train.bones[:, 1]] - P[train.bones[:, 0]], axis=1)
    rays = np.c_[n, np.ones(15)]
    signs = np.array([1 if Pv[c, 2] >= rays[c] @ Pv[p] / (rays[c] @ rays[c]) else -1 for p, c in train.bones])
    J, used, short = lift.reconstruct_perspective(n, train.bones, lengths, signs, float(Pv[0, 2]))
    assert np.allclose(J @ R_c, P, atol=1e-9) and np.array_equal(used, signs) and np.allclose(short, 0.0)
    cp = lift.centred_pixels(pix, K)
    assert np.allclose(cp[0], K[:2, 2])


def _forearm_pose(train: data.ViewSet) -> tuple[np.ndarray, np.ndarray, int, int]:
    """A view-0 camera-frame pose whose left forearm points 45 deg towards the camera, and its twin
    with the forearm pointing away: identical projections (the other root of the wrist's quadratic)."""
    names = train.joint_names
    e, w = names.index("l_elbow"), names.index("l_wrist")
    b = int(np.flatnonzero(train.bones[:, 1] == w)[0])
    P = train.joints_cam[0, 0].copy()
    length = np.linalg.norm(P[w] - P[e])
    P[w] = P[e] + length * np.array([np.sqrt(0.5), 0.0, -np.sqrt(0.5)])   # towards the camera
    r = P[w] / P[w, 2]
    rr, rp = r @ r, r @ P[e]
    disc = rp * rp - rr * (P[e] @ P[e] - length ** 2)
    t_other = (rp + np.sqrt(disc)) / rr
    Q = P.copy()
    Q[w] = t_other * r
    assert np.isclose(np.linalg.norm(Q[w] - Q[e]), length) and Q[w, 2] > P[e, 2]
    return P, Q, b, w


def test_sign_ambiguity_is_resolved_by_a_synthetic_view(train) -> None:
    K = train.camera.intrinsic_matrix()
    P, Q, b, w = _forearm_pose(train)
    proj = lambda X: (X / X[:, 2:]) @ K.T[:, :2]  # noqa: E731
    assert np.allclose(proj(P), proj(Q))            # one image, two poses
    bones = train.bones
    for pose, sign, informative in ((P, -1, -2), (Q, +1, +2)):
        n, _ = lift.centre_on_root(proj(pose), K)
        rel = pose - pose[0]
        lengths = np.linalg.norm(rel[bones[:, 1]] - rel[bones[:, 0]], axis=1) / pose[0, 2]
        cand0 = lift.bone_candidates(lift.bone_vectors_2d(n, bones), lengths)
        amb0 = lift.ambiguous_parts(cand0)
        assert amb0.ambiguous[b]
        synth = []
        for off in (2, -2):  # 45 degrees either way: one sees the forearm side-on, the other end-on
            X = camera_frame_view(pose, off, pose[0, 2])
            s2d = X[:, :2] / X[:, 2:]
            synth.append((off, s2d))
            s2d = (s2d - s2d[0]) * lift.scale_view(s2d - s2d[0], n, bones)
            view = lift.ambiguous_parts(lift.bone_candidates(lift.bone_vectors_2d(s2d, bones), lengths))
            assert view.ambiguous[b] == (off != informative)
            lent = lift.borrow_signs(amb0.ambiguous, cand0, view, data.relative_view_rotation(off))
            assert lent[b] == (sign if off == informative else 0)
        # the whole lift adds views one at a time and puts the wrist on the right side
        res = lift.lift(proj(pose), K, 0, synth, bones, lengths * pose[0, 2], None, n_factorisation_views=1)
        assert res.signs[b] == sign and res.sign_source[b] == f"view{informative:+d}"
        assert np.linalg.norm(res.joints_3d_cam[w] - pose[w]) < 0.03
        other = Q if pose is P else P
        assert np.linalg.norm(res.joints_3d_cam[w] - other[w]) > 0.2


def test_lift_ground_truth_2d_recovers_the_3d_pose(train, heldout) -> None:
    K = heldout.camera.intrinsic_matrix()
    lim = lift.BoneAngleLimits.fit(train.poses_body, train.bones)
    model = data.mean_bone_lengths(train.poses_body, train.bones)
    order = [1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6, -6, 7, -7, 8]
    errs = []
    for v0 in range(0, 16, 3):
        for i in range(heldout.n_poses):
            synth = [(o, heldout.pixels[(v0 + o) % 16, i] * 0.37 + 11.0) for o in order]   # any scale/shift
            res = lift.lift(heldout.pixels[v0, i], K, v0, synth, train.bones, model, lim)
            gt = heldout.joints_cam[v0, i]
            errs.append(mpjpe(procrustes_align(res.joints_3d_cam, gt), gt))
            assert np.allclose((res.joints_3d_cam / res.joints_3d_cam[:, 2:]) @ K.T[:, :2], heldout.pixels[v0, i],
                               atol=1e-6)   # the 3D pose reprojects onto the input
    assert np.mean(errs) < 0.035 and np.percentile(errs, 90) < 0.06, (np.mean(errs), np.max(errs))


def test_procrustes_and_mpjpe() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(15, 3))
    a = 0.7
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Y = X @ R.T + np.array([1.0, 2.0, 3.0])
    assert mpjpe(procrustes_align(X, Y), Y) < 1e-9
    assert mpjpe(procrustes_align(2 * X, Y, scale=True), Y) < 1e-9


# --------------------------------------------------------------------------- the whole 3D stage


def test_whole_3d_stage_on_held_out_poses(stage, heldout) -> None:
    res = evaluate(stage, heldout, views=[0, 3, 6, 9, 12, 15], poses=range(0, heldout.n_poses, 2))
    assert res["view_within1"] > 0.8
    assert res["mpjpe_aligned"] < 0.08, res
    assert res["seconds_per_image"] > 0  # the time per image is a benchmark figure (benchmarks/estimator_speed.py)
    # one image with a known camera dict
    est = stage.estimate(heldout.pixels[2, 1], data.DEFAULT_CAMERA)
    assert est.joints_3d_cam.shape == (15, 3) and np.all(est.joints_3d_cam[:, 2] > 0)
    assert set(est.seconds) == {"classify", "cascade", "lift", "total"}
    assert len(est.synthetic) == len(est.lift.views_used) >= 8
    doc = est.to_estimate("images/x.png")
    assert doc["joint_names"] == heldout.joint_names and np.allclose(doc["joints_3d_cam"], est.joints_3d_cam)
    try:
        from datagen.dataset.estimate_file import validate_estimate
    except ImportError:  # pragma: no cover - the estimate-file module is optional here
        return
    validate_estimate(doc)
