"""Import sequence files (an estimator's result on a video) as an animated armature under a camera.

:func:`import_sequence` turns a sequence file (:mod:`datagen.dataset.sequence_file`) into

* a **camera object** with the clip's camera (:func:`datagen.blender.estimate_import.apply_camera_model`,
  exact for a pinhole, an equidistant panorama for a fisheye) at the camera pose (the camera's
  ``world_to_camera``, else :data:`DEFAULT_WORLD_TO_CAMERA`), the scene's camera and resolution;
  the **video as the camera's background movie clip** (``bpy.data.movieclips``, stretched to the
  camera frame, its first frame at scene frame ``frame_start``), so the armature lines up with it;
* an **armature** parented to the camera (armature space = Blender camera frame) with one bone
  per joint ending at it (the layout of :func:`datagen.dataset.estimate_layout.bone_layout`, built
  from the first keyed frame) and **one key per frame**: source frame ``k`` is scene frame
  ``frame_start + k``. The bones are not parented to each other (the skeleton's hierarchy is kept in
  the ``posesynth_parents`` property), so every bone's pose is its own: location = its head,
  rotation = the minimal rotation of its rest direction onto the frame's, Y scale = the frame's
  length over the rest length. That makes every bone tail the frame's joint exactly (float32),
  whatever the estimator did to the bone lengths. Scene fps and frame range are the clip's.

Gaps (frames that are not ``ok``: no person, unreadable, low confidence unless
``include_low_confidence``) get no bone keys; the armature's ``posesynth_valid`` property (1/0) and
its ``hide_viewport`` / ``hide_render`` are keyed on every frame with constant interpolation, so the
armature disappears in gaps instead of showing an invented pose. ``smoothed`` picks the smoothed
joints where the file has them.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import bpy
import numpy as np
from mathutils import Matrix, Vector

from datagen.blender import compat
from datagen.core.geometry import CV_TO_BLENDER_CAMERA
from datagen.dataset import sequence_file
from datagen.dataset.estimate_layout import DEFAULT_WORLD_TO_CAMERA, MIN_BONE_LENGTH, bone_layout

#: Custom property of a sequence armature: JSON with source, fps, frame_start, keyed frames, names, parents.
SEQUENCE_PROP = "posesynth_sequence"


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 3x3 rotation of smallest angle taking unit vector ``a`` to unit vector ``b``."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _quaternion(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (Blender's mathutils conversion)."""
    return np.array(Matrix(R.tolist()).to_quaternion())


def bone_keys(rest: Mapping[str, np.ndarray], frames: list[list[Any]]) -> dict[str, dict[str, np.ndarray]]:
    """Per bone, ``location`` (K, 3), ``rotation_quaternion`` (K, 4), ``scale`` (K, 3) pose-bone values
    (bone rest frame, unparented bones) that move each rest bone onto its spec in every frame.

    ``rest``: bone name -> its rest matrix (Blender's ``matrix_local``: armature space, metres) with
    the bone's rest length as its bottom-right entry. ``frames``: K lists of :class:`BoneSpec` (one
    per bone, in the same order each frame). See the module docstring.
    """
    out: dict[str, dict[str, np.ndarray]] = {}
    for b, spec in enumerate(frames[0]):
        M0 = np.asarray(rest[spec.name], dtype=np.float64)
        R0, h0, L0 = M0[:3, :3], M0[:3, 3], float(M0[3, 3])
        loc, quat, scale = [], [], []
        for specs in frames:
            h, t = np.array(specs[b].head), np.array(specs[b].tail)
            L = float(np.linalg.norm(t - h))
            Q = _min_rotation(R0[:, 1], (t - h) / L)
            q = _quaternion(R0.T @ Q @ R0)
            if quat and float(np.dot(q, quat[-1])) < 0.0:
                q = -q  # the same rotation; keeps the F-curves continuous
            loc.append(R0.T @ (h - h0))
            quat.append(q)
            scale.append([1.0, L / L0, 1.0])
        out[spec.name] = {"location": np.array(loc), "rotation_quaternion": np.array(quat), "scale": np.array(scale)}
    return out


