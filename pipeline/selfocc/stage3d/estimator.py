"""The whole 3D stage of paper A: 2D joints of one image -> view class -> synthetic views -> 3D pose.

    train = data.build_view_set(train_clips, frames_per_clip=100)
    model = SelfOcc3D().fit(train)
    est = model.estimate(joints_2d_px, camera)      # camera: pinhole spec dict or CameraModel
    est.joints_3d_cam                               # (15, 3) metres, OpenCV frame of the camera

Per image (:meth:`SelfOcc3D.estimate`):

1. the 2D joints (pixels) are re-imaged by the level virtual camera looking at the pelvis
   (:func:`pipeline.selfocc.stage3d.lift.centred_pixels`), as the training views are;
2. the view class is the maximum-likelihood class of the GMM view classifier on the features
   normalised with the shared base skeleton (section 3.2.3);
3. the skeleton, normalised with that view's base skeleton, seeds the cascaded TGP, which
   yields the other views one step at a time (section 3.2.2, Algorithm 1), lazily;
4. :func:`pipeline.selfocc.stage3d.lift.lift` makes the 3D pose (section 3.3), consuming only the
   synthetic views it needs;
5. where the camera's pose is known (``world_to_camera`` in the camera spec: a label's camera), the
   virtual camera of step 1 is levelled with the world's up instead of assuming a level camera
   (the camera's elevation and roll), and the pose's distance is refined from the floor contact
   (:mod:`pipeline.selfocc.stage3d.placement`; not in the paper).

``python -m pipeline.selfocc.stage3d`` fits on the training clips, evaluates on the held-out
clips (:data:`pipeline.selfocc.stage3d.data.HELD_OUT_CLIPS`) and prints seconds per image.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from datagen.core.cameras import CameraModel, Pinhole, from_dict
from pipeline.common.metrics import mpjpe, procrustes_align
from pipeline.selfocc.stage3d import data
from pipeline.selfocc.stage3d.lift import BoneAngleLimits, LiftResult, camera_up, centred_pixels, lift
from pipeline.selfocc.stage3d.placement import FloorPrior, floor_scale, fuse_scales
from pipeline.selfocc.stage3d.twin_gp import CascadedTGP
from pipeline.selfocc.stage3d.view_classifier import ViewClassifier, circular_view_error


@dataclass
class SelfOcc3DConfig:
    """Settings of the 3D stage (defaults measured on the data here; see the package report).

    Attributes:
        n_components, covariance_type, reg_covar: view classifier (paper: 50 mixtures per class).
        tgp: keyword arguments of every :class:`~pipeline.selfocc.stage3d.twin_gp.TwinGP`.
        route: cascade route, ``"shortest"`` or ``"forward"`` (paper).
        n_factorisation_views, tol_deg, length_source, perspective_passes: :func:`~pipeline.selfocc.stage3d.lift.lift`.
        limits_dilate: dilation (cells) of the bone-angle limits.
        seed: classifier seed (and of the augmentation noise).
        classifier_noise_px, classifier_noise_copies: robustness to 2D noise (not in the paper):
            the view classifier is also fitted on ``classifier_noise_copies`` copies of the
            training views with i.i.d. Gaussian noise of ``classifier_noise_px`` pixels per
            coordinate added to the 2D joints (pixels of the training camera,
            :data:`pipeline.selfocc.stage3d.data.DEFAULT_CAMERA`, where a person is about 340 px tall);
            0 = the paper's noise-free fit.
    """

    n_components: int = 50
    covariance_type: str = "diag"
    reg_covar: float = 1e-3
    tgp: dict[str, Any] = field(default_factory=lambda: {"width_scale": 1.0, "knn": 100})
    route: str = "shortest"
    n_factorisation_views: int = 8
    tol_deg: float = 30.0
    length_source: str = "factorised"
    perspective_passes: int = 2
    limits_dilate: int = 1
    seed: int = 0
    classifier_noise_px: float = 0.0
    classifier_noise_copies: int = 1


@dataclass
class Estimate3D:
    """Result of :meth:`SelfOcc3D.estimate`.

    Attributes:
        joints_3d_cam: ``(J, 3)`` metres, OpenCV frame of the input camera.
        view: estimated view class; view_posterior: ``(V,)``.
        synthetic: ``{offset: (J, 2) skeleton in base units}`` of the synthetic views made.
        lift: the :class:`~pipeline.selfocc.stage3d.lift.LiftResult`.
        seconds: wall time of each part (``classify``, ``cascade``, ``lift``, ``total``).
        joint_names: the joint names; joints_2d: ``(J, 2)`` the input pixels; camera: its spec dict.
        placement: ``{"scale", "by"}``: the factor applied along the rays to the bone-length placement
            and the cue that set it (``"lengths"`` or ``"floor+lengths"``), plus ``"camera_pose"``:
            whether the camera's elevation and roll were used.
    """

    joints_3d_cam: np.ndarray
    view: int
    view_posterior: np.ndarray
    synthetic: dict[int, np.ndarray]
    lift: LiftResult
    seconds: dict[str, float]
    joint_names: list[str] = field(default_factory=list)
    joints_2d: np.ndarray | None = None
    camera: dict[str, Any] = field(default_factory=dict)
    placement: dict[str, Any] = field(default_factory=dict)

    def to_estimate(self, image: str | None = None) -> dict[str, Any]:
        """The DESIGN.md "Estimate file" dict (``scores`` null: the 2D front end gives confidences).

        Extra fields: ``view_class``, ``view_azimuth_deg`` (camera azimuth around the person, 0 =
        in front, anticlockwise from above) and ``view_posterior``.
        """
        n = len(self.view_posterior)
        return {
            "estimator": "selfocc",
            "image": image,
            "joint_names": list(self.joint_names),
            "joints_2d": None if self.joints_2d is None else np.asarray(self.joints_2d).tolist(),
            "joints_3d_cam": np.asarray(self.joints_3d_cam).tolist(),
            "camera": dict(self.camera),
            "scores": None,
            "view_class": int(self.view),
            "view_azimuth_deg": 360.0 * self.view / n,
            "view_posterior": np.asarray(self.view_posterior).tolist(),
            "placement": dict(self.placement),
        }


class SelfOcc3D:
    """Paper A's 3D stage (module docstring)."""

    def __init__(self, config: SelfOcc3DConfig | None = None) -> None:
        self.config = config or SelfOcc3DConfig()

    def fit(self, train: data.ViewSet) -> SelfOcc3D:
        """Fit classifier, cascade, limits and the 3D model (mean bone lengths) on a training view set."""
        c = self.config
        self.bones_ = train.bones
        self.root_ = train.root
        self.n_joints_ = len(train.joint_names)
        self.joint_names_ = list(train.joint_names)
        self.n_views_ = train.n_views
        self.base_ = train.base
        self.global_base_ = train.global_base
        class_features = train.class_features
        if c.classifier_noise_px > 0 and c.classifier_noise_copies > 0:
            rng = np.random.default_rng([c.seed, 4711])
            noisy = [data.normalise(train.pixels + rng.normal(0.0, c.classifier_noise_px, train.pixels.shape),
                                    train.bones, train.global_base, train.root)[0]
                     for _ in range(c.classifier_noise_copies)]
            class_features = np.concatenate([class_features, *noisy], axis=1)
        self.classifier_ = ViewClassifier(c.n_components, c.covariance_type, c.reg_covar, seed=c.seed).fit(
            class_features)
        self.cascade_ = CascadedTGP(train.n_views, route=c.route, **c.tgp).fit(train.features)
        self.limits_ = BoneAngleLimits.fit(train.poses_body, train.bones, dilate=c.limits_dilate)
        self.model_lengths_ = data.mean_bone_lengths(train.poses_body, train.bones)
        return self

    def classify(self, pixels: np.ndarray, K: np.ndarray, up: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """View class and posterior ``(V,)`` of 2D joints (pixels) seen with intrinsics ``K`` (and the world's
        ``up`` in the camera frame; None: a level camera)."""
        pc = centred_pixels(pixels, K, self.root_, up)
        feats = data.normalise(pc, self.bones_, self.global_base_, self.root_)[0]
        labels, post = self.classifier_.classify(feats[None])
        return int(labels[0]), post[0]

    def estimate(self, pixels: np.ndarray, camera: dict[str, Any] | CameraModel, view: int | None = None,
                 synthetic_views: bool = True, camera_pose: bool = True,
                 floor_prior: FloorPrior | None = None) -> Estimate3D:
        """3D pose of one image's 2D joints ``(J, 2)`` (pixels, OpenCV convention).

        Args:
            pixels: the 15 joints in :data:`pipeline.selfocc.stage3d.data.JOINT_SET` order, all finite.
            camera: pinhole intrinsics (spec dict or model). A spec dict with ``world_to_camera`` (4x4,
                world Z up, floor at Z = 0: a label's camera) gives the camera's pose; without it the
                camera is assumed level.
            view: known view class (skips the classifier), or None.
            synthetic_views: False = ablation without synthetic views: the lift uses the input
                view alone (bone lengths of the 3D model, signs from the bone-angle limits where
                they decide, else the factorisation's default +1), no cascade is run.
            camera_pose: use ``world_to_camera`` when the spec has it (False: the paper's level camera
                and bone-length distance even then).
            floor_prior: priors of the floor-contact distance (None: :class:`FloorPrior`'s defaults).

        Raises:
            ValueError: pixels of the wrong shape or not finite, a non-pinhole camera, or a
                degenerate skeleton (all joints on one point).
        """
        cam = camera if isinstance(camera, CameraModel) else from_dict(dict(camera))
        if not isinstance(cam, Pinhole):
            raise ValueError(f"the 3D stage needs a pinhole camera, got {cam.model!r}")
        K = cam.intrinsic_matrix()
        w2c = camera.get("world_to_camera") if camera_pose and isinstance(camera, dict) else None
        up = camera_up(w2c)
        pixels = np.asarray(pixels, dtype=np.float64)
        if pixels.shape != (self.n_joints_, 2):
            raise ValueError(f"2D joints must be ({self.n_joints_}, 2) pixels, got shape {pixels.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(pixels), axis=1))
        if len(bad):
            raise ValueError(f"2D joints {[self.joint_names_[i] for i in bad]} are missing (NaN or infinite); "
                             "the 3D stage needs all joints")
        if float(np.ptp(pixels, axis=0).max()) <= 1e-6:
            raise ValueError("all 2D joints are on one point; no skeleton to lift")
        t0 = time.perf_counter()
        if view is None:
            view, post = self.classify(pixels, K, up)
        else:
            post = np.eye(self.n_views_)[view % self.n_views_]
        t1 = time.perf_counter()
        pc = centred_pixels(pixels, K, self.root_, up)
        z0 = data.normalise(pc, self.bones_, self.base_[view], self.root_)[0]
        synthetic: dict[int, np.ndarray] = {}
        cascade_time = [0.0]

        def views() -> Iterator[tuple[int, np.ndarray]]:
            gen = self.cascade_.iter_views(z0, view)
            while True:
                ts = time.perf_counter()
                try:
                    off, _, z = next(gen)
                except StopIteration:
                    return
                skel = data.denormalise(z, self.bones_, self.n_joints_, root_joint=self.root_)
                cascade_time[0] += time.perf_counter() - ts
                synthetic[off] = skel
                yield off, skel

        c = self.config
        res = lift(pixels, K, view, views() if synthetic_views else iter(()), self.bones_, self.model_lengths_,
                   self.limits_, n_views=self.n_views_, root=self.root_, n_factorisation_views=c.n_factorisation_views,
                   tol_deg=c.tol_deg, length_source=c.length_source if synthetic_views else "model",
                   perspective_passes=c.perspective_passes, up=up)
        scale, placed_by = 1.0, "lengths"
        if w2c is not None:
            floor_prior = floor_prior or FloorPrior()
            ankles = [self.joint_names_.index(n) for n in ("l_ankle", "r_ankle") if n in self.joint_names_]
            scale, placed_by = fuse_scales(floor_scale(res.joints_3d_cam, np.asarray(w2c), ankles, floor_prior),
                                           floor_prior)
        t2 = time.perf_counter()
        seconds = {"classify": t1 - t0, "cascade": cascade_time[0], "lift": t2 - t1 - cascade_time[0],
                   "total": t2 - t0}
        return Estimate3D(joints_3d_cam=res.joints_3d_cam * scale, view=view, view_posterior=post, synthetic=synthetic,
                          lift=res, seconds=seconds, joint_names=list(self.joint_names_), joints_2d=pixels.copy(),
                          camera=cam.to_dict(), placement={"scale": float(scale), "by": placed_by,
                                                           "camera_pose": w2c is not None})


def evaluate(model: SelfOcc3D, test: data.ViewSet, views: Sequence[int] | None = None,
             poses: Sequence[int] | None = None) -> dict[str, Any]:
    """Run the 3D stage on ground-truth 2D joints of a view set; errors in metres, time in seconds per image.

    ``views`` (view classes) and ``poses`` (indices) select the images (default: all).

    Returns a dict with ``view_exact``, ``view_within1`` (fractions), ``mpjpe`` (absolute),
    ``mpjpe_aligned`` (after rigid alignment: rotation + translation), ``mpjpe_aligned_scaled``
    (rotation + translation + scale), ``seconds_per_image`` (mean of ``total``),
    ``seconds_parts`` and ``views_used`` (mean number of synthetic views made per image).
    """
    views = list(range(test.n_views)) if views is None else list(views)
    idx = np.arange(test.n_poses) if poses is None else np.asarray(poses)
    cam = test.camera
    rows = []
    parts = {"classify": 0.0, "cascade": 0.0, "lift": 0.0, "total": 0.0}
    for v in views:
        for i in idx:
            est = model.estimate(test.pixels[v, i], cam)
            gt = test.joints_cam[v, i]
            rows.append((circular_view_error(est.view, v, test.n_views), mpjpe(est.joints_3d_cam, gt),
                         mpjpe(procrustes_align(est.joints_3d_cam, gt), gt),
                         mpjpe(procrustes_align(est.joints_3d_cam, gt, scale=True), gt), len(est.synthetic)))
            for k in parts:
                parts[k] += est.seconds[k]
    r = np.asarray(rows, dtype=np.float64)
    n = len(r)
    return {"n": n, "view_exact": float(np.mean(r[:, 0] == 0)), "view_within1": float(np.mean(r[:, 0] <= 1)),
            "mpjpe": float(r[:, 1].mean()), "mpjpe_aligned": float(r[:, 2].mean()),
            "mpjpe_aligned_scaled": float(r[:, 3].mean()), "seconds_per_image": parts["total"] / n,
            "seconds_parts": {k: v / n for k, v in parts.items()}, "views_used": float(r[:, 4].mean())}
