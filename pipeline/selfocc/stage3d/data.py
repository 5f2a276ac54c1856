"""Training data for paper A's 3D stage: CMU mocap poses in 16 views and normalised polar 2D skeletons.

Paper A, section 3.2.1 ("Extracting 3D training data", "Normalised skeleton"):

1. Frames are taken from every CMU clip (the paper: 5 random frames per sequence; here
   ``frames_per_clip`` random frames, seeded, after the clip's leading T-pose frames), mapped
   to the 15 HumanEva-style joints (``datagen/mocap/skeletons/humaneva15.json``).
2. Each pose is centred on its pelvis and turned about the vertical (world Z) so that the body,
   whose heading is measured from the hips (:func:`datagen.rigs.body_facing`), faces world -y.
   This heading-aligned, pelvis-centred frame is the **body frame** (metres, Z up, the body's
   left along +x).
3. The body is seen from 16 level cameras at azimuths ``v * 22.5`` degrees
   (:data:`datagen.rigs.VIEWS16`: 0 = in front of the person, 90 = at the person's left,
   anticlockwise seen from above), ``distance`` metres from the pelvis, looking at it. Joints
   are expressed in each camera's OpenCV frame (x right, y down, z forward, metres) and
   projected with known pinhole intrinsics (pixels, OpenCV convention).
4. Each 2D skeleton is normalised (see :func:`normalise`).

Interpretation of the normalisation (paper: translate to the hip centre, go to polar bone
coordinates ``(l, theta)``, "scale the bone lengths w.r.t. a predefined base skeleton selected
for each view"):

* translation: joints minus the pelvis (the root of the 15-joint tree);
* polar: one ``(l_b, theta_b)`` per bone ``b = (parent, child)``, ``l_b = |x_c - x_p|`` (pixels),
  ``theta_b = atan2(y_c - y_p, x_c - x_p)`` in the image (y down, so +pi/2 points down the
  image). The paper writes ``atan((x_py - x_cy) / (x_px - x_cx))`` (parent minus child); that
  is the same orientation up to pi, and atan2 keeps the full circle;
* scale: one factor ``s`` per skeleton, the least-squares fit of its bone lengths to the base
  skeleton of the view, ``s = argmin |s l - l0|^2 = <l, l0> / <l, l>``; the normalised lengths
  are ``s * l`` (dimensionless, "base units"). So translation and overall size (distance to the
  camera, subject height) are removed while the relative foreshortening of the bones, which
  carries the view and the pose, is kept;
* base skeleton of a view: per-bone median over that view's training skeletons of the 2D bone
  lengths, each skeleton first divided by its mean bone length, then rescaled to a mean bone
  length of 1 (so normalised lengths are about 1);
* feature vector: ``[s l_1..s l_B, cos theta_1..cos theta_B, sin theta_1..sin theta_B]``
  (``3 B = 42`` numbers). The angle is stored as (cos, sin) rather than theta so that the
  Gaussian kernels and mixtures do not see a 2 pi jump; :func:`denormalise` goes back with atan2.

The view classifier uses one base skeleton for all classes (the median over every view,
:attr:`ViewSet.global_base`) so that its class likelihoods live in one feature space; the view
regressors use the per-view base skeletons as the paper says.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from datagen import mocap
from datagen.core.cameras import CameraModel, from_dict
from datagen.core.paths import data_dir
from datagen.dataset.rigs import body_facing, external_camera

#: Target joint set of estimator A.
JOINT_SET = "humaneva15"

#: Number of training views and their step (paper A: 16 views, 22.5 degrees).
N_VIEWS = 16
VIEW_STEP_DEG = 360.0 / N_VIEWS

#: Clips held out of training for evaluation: three ASF/AMC takes (walk, run, slow walk) and
#: one cgspeed MotionBuilder BVH (walk). Clip id = CMU ``subject_take``.
HELD_OUT_CLIPS: tuple[str, ...] = ("35_01", "09_06", "07_05", "02_01")

#: Default camera of the training views (pixels): 1000 x 1000 image, f = 1000 px (53 deg fov).
DEFAULT_CAMERA: dict[str, Any] = {"model": "pinhole", "fx": 1000.0, "fy": 1000.0, "cx": 499.5, "cy": 499.5,
                                  "width": 1000, "height": 1000}

#: Default distance (metres) from the training cameras to the pelvis.
DEFAULT_DISTANCE_M = 5.0

_FOLDERS = (("cmu_asfamc", "*.amc", "asf/amc"), ("cmu_bvh_mb", "*.bvh", "bvh"), ("cmu_bvh_daz", "*.bvh", "bvh_daz"))
_CLIP_ID = re.compile(r"^(\d+_\d+)")


# --------------------------------------------------------------------------- skeleton


def joint_names_and_parents() -> tuple[list[str], list[int]]:
    """The 15 joint names and parent indices (-1 = root, the pelvis) of :data:`JOINT_SET`."""
    target = mocap.load_target(JOINT_SET)
    return list(target.joint_names), list(target.parents)


def bones_from_parents(parents: Sequence[int]) -> np.ndarray:
    """``(B, 2)`` int array of ``(parent, child)`` joint indices, one per non-root joint, in joint order.

    Joints must be ordered parents first (as the target files are), so that walking the bones
    in this order always reaches a parent before its children.
    """
    bones = [(int(p), c) for c, p in enumerate(parents) if p >= 0]
    for p, c in bones:
        if p >= c:
            raise ValueError(f"joint {c} comes before its parent {p}; order joints parents first")
    return np.asarray(bones, dtype=np.int64).reshape(-1, 2)


def root_index(parents: Sequence[int]) -> int:
    """Index of the single root joint."""
    roots = [i for i, p in enumerate(parents) if p < 0]
    if len(roots) != 1:
        raise ValueError(f"expected one root joint, got {roots}")
    return roots[0]


# --------------------------------------------------------------------------- clips


@dataclass(frozen=True)
class ClipFile:
    """One motion file of the data directory.

    Attributes:
        clip_id: CMU ``subject_take`` (``"07_05"``) or, when the file name has none, its stem.
        path: the ``.amc`` / ``.bvh`` file.
        fmt: ``"asf/amc"``, ``"bvh"`` (cgspeed MB, CMU units) or ``"bvh_daz"`` (centimetres).
    """

    clip_id: str
    path: Path
    fmt: str


def clip_id_of(path: str | Path) -> str:
    """``"07_05-walk.amc"`` -> ``"07_05"``; a name without a CMU id gives its stem."""
    stem = Path(path).stem
    m = _CLIP_ID.match(stem)
    return m.group(1) if m else stem


def discover_clips(root: str | Path | None = None) -> list[ClipFile]:
    """Every clip under ``root`` (default ``data_dir()/"mocap"``), one file per clip id.

    ASF/AMC is preferred when a take also exists as BVH (the cgspeed MB BVH drops the thorax
    bone length, see ``datagen/mocap/skeletons/README.md``). Sorted by clip id.
    """
    base = Path(root) if root is not None else data_dir() / "mocap"
    found: dict[str, ClipFile] = {}
    for folder, pattern, fmt in _FOLDERS:
        for path in sorted((base / folder).glob(pattern)):
            cid = clip_id_of(path)
            if cid not in found:
                found[cid] = ClipFile(cid, path, fmt)
    if not found:
        raise FileNotFoundError(f"no .amc/.bvh clips under {base} (folders {[f for f, _, _ in _FOLDERS]})")
    return [found[k] for k in sorted(found)]


def split_clips(clips: Sequence[ClipFile], held_out: Iterable[str] = HELD_OUT_CLIPS
                ) -> tuple[list[ClipFile], list[ClipFile]]:
    """``(train, held_out)`` by clip id; raises if a held-out id is not among ``clips``."""
    held = set(held_out)
    missing = held - {c.clip_id for c in clips}
    if missing:
        raise ValueError(f"held-out clip(s) {sorted(missing)} not found; clips: {[c.clip_id for c in clips]}")
    return [c for c in clips if c.clip_id not in held], [c for c in clips if c.clip_id in held]


def load_clip_joints(clip: ClipFile) -> np.ndarray:
    """``(F, 15, 3)`` HumanEva-15 joint positions (metres, world Z up), leading T-pose frames skipped."""
    motion = mocap.load(clip.path, scale="auto" if clip.fmt == "bvh_daz" else None)
    skip = motion.leading_reference_frames()
    _, canonical = mocap.to_canonical(motion)
    _, joints = mocap.to_target(canonical, JOINT_SET)
    return joints[skip:]


# --------------------------------------------------------------------------- body frame


def to_body_frame(joints_world: np.ndarray, parents: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis-centred, heading-aligned poses (the body frame) and the headings removed.

    Args:
        joints_world: ``(N, J, 3)`` metres, world Z up.
        parents: joint parents (to find the root and the hips by name order of humaneva15).

    Returns:
        ``(N, J, 3)`` body-frame joints (the body faces -y, its left is +x, Z up) and ``(N,)``
        headings (radians, the angle of the facing direction from +x that was turned away).
    """
    names, _ = joint_names_and_parents()
    root = root_index(parents)
    li, ri = names.index("l_hip"), names.index("r_hip")
    x = np.asarray(joints_world, dtype=np.float64)
    x = x - x[:, root : root + 1]
    out = np.empty_like(x)
    headings = np.empty(len(x))
    for n in range(len(x)):
        f = body_facing(x[n, li], x[n, ri])
        heading = float(np.arctan2(f[1], f[0]))
        turn = -np.pi / 2 - heading
        out[n] = x[n] @ rotation_z(turn).T
        headings[n] = heading
    return out, headings