def _enum(name: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[name].value


def _add_curve(action: bpy.types.Action, obj: bpy.types.Object, path: str, index: int, frames: np.ndarray,
               values: np.ndarray, interpolation: str, group: str = "") -> None:
    fc = compat.new_fcurve(action, obj, path, index, group=group)
    n = len(frames)
    fc.keyframe_points.add(n)
    co = np.empty(2 * n)
    co[0::2], co[1::2] = frames, values
    fc.keyframe_points.foreach_set("co", co)
    fc.keyframe_points.foreach_set("interpolation", [_enum(interpolation)] * n)
    fc.update()


def _movie_background(camera: bpy.types.Object, seq: Mapping[str, Any], frame_start: int) -> bool:
    """The source video (or the first file of an image-sequence pattern) as the camera's background clip."""
    src = sequence_file.source_path(seq)
    if src is None:
        return False
    path = src
    if "%" in src.name:  # a pattern: Blender loads the numbered files from the first one
        first = next((f["image"] for f in seq["frames"] if f.get("image")), None)
        path = Path(first) if first else src
    if not path.is_file():
        return False
    try:
        clip = bpy.data.movieclips.load(str(path), check_existing=True)
    except RuntimeError:
        return False
    clip.frame_start = int(frame_start)
    bg = camera.data.background_images.new()
    bg.source = "MOVIE_CLIP"
    bg.clip = clip
    bg.use_camera_clip = False
    bg.frame_method = "STRETCH"
    bg.alpha = 1.0
    camera.data.show_background_images = True
    return True


def _animate(arm_obj: bpy.types.Object, action_name: str, seq: Mapping[str, Any], ks: np.ndarray,
             joints_cv: np.ndarray, frame_start: int, min_bone_length: float) -> None:
    """Build the bones from the first keyed frame and key every frame ``ks`` (joints (K, J, 3), OpenCV camera,
    metres) at scene frame ``frame_start + k``; key ``posesynth_valid`` / hiding on every frame (gaps)."""
    from datagen.blender.estimate_import import _build_bones

    names, parents = list(seq["joint_names"]), list(seq["parents"])
    joints_bl = joints_cv @ CV_TO_BLENDER_CAMERA[:3, :3].T
    layouts = [bone_layout(names, j, parents, min_bone_length) for j in joints_bl]
    rest = [type(s)(s.name, s.head, s.tail, None, False, s.roll_towards) for s in layouts[0]]
    _build_bones(arm_obj, rest)
    rest_mats = {}
    for bone in arm_obj.data.bones:
        M = np.array(bone.matrix_local, dtype=np.float64)
        M[3, 3] = float(bone.length)
        rest_mats[bone.name] = M
    keys = bone_keys(rest_mats, layouts)
    action = compat.ensure_action(arm_obj, action_name)
    frames = (ks + frame_start).astype(np.float64)
    for bone, channels in keys.items():
        pb = arm_obj.pose.bones[bone]
        pb.rotation_mode = "QUATERNION"
        for channel, values in channels.items():
            for i in range(values.shape[1]):
                _add_curve(action, arm_obj, f'pose.bones["{bone}"].{channel}', i, frames, values[:, i], "LINEAR",
                           bone)
    all_frames = np.arange(seq["frame_count"], dtype=np.float64) + frame_start
    valid = np.isin(np.arange(seq["frame_count"]), ks).astype(np.float64)
    arm_obj["posesynth_valid"] = 1.0
    _add_curve(action, arm_obj, '["posesynth_valid"]', 0, all_frames, valid, "CONSTANT")
    for prop in ("hide_viewport", "hide_render"):
        _add_curve(action, arm_obj, prop, 0, all_frames, 1.0 - valid, "CONSTANT")


def import_sequence(source: str | Path | Mapping[str, Any], scene: bpy.types.Scene | None = None, *,
                    name: str | None = None, collection: bpy.types.Collection | None = None,
                    world_to_camera: np.ndarray | None = None, smoothed: bool = True,
                    include_low_confidence: bool = False, frame_start: int = 1, background_movie: bool = True,
                    min_bone_length: float = MIN_BONE_LENGTH) -> bpy.types.Object:
    """Import a sequence file (path or dict) as an animated armature under a new camera (module docstring).

    Args:
        source: sequence file or dict (validated by :func:`datagen.dataset.sequence_file.validate_sequence`).
        scene: the scene (default: the context's); its camera, resolution, fps and frame range are set.
        name: base name of the objects (default ``"<estimator> sequence"``).
        collection: where to link the objects (default: the scene's master collection).
        world_to_camera: OpenCV 4x4 pose overriding the sequence camera's ``world_to_camera``.
        smoothed: key the smoothed joints where the file has them (else the raw ones).
        include_low_confidence: also key ``low_confidence`` frames (raw joints).
        frame_start: scene frame of source frame 0.
        background_movie: show the source video as the camera's background movie clip.
        min_bone_length: shortest bone (metres).

    Returns:
        The armature object (parent: the camera). Custom properties ``posesynth_sequence`` (JSON:
        source, fps, frame_start, keyed frames, joint names, parents), ``posesynth_estimate`` (the first
        keyed frame as an estimate, so single-pose tools work on the rest pose), ``posesynth_estimator``,
        ``posesynth_movie_loaded``, ``posesynth_parents``.
    """
    from datagen.blender.estimate_import import ESTIMATE_PROP, apply_camera_model
    from datagen.core.cameras import from_dict

    if isinstance(source, Mapping):
        seq = sequence_file.validate_sequence(source, source.get("_path"))
        if source.get("_path"):
            seq["_path"] = source["_path"]
    else:
        seq = sequence_file.read_sequence(source)
    scene = scene or bpy.context.scene
    collection = collection or scene.collection
    name = name or f"{seq['estimator']} sequence"
    ks, joints_cv = sequence_file.frame_joints(seq, smoothed, include_low_confidence)
    if not len(ks):
        raise sequence_file.SequenceFileError("no frame to animate: every frame is a gap (counts: "
                                              f"{seq.get('counts')}); try include_low_confidence",
                                              seq.get("_path"), "frames")
    T = world_to_camera if world_to_camera is not None else seq["camera"].get("world_to_camera")
    T = DEFAULT_WORLD_TO_CAMERA if T is None else np.asarray(T, dtype=np.float64)
    cam_obj = bpy.data.objects.new(f"{name} camera", bpy.data.cameras.new(f"{name} camera"))
    cam_obj.data.clip_start, cam_obj.data.clip_end = 0.01, 1000.0
    collection.objects.link(cam_obj)
    apply_camera_model(scene, cam_obj, from_dict(dict(seq["camera"])), T)
    loaded = _movie_background(cam_obj, seq, frame_start) if background_movie else False

    arm_obj = bpy.data.objects.new(name, bpy.data.armatures.new(name))
    collection.objects.link(arm_obj)
    arm_obj.parent = cam_obj
    arm_obj.matrix_parent_inverse = Matrix.Identity(4)
    arm_obj.show_in_front = True
    names, parents = list(seq["joint_names"]), list(seq["parents"])
    _animate(arm_obj, f"{name} action", seq, ks, joints_cv, frame_start, min_bone_length)
    first = next(f for f in seq["frames"] if f["frame"] == int(ks[0]))
    est = {k: v for k, v in first.items() if not k.endswith("_smoothed")}
    est.update(joint_names=names, parents=parents, joints_3d_cam=joints_cv[0].tolist(), camera=seq["camera"])
    arm_obj[ESTIMATE_PROP] = json.dumps(est)
    arm_obj[SEQUENCE_PROP] = json.dumps({"source": str(sequence_file.source_path(seq) or ""), "fps": seq["fps"],
                                         "frame_start": int(frame_start), "frame_count": seq["frame_count"],
                                         "keyed_frames": ks.tolist(), "joint_names": names, "parents": parents,
                                         "smoothed": bool(smoothed), "estimator": seq["estimator"]})
    arm_obj["posesynth_estimator"] = str(seq["estimator"])
    arm_obj["posesynth_parents"] = json.dumps(parents)
    arm_obj["posesynth_movie_loaded"] = bool(loaded)
    scene.frame_start, scene.frame_end = int(frame_start), int(frame_start + seq["frame_count"] - 1)
    fps = float(seq["fps"])
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
    scene.frame_set(int(ks[0] + frame_start))
    return arm_obj


def sequence_joints_at(arm_obj: bpy.types.Object, frame: int, world: bool = True) -> tuple[list[str], np.ndarray]:
    """Joint names and positions (J, 3, metres) of a sequence armature at source frame ``frame``: its posed
    bone tails as Blender evaluates them (``world``: Blender world; else the OpenCV camera frame)."""
    meta = json.loads(arm_obj[SEQUENCE_PROP])
    bpy.context.scene.frame_set(int(meta["frame_start"]) + int(frame))
    names = list(meta["joint_names"])
    from datagen.blender.estimate_import import tails_in_frame

    return names, tails_in_frame(arm_obj, np.array([np.array(arm_obj.pose.bones[n].tail) for n in names]), world)


def retarget_sequence(sequence: bpy.types.Object, body: str | bpy.types.Object = "mannequin",
                      scene: bpy.types.Scene | None = None, data_dir: str | Path | None = None,
                      name: str | None = None) -> bpy.types.Object:
    """Retarget an imported sequence armature (:func:`datagen.blender.sequence_import.import_sequence`) onto a
    body as an action: every keyed frame's joints (as Blender evaluates the armature there, world, metres)
    are filled (:func:`fill_canonical`) and posed exactly as in :func:`retarget_estimate`, the poses become one
    :class:`datagen.mocap.Motion` (the video's fps) retargeted with the mocap machinery and baked
    (:func:`datagen.blender.retarget.bake`) at the same scene frames; gap frames get no key. The body's
    object is moved once so that its pelvis is the estimate's at the first keyed frame. Returns the body
    (custom property ``posesynth_estimate_armature``).
    """
    from datagen import mocap
    from datagen.blender.bodies import build_body, clear_pose
    from datagen.blender.estimate_retarget import SOURCE_PROP, body_canonical_joints, rest_template
    from datagen.blender.retarget import bake, read_rig
    from datagen.bodies.bone_map import bone_map_name, load_bone_map
    from datagen.retarget.estimate import (
        EstimateRetargetError,
        canonical_names_of,
        fill_canonical,
        identity_mapping,
        pose_motion,
    )
    from datagen.retarget.transfer import retarget

    if sequence is None or SEQUENCE_PROP not in sequence:
        raise EstimateRetargetError(f"{getattr(sequence, 'name', sequence)!r} is not an imported PoseSynth sequence")
    meta = json.loads(sequence[SEQUENCE_PROP])
    scene = scene or bpy.context.scene
    saved = (scene.frame_start, scene.frame_end, scene.frame_current)
    if isinstance(body, str):
        body = build_body(body, data_dir=data_dir or None, name=name or f"{sequence.name} body",
                          collection=scene.collection)
    clear_pose(body)
    bpy.context.view_layer.update()
    template = rest_template(body)
    names, parents = mocap.canonical_joints(), mocap.canonical_parents()
    to_canon = canonical_names_of(meta["joint_names"])
    rest = np.array([template[n] for n in names])
    motions, fills = [], []
    for k in meta["keyed_frames"]:
        est_names, world = sequence_joints_at(sequence, int(k))
        known = {to_canon[n]: world[i] for i, n in enumerate(est_names) if n in to_canon}
        filled = fill_canonical(known, template)
        fills.append(filled)
        motions.append(pose_motion(names, np.array([filled[n] for n in names]), rest, parents, frames=1))
    first = motions[0]
    motion = mocap.Motion(joint_names=list(names), parents=np.array(parents), offsets=first.offsets,
                          local_rotations=np.concatenate([m.local_rotations for m in motions]),
                          translations=np.concatenate([m.translations for m in motions]), fps=float(meta["fps"]),
                          source=f"sequence {sequence.name}", scale=1.0, format="estimate")
    result = retarget(motion, read_rig(body), load_bone_map(str(bone_map_name(body))), identity_mapping(names))
    frames = np.asarray(meta["keyed_frames"], dtype=np.float64) + int(meta["frame_start"])
    bake(body, result, action_name=f"{body.name} from {sequence.name}", frames=frames)
    scene.frame_set(int(frames[0]))
    posed = body_canonical_joints(body)
    body.location = body.location + Vector(tuple(float(x) for x in fills[0]["pelvis"] - posed["pelvis"]))
    scene.frame_start, scene.frame_end = saved[0], saved[1]
    scene.frame_set(saved[2])
    body[SOURCE_PROP] = sequence.name
    return body


def import_file(path: str | Path, scene: bpy.types.Scene | None = None, *, configure_render: bool = True,
                background: bool = True, onto_body: bool = False, body: str = "mannequin",
                data_dir: str | Path | None = None) -> tuple[bpy.types.Object, bpy.types.Object | None, str]:
    """What ``posesynth.import_estimate`` does with a file: an estimate file becomes a posed armature
    (:func:`datagen.blender.estimate_import.import_estimate`, ``onto_body``:
    :func:`datagen.blender.estimate_retarget.retarget_estimate`), a
    sequence file an animated one (:func:`import_sequence`, ``onto_body``: :func:`retarget_sequence`, an
    action; when no frame is ``ok``, the ``low_confidence`` frames are keyed, with a warning). Returns
    (armature, body or None, a warning or "")."""
    from datagen.core.files import load_json

    path = Path(path)
    try:
        data = load_json(path)
    except (OSError, ValueError):
        data = None  # import_estimate reports what is wrong with the file
    if data is not None and sequence_file.is_sequence(data):
        low = not any(f.get("status") == "ok" for f in data.get("frames", []))
        arm = import_sequence(path, scene, background_movie=background, include_low_confidence=low)
        posed = retarget_sequence(arm, body, scene, data_dir) if onto_body else None
        src = json.loads(arm[SEQUENCE_PROP])["source"]
        warns = ["no frame is ok: the low-confidence frames are keyed"] if low else []
        if background and not arm["posesynth_movie_loaded"]:
            warns.append(f"video {src} not loaded; no background")
        return arm, posed, "; ".join(warns)
    from datagen.blender.estimate_import import import_estimate
    from datagen.blender.estimate_retarget import retarget_estimate

    arm = import_estimate(path, scene, configure_render=configure_render, background_image=background)
    posed = retarget_estimate(arm, body, scene, data_dir) if onto_body else None
    warn = (f"image {arm['posesynth_image']} not found; no background image"
            if arm["posesynth_image"] and not arm["posesynth_image_loaded"] else "")
    return arm, posed, warn


__all__ = ["SEQUENCE_PROP", "bone_keys", "import_file", "import_sequence", "retarget_sequence", "sequence_joints_at"]
