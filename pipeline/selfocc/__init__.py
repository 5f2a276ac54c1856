"""Estimator A ("selfocc"): monocular 3D pose under self-occlusion (paper A).

Paper: ``papers/A_selfocclusion_monocular_3d_pose.md``. The 2D front end (section 3.1: part
score maps, tree pictorial structures, the self-occlusion step; or MediaPipe) and the bpy-free
3D stage (sections 3.2 and 3.3). ``python -m pipeline train|evaluate|estimate --estimator
selfocc`` (:mod:`pipeline.cli.selfocc`); the choices are written down in
``docs/selfocc_estimator.md``.

Modules of the 2D front end:

* :mod:`pipeline.selfocc.front_end.part_detector` — torch part heatmaps on person crops, trained on
  PoseSynth external renders (:mod:`~pipeline.selfocc.front_end.part_detector_training`); crops and
  boxes in :mod:`~pipeline.selfocc.front_end.crops`.
* :mod:`pipeline.selfocc.front_end.pictorial` — max-sum over the HumanEva-15 tree
  (:mod:`~pipeline.selfocc.front_end.pictorial_model`), paper A's self-occlusion step; generalised
  distance transforms in :mod:`~pipeline.selfocc.front_end.distance_transform`.
* :mod:`pipeline.selfocc.front_end.detect` — ``detect_2d`` (front ends ``parts``, ``parts+selfocc``,
  ``mediapipe``); :mod:`pipeline.selfocc.front_end.mediapipe_pose`; :mod:`pipeline.selfocc.front_end.types`.

Evaluation (:mod:`pipeline.selfocc.evaluation`): ``evaluate`` + ``report`` (held-out mocap and rendered
test sets), ``front_ends`` and ``pck_report`` (PCK of the 2D front ends), ``photos`` (COCO / MPII),
``pck_tables``. One image: :mod:`pipeline.selfocc.estimate`. Shared with estimator B only through
:mod:`pipeline.common` (networks, heatmaps, metrics, checkpoints, the dataset reader).

Modules of the 3D stage:

* :mod:`pipeline.selfocc.stage3d.data` — CMU poses in 16 views, pinhole projection, normalised polar
  2D skeletons (section 3.2.1), held-out clips.
* :mod:`pipeline.selfocc.stage3d.view_classifier` — GMM per view class fitted by EM, maximum
  likelihood view of an input skeleton (section 3.2.3).
* :mod:`pipeline.selfocc.stage3d.twin_gp` — Twin Gaussian Process regression and the cascade that
  synthesises the other views (section 3.2.2, Algorithm 1).
* :mod:`pipeline.selfocc.stage3d.lift` — 3D lifting with known intrinsics, bone-angle limits,
  factorisation over the initial and synthetic views, sign borrowing (section 3.3).
* :mod:`pipeline.selfocc.stage3d.estimator` — the whole 3D stage: :class:`SelfOcc3D` (fit on a
  :class:`~pipeline.selfocc.stage3d.data.ViewSet`, ``estimate`` one 2D pose), evaluation and timing
  (``python -m pipeline.selfocc.stage3d``).

Frames and units: 3D in metres in the OpenCV camera frame (x right, y down, z forward); 2D in
pixels, OpenCV convention ((0, 0) = centre of the top-left pixel); angles in radians.
"""
