"""Estimator B ("fisheye"): egocentric 3D pose from one fisheye image with automatic calibration.

Paper B (``papers/B_fisheye_autocalibration_egocentric_pose.md``): a ResNet + 3 deconvolutions
predicts 16 xR-EgoPose joint heatmaps (64 x 64 from a 256 x 256 image); soft-argmax turns them
into 2D joints that a Martinez-style residual MLP lifts to 3D joints in the camera frame, while a
second MLP branch predicts the fisheye intrinsics (f, cx, cy, k1, k2). During training the 3D
joints are reprojected with the *predicted* intrinsics through :func:`datagen.core.cameras.
kannala_brandt_project` and compared with the 2D ground truth (the auto-calibration loss L_ac).

Modules:

* :mod:`pipeline.fisheye.model` — :class:`FisheyeConfig`, :class:`FisheyePoseNet` (image ->
  heatmaps, 2D, 3D, intrinsics) and :class:`LiftingCalibrationNet` (2D joints -> 3D, intrinsics).
* :mod:`pipeline.fisheye.losses` — L_3D, L_ac, the weighted total (heatmap targets and MSE:
  :mod:`pipeline.common.heatmaps`; the ResNet and deconvolution head: :mod:`pipeline.common.nets`).
* :mod:`pipeline.fisheye.mocap_pretrain` — (2D fisheye, 3D camera, intrinsics) pairs made from CMU
  mocap without rendering, for pre-training the lifting + calibration part.
* :mod:`pipeline.fisheye.train` — training step and loop; :mod:`pipeline.fisheye.checkpoint` —
  checkpoints; :mod:`pipeline.fisheye.evaluate` — MPJPE evaluation.
* :mod:`pipeline.fisheye.experiment` (+ ``experiment_settings``, ``experiment_report``) — the
  shipped model's recipe and report.
* :mod:`pipeline.fisheye.estimate` — one image -> estimate-file dict (DESIGN.md "Estimate file").
* :mod:`pipeline.cli.fisheye` — ``train`` / ``evaluate`` / ``estimate`` argument parsers and runners
  (``python -m pipeline.fisheye ...``; reusable by ``python -m pipeline``).

Frames and units everywhere: 3D in metres in the OpenCV camera frame (x right, y down, z forward);
pixels in the OpenCV convention ((0, 0) = centre of the top-left pixel) of the network input image.
"""