def rotation_z(angle: float) -> np.ndarray:
    """3x3 rotation about world Z by ``angle`` radians (anticlockwise seen from above)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def view_world_to_camera(azimuth: float, distance: float = DEFAULT_DISTANCE_M) -> np.ndarray:
    """4x4 OpenCV world-to-camera of the level camera at ``azimuth`` (radians) around a body-frame pose.

    The camera looks at the pelvis (the body-frame origin) from ``distance`` metres; azimuth 0
    faces the person (see :func:`datagen.rigs.external_camera`).
    """
    return external_camera(np.zeros(3), np.array([0.0, -1.0, 0.0]), azimuth, 0.0, distance)


def view_azimuths(n_views: int = N_VIEWS) -> np.ndarray:
    """``(n_views,)`` azimuths in radians: ``v * 360 / n_views`` degrees."""
    return np.radians(np.arange(n_views) * (360.0 / n_views))


def relative_view_rotation(offset_views: int, n_views: int = N_VIEWS) -> np.ndarray:
    """3x3 rotation taking pelvis-centred OpenCV camera coordinates of view ``v`` to those of ``v + offset``.

    For level cameras it is the same for every ``v``: a rotation about the camera y axis by
    ``offset * 360 / n_views`` degrees (``tests/test_selfocc_3d.py`` checks it against the
    rig). Positive offsets move the camera anticlockwise around the person (seen from above).
    """
    R0 = view_world_to_camera(0.0)[:3, :3]
    R1 = view_world_to_camera(float(offset_views) * 2.0 * np.pi / n_views)[:3, :3]
    return R1 @ R0.T


# --------------------------------------------------------------------------- polar normalisation


def polar(pixels: np.ndarray, bones: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bone lengths (pixels) and image angles (radians, atan2 of child - parent, y down) ``(..., B)``."""
    x = np.asarray(pixels, dtype=np.float64)
    d = x[..., bones[:, 1], :] - x[..., bones[:, 0], :]
    return np.linalg.norm(d, axis=-1), np.arctan2(d[..., 1], d[..., 0])


def from_polar(lengths: np.ndarray, angles: np.ndarray, bones: np.ndarray, n_joints: int,
               root: np.ndarray | None = None, root_joint: int = 0) -> np.ndarray:
    """Joint positions ``(..., J, 2)`` from bone lengths and angles, the root joint at ``root``.

    Inverse of :func:`polar` for a tree whose bones are in parents-first order.
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    out = np.zeros((*lengths.shape[:-1], n_joints, 2))
    if root is not None:
        out[..., root_joint, :] = root
    for b, (p, c) in enumerate(bones):
        out[..., c, 0] = out[..., p, 0] + lengths[..., b] * np.cos(angles[..., b])
        out[..., c, 1] = out[..., p, 1] + lengths[..., b] * np.sin(angles[..., b])
    return out


def fit_scale(lengths: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Least-squares scale ``s = <l, l0> / <l, l>`` of bone lengths ``(..., B)`` to a base ``(B,)``."""
    lengths = np.asarray(lengths, dtype=np.float64)
    num = lengths @ np.asarray(base, dtype=np.float64)
    den = np.einsum("...b,...b->...", lengths, lengths)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)


def normalise(pixels: np.ndarray, bones: np.ndarray, base: np.ndarray, root_joint: int = 0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised polar features of 2D skeletons.

    Args:
        pixels: ``(..., J, 2)`` joints in pixels (any 2D frame with y down).
        bones: ``(B, 2)`` parent/child pairs.
        base: ``(B,)`` base skeleton bone lengths (base units) of the view.
        root_joint: the joint that becomes the origin (the pelvis).

    Returns:
        ``features (..., 3B)`` = ``[s l, cos theta, sin theta]``, the root ``(..., 2)`` in pixels and
        the scale ``s (...)`` (base units per pixel), so that
        ``denormalise(features, ..., root, s)`` gives ``pixels`` back.
    """
    x = np.asarray(pixels, dtype=np.float64)
    lengths, angles = polar(x, bones)
    s = fit_scale(lengths, base)
    feats = np.concatenate([lengths * s[..., None], np.cos(angles), np.sin(angles)], axis=-1)
    return feats, x[..., root_joint, :].copy(), s


def denormalise(features: np.ndarray, bones: np.ndarray, n_joints: int, root: np.ndarray | None = None,
                scale: np.ndarray | float = 1.0, root_joint: int = 0) -> np.ndarray:
    """2D joints ``(..., J, 2)`` from features: lengths ``max(l, 0) / scale``, angles ``atan2(sin, cos)``.

    With ``root=None`` and ``scale=1`` the skeleton is returned in base units with the root at 0
    (what the synthetic views are).
    """
    f = np.asarray(features, dtype=np.float64)
    nb = len(bones)
    if f.shape[-1] != 3 * nb:
        raise ValueError(f"features must have {3 * nb} columns, got {f.shape[-1]}")
    lengths = np.maximum(f[..., :nb], 0.0) / np.asarray(scale, dtype=np.float64)[..., None]
    angles = np.arctan2(f[..., 2 * nb :], f[..., nb : 2 * nb])
    return from_polar(lengths, angles, bones, n_joints, root, root_joint)


def base_skeleton(lengths: np.ndarray) -> np.ndarray:
    """Base skeleton ``(B,)`` from 2D bone lengths ``(N, B)``: per-bone median of ``l / mean(l)``, mean 1."""
    lengths = np.asarray(lengths, dtype=np.float64)
    rel = lengths / np.maximum(lengths.mean(axis=-1, keepdims=True), 1e-12)
    base = np.median(rel, axis=0)
    return base / base.mean()


# --------------------------------------------------------------------------- the view set


@dataclass
class ViewSet:
    """Poses seen from ``V`` views: 3D, 2D and normalised features (all views of one pose share index n).

    Attributes:
        joint_names, parents: the 15 joints and their tree.
        bones: ``(B, 2)`` parent/child joint indices.
        root: index of the pelvis.
        camera: the pinhole intrinsics of every view.
        distance: camera-to-pelvis distance, metres.
        azimuths: ``(V,)`` nominal view azimuths, radians (view class ``v``).
        jitter: ``(N,)`` azimuth offset of each pose from the nominal views, radians.
        poses_body: ``(N, J, 3)`` body-frame joints (metres, pelvis at 0, facing -y, Z up).
        world_to_camera: ``(V, N, 4, 4)`` OpenCV world(body)-to-camera of each view of each pose.
        joints_cam: ``(V, N, J, 3)`` joints in each view's OpenCV camera frame, metres.
        pixels: ``(V, N, J, 2)`` projections, pixels.
        base: ``(V, B)`` per-view base skeletons; ``global_base`` ``(B,)`` the one of all views.
        features: ``(V, N, 3B)`` normalised polar features with the per-view bases.
        class_features: ``(V, N, 3B)`` the same with ``global_base`` (view-classifier input).
        clip_ids: ``(N,)`` clip of each pose; frames: ``(N,)`` frame index within its clip.
    """

    joint_names: list[str]
    parents: list[int]
    bones: np.ndarray
    root: int
    camera: CameraModel
    distance: float
    azimuths: np.ndarray
    jitter: np.ndarray
    poses_body: np.ndarray
    world_to_camera: np.ndarray
    joints_cam: np.ndarray
    pixels: np.ndarray
    base: np.ndarray
    global_base: np.ndarray
    features: np.ndarray
    class_features: np.ndarray
    clip_ids: np.ndarray
    frames: np.ndarray

    @property
    def n_views(self) -> int:
        """Number of views ``V``."""
        return len(self.azimuths)

    @property
    def n_poses(self) -> int:
        """Number of poses ``N``."""
        return len(self.poses_body)

    def subset(self, index: np.ndarray) -> ViewSet:
        """The poses ``index`` (an index array or boolean mask), same bases."""
        idx = np.asarray(index)
        return ViewSet(
            joint_names=self.joint_names, parents=self.parents, bones=self.bones, root=self.root,
            camera=self.camera, distance=self.distance, azimuths=self.azimuths, jitter=self.jitter[idx],
            poses_body=self.poses_body[idx], world_to_camera=self.world_to_camera[:, idx],
            joints_cam=self.joints_cam[:, idx], pixels=self.pixels[:, idx], base=self.base,
            global_base=self.global_base, features=self.features[:, idx],
            class_features=self.class_features[:, idx], clip_ids=self.clip_ids[idx], frames=self.frames[idx],
        )


def sample_poses(clips: Sequence[ClipFile], frames_per_clip: int | None, seed: int = 0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World joints ``(N, J, 3)``, clip ids ``(N,)`` and frame indices ``(N,)`` of random frames.

    ``frames_per_clip`` random distinct frames per clip (all frames when None or larger than the
    clip), drawn with a generator seeded by ``seed`` and the clip id, so a clip's frames do not
    depend on which other clips are loaded.
    """
    poses, ids, frames = [], [], []
    for clip in clips:
        joints = load_clip_joints(clip)
        n = len(joints)
        if frames_per_clip is None or frames_per_clip >= n:
            pick = np.arange(n)
        else:
            digest = sum((i + 1) * ord(ch) for i, ch in enumerate(clip.clip_id))
            rng = np.random.default_rng([seed, digest])
            pick = np.sort(rng.choice(n, size=frames_per_clip, replace=False))
        poses.append(joints[pick])
        ids.extend([clip.clip_id] * len(pick))
        frames.append(pick)
    return np.concatenate(poses), np.asarray(ids), np.concatenate(frames)


def project_views(poses_body: np.ndarray, camera: CameraModel, distance: float, azimuths: np.ndarray,
                  jitter: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-to-camera ``(V, N, 4, 4)``, camera joints ``(V, N, J, 3)`` and pixels ``(V, N, J, 2)``.

    View ``v`` of pose ``n`` is the level camera at azimuth ``azimuths[v] + jitter[n]``.
    """
    n = len(poses_body)
    jitter = np.zeros(n) if jitter is None else np.asarray(jitter, dtype=np.float64)
    T = np.empty((len(azimuths), n, 4, 4))
    cam = np.empty((len(azimuths), *poses_body.shape))
    for v, a in enumerate(azimuths):
        if not np.any(jitter):
            T[v] = view_world_to_camera(float(a), distance)
        else:
            for i in range(n):
                T[v, i] = view_world_to_camera(float(a + jitter[i]), distance)
        cam[v] = np.einsum("nab,njb->nja", T[v, :, :3, :3], poses_body) + T[v, :, None, :3, 3]
    if np.any(cam[..., 2] <= 0):
        raise ValueError("a joint is behind a training camera; increase the distance")
    pix = np.asarray(camera.project(cam.reshape(-1, 3))).reshape(*cam.shape[:-1], 2)
    return T, cam, pix


def build_view_set(clips: Sequence[ClipFile], frames_per_clip: int | None = 100, *, seed: int = 0,
                   camera: dict[str, Any] | CameraModel | None = None, distance: float = DEFAULT_DISTANCE_M,
                   n_views: int = N_VIEWS, azimuth_jitter_deg: float = 0.0, base: np.ndarray | None = None,
                   global_base: np.ndarray | None = None) -> ViewSet:
    """Sample poses from ``clips``, view them from ``n_views`` cameras, normalise (module docstring).

    Args:
        clips: the clips (e.g. the training part of :func:`split_clips`).
        frames_per_clip: random frames per clip (None: all).
        seed: frame sampling and azimuth jitter seed.
        camera: pinhole spec dict or model (default :data:`DEFAULT_CAMERA`).
        distance: camera-to-pelvis distance, metres.
        n_views: number of views (16 in the paper).
        azimuth_jitter_deg: each pose's views are turned by one uniform random angle in
            ``[-j, j]`` degrees (all its views by the same angle, so view pairs stay exactly one
            step apart); 0 gives the paper's exact 16 views.
        base, global_base: base skeletons to use (pass a training set's to normalise test data
            consistently); computed from this data when None.
    """
    cam = camera if isinstance(camera, CameraModel) else from_dict(dict(camera or DEFAULT_CAMERA))
    names, parents = joint_names_and_parents()
    bones = bones_from_parents(parents)
    root = root_index(parents)
    world, ids, frames = sample_poses(clips, frames_per_clip, seed)
    body, _ = to_body_frame(world, parents)
    rng = np.random.default_rng([seed, 7919])
    jitter = np.radians(rng.uniform(-azimuth_jitter_deg, azimuth_jitter_deg, len(body))) if azimuth_jitter_deg \
        else np.zeros(len(body))
    az = view_azimuths(n_views)
    T, cam3d, pix = project_views(body, cam, distance, az, jitter)
    lengths, _ = polar(pix, bones)
    if base is None:
        base = np.stack([base_skeleton(lengths[v]) for v in range(n_views)])
    if global_base is None:
        global_base = base_skeleton(lengths.reshape(-1, len(bones)))
    feats = np.stack([normalise(pix[v], bones, base[v], root)[0] for v in range(n_views)])
    cfeats = normalise(pix, bones, global_base, root)[0]
    return ViewSet(joint_names=names, parents=parents, bones=bones, root=root, camera=cam, distance=distance,
                   azimuths=az, jitter=jitter, poses_body=body, world_to_camera=T, joints_cam=cam3d, pixels=pix,
                   base=np.asarray(base), global_base=np.asarray(global_base), features=feats,
                   class_features=cfeats, clip_ids=ids, frames=frames)


def mean_bone_lengths(poses: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """``(B,)`` mean 3D bone lengths (metres) of poses ``(N, J, 3)``: the 3D model of the lifting step."""
    d = poses[:, bones[:, 1]] - poses[:, bones[:, 0]]
    return np.linalg.norm(d, axis=-1).mean(axis=0)
