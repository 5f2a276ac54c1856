"""The embedded default body: rest skeleton, proportions and skinned mesh of a mannequin (numpy only).

Everything here is bpy-free; :mod:`datagen.blender.mannequin` turns a
:class:`BodyModel` and its :class:`BodyMesh` into a Blender armature and mesh.

Frames and units
----------------
* World = Blender world: metres, Z up, feet on the floor ``z = 0``, the body
  facing ``-Y`` (Blender's front view), T-pose with the arms horizontal along
  ``+-X``. The character's left is ``+X``. This is the frame
  :mod:`datagen.mocap.motion` maps CMU BVH files into (source ``(x, y, z)`` ->
  ``(x, -z, y)``), so a CMU rest skeleton and this body face the same way.
* The body is exactly mirror-symmetric: every right-side point is its
  left-side counterpart with ``x`` negated.

Skeleton
--------
The 31 joints, their names and their hierarchy are those of the CMU cgspeed
"MotionBuilder-friendly" BVH conversion (``mocap/cmu_bvh_mb`` in the data
directory). As in those files, some joints coincide with their parent:
``LHipJoint``, ``RHipJoint`` and ``LowerBack`` start at ``Hips``; ``Neck``,
``LeftShoulder`` and ``RightShoulder`` at ``Spine1`` (the neck base);
``LeftFingerBase`` and ``LThumb`` at ``LeftHand`` (the wrist). A joint's bone
runs from the joint (head) to its tail: the child joint where there is one
child that does not coincide with it, an explicit point otherwise (head top,
toe tips, finger and thumb tips, and short stubs for ``Hips``, ``Spine1`` and
the hands, whose children all start at their head).

Proportions
-----------
Landmark heights and segment lengths are fractions of standing height ``H``
from Drillis & Contini (1966), "Body segment parameters", Report 1166-03,
New York University, as reproduced in D. A. Winter, *Biomechanics and Motor
Control of Human Movement*, 4th ed., Wiley 2009, Fig. 4.1: shoulder
(acromion) 0.818 H, chin 0.870 H, eye 0.936 H, chest 0.720 H, elbow 0.630 H,
wrist 0.485 H, hip 0.530 H, knee 0.285 H, ankle 0.039 H, thigh 0.245 H,
shank 0.246 H, hand 0.108 H, foot length 0.152 H, foot width 0.055 H, hip
width 0.191 H, chest width 0.174 H, shoulder width 0.259 H. The figure gives
landmark (skin) heights, not joint centres; where they differ we use joint
centres and say so below (shoulder joint 0.018 H under the acromion, shoulder
joints 0.196 H apart, upper arm 0.168 H and forearm 0.142 H, which gives an
arm span of 1.03 H, the usual adult ratio, where summing the figure's arm
segments and shoulder width would give 1.14 H). Girths (radii) are rounded
adult values for a 1.75 m body expressed as fractions of H.

Variation
---------
``make_body_model(height, rng)`` with a ``numpy.random.Generator`` (or an int
seed) draws proportion factors: limb lengths within +-5 % (leg, arm, hand,
foot, shoulder and hip width), the knee and elbow split within +-3 %, head
size within +-4 %, and girth within +-15 % (one overall factor times small
per-region factors, the product clipped to +-15 %). The total height stays
exactly ``height``: the trunk absorbs the leg and head changes. The same seed
gives the same body; no rng gives the average body (all factors 1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Standing height limits accepted by :func:`make_body_model`, metres.
MIN_HEIGHT = 1.4
MAX_HEIGHT = 2.1
DEFAULT_HEIGHT = 1.75

#: The 31 CMU cgspeed joints, in BVH order (depth first).
JOINT_NAMES: tuple[str, ...] = (
    "Hips",
    "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1", "RThumb",
)

#: Parent of each joint (``None`` for the root), as in a cgspeed BVH HIERARCHY.
PARENT_NAMES: dict[str, str | None] = {
    "Hips": None,
    "LHipJoint": "Hips", "LeftUpLeg": "LHipJoint", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg",
    "LeftToeBase": "LeftFoot",
    "RHipJoint": "Hips", "RightUpLeg": "RHipJoint", "RightLeg": "RightUpLeg", "RightFoot": "RightLeg",
    "RightToeBase": "RightFoot",
    "LowerBack": "Hips", "Spine": "LowerBack", "Spine1": "Spine", "Neck": "Spine1", "Neck1": "Neck",
    "Head": "Neck1",
    "LeftShoulder": "Spine1", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm", "LeftHand": "LeftForeArm",
    "LeftFingerBase": "LeftHand", "LeftHandIndex1": "LeftFingerBase", "LThumb": "LeftHand",
    "RightShoulder": "Spine1", "RightArm": "RightShoulder", "RightForeArm": "RightArm",
    "RightHand": "RightForeArm", "RightFingerBase": "RightHand", "RightHandIndex1": "RightFingerBase",
    "RThumb": "RightHand",
}

#: Parent index of each joint of :data:`JOINT_NAMES` (-1 for the root).
PARENTS: tuple[int, ...] = tuple(
    -1 if PARENT_NAMES[n] is None else JOINT_NAMES.index(PARENT_NAMES[n]) for n in JOINT_NAMES  # type: ignore[arg-type]
)

_LR_PAIRS = (("LHipJoint", "RHipJoint"), ("LThumb", "RThumb"))


def mirror_name(name: str) -> str:
    """The joint (or part) name on the other side: ``LeftArm`` <-> ``RightArm``, ``LThumb`` <-> ``RThumb``."""
    for left, right in _LR_PAIRS:
        if name == left:
            return right
        if name == right:
            return left
    for left, right in (("Left", "Right"), ("left_", "right_")):
        if name.startswith(left):
            return right + name[len(left):]
        if name.startswith(right):
            return left + name[len(right):]
    return name


#: Body parts of the mesh. Part id = index + 1 (0 is left for "background" in masks).
PART_NAMES: tuple[str, ...] = (
    "head", "neck", "torso",
    "left_upper_arm", "left_forearm", "left_hand",
    "right_upper_arm", "right_forearm", "right_hand",
    "left_thigh", "left_shin", "left_foot",
    "right_thigh", "right_shin", "right_foot",
)
PART_IDS: dict[str, int] = {name: i + 1 for i, name in enumerate(PART_NAMES)}

#: Material groups = material slots of the mesh, in slot order.
MATERIAL_GROUPS: tuple[str, ...] = ("skin", "upper_clothing", "lower_clothing", "shoes")

#: Proportion factors drawn by :func:`make_body_model`: name -> (maximum relative deviation, std of the draw).
FACTOR_SPREADS: dict[str, tuple[float, float]] = {
    "leg": (0.05, 0.025),             # hip-joint height
    "knee_split": (0.03, 0.015),      # thigh share of the leg
    "arm": (0.05, 0.025),             # upper arm + forearm
    "elbow_split": (0.03, 0.015),     # upper-arm share of the arm
    "hand": (0.05, 0.025),
    "foot": (0.05, 0.025),
    "shoulder_width": (0.05, 0.025),
    "hip_width": (0.05, 0.025),
    "head": (0.04, 0.02),
    "girth": (0.15, 0.06),            # overall girth (all radii)
    "girth_torso": (0.06, 0.03),      # regional girth, times the overall one
    "girth_arms": (0.06, 0.03),
    "girth_legs": (0.06, 0.03),
}
#: The combined girth of a region (overall times regional) stays within this relative range.
GIRTH_LIMIT = 0.15

# --------------------------------------------------------------------------- fractions of H (average body)

# Vertical landmarks (z / H).
_Z_HIP = 0.530      # hip joint centre (Drillis & Contini: hip 0.530 H)
_Z_KNEE = 0.285     # knee
_Z_ANKLE = 0.039    # ankle
_Z_HEAD_JOINT = 0.896   # skull base (atlanto-occipital joint), between chin 0.870 and eye 0.936
_HEAD_HALF = 0.065  # half head height (chin 0.870 H to vertex 1.0 H)
# Trunk landmarks, as z / H on the average body; placed proportionally between hip joint and head joint.
_Z_TRUNK = {
    "crotch": 0.495,    # lowest torso station (the rounded bottom reaches 0.465 H, about the crotch)
    "Hips": 0.565,      # pelvis centre, 0.035 H above the hip joints
    "waist": 0.620,
    "Spine": 0.6915,    # midway between Hips and Spine1 (cgspeed LowerBack and Spine are equally long)
    "chest": 0.720,     # Drillis & Contini chest (nipple) height
    "armpit": 0.760,
    "shoulder": 0.800,  # shoulder joint centre, 0.018 H under the acromion (0.818 H)
    "Spine1": 0.818,    # neck base, at acromion height
    "torso_top": 0.815,
}
_X_HIP = 0.050          # hip joint centre, lateral (hip joints 0.10 H apart)
_X_SHOULDER = 0.098     # shoulder joint centre, lateral
_ARM = 0.310            # shoulder joint to wrist
_ELBOW_SPLIT = 0.168 / 0.310
_HAND = 0.108           # wrist to fingertip
_PALM = 0.55            # wrist to knuckle, share of the hand
_THUMB = 0.055          # wrist to thumb tip (the thumb points 45 degrees forward, as in cgspeed)
_FOOT = 0.152           # heel to toe tip
_HEEL_BACK = 0.035 / 0.152   # share of the foot behind the ankle
_BALL = 0.73            # ball of the foot (ToeBase), share of the foot from the heel
_Z_BALL = 0.0145        # ball of the foot joint height
_Z_TOE_TIP = 0.008

# Radii (fractions of H) of the average body.
_SHAPE_DEFAULTS: dict[str, float] = {
    # head ellipsoid (half width, half depth, half height) and its forward offset
    "head_rx": 0.043, "head_ry": 0.053, "head_rz": _HEAD_HALF, "head_forward": 0.008,
    "nose_r": 0.0065,
    "neck_r": 0.034,
    # torso: half width (x) and half depth (y) at each trunk station
    "torso_crotch_hw": 0.090, "torso_crotch_hd": 0.060,
    "torso_hip_hw": 0.096, "torso_hip_hd": 0.064,
    "torso_pelvis_hw": 0.091, "torso_pelvis_hd": 0.059,
    "torso_waist_hw": 0.079, "torso_waist_hd": 0.053,
    "torso_spine_hw": 0.085, "torso_spine_hd": 0.057,
    "torso_chest_hw": 0.090, "torso_chest_hd": 0.062,
    "torso_armpit_hw": 0.094, "torso_armpit_hd": 0.061,
    "torso_shoulder_hw": 0.100, "torso_shoulder_hd": 0.055,
    "torso_top_hw": 0.080, "torso_top_hd": 0.045,
    # arms
    "upper_arm_r_top": 0.028, "upper_arm_r_mid": 0.026, "upper_arm_r_elbow": 0.021,
    "forearm_r_elbow": 0.022, "forearm_r_mid": 0.023, "forearm_wrist_hw": 0.017, "forearm_wrist_ht": 0.012,
    "palm_hw": 0.0245, "palm_ht": 0.0095, "fingers_hw": 0.0215, "fingers_ht": 0.0075, "thumb_r": 0.0065,
    # legs
    "thigh_r_top": 0.047, "thigh_r_mid": 0.043, "thigh_r_knee": 0.031,
    "shin_r_knee": 0.030, "shin_r_calf": 0.033, "shin_r_ankle": 0.018,
    "foot_hw": 0.028, "heel_hw": 0.019,
    "foot_h_heel": 0.040, "foot_h_ankle": 0.052, "foot_h_instep": 0.040, "foot_h_ball": 0.026, "foot_h_toe": 0.017,
}
_TORSO_KEYS = {k for k in _SHAPE_DEFAULTS if k.startswith(("torso_", "neck_"))}
_ARM_KEYS = {k for k in _SHAPE_DEFAULTS if k.startswith(("upper_arm_", "forearm_", "palm_", "fingers_", "thumb_"))}
_LEG_KEYS = {k for k in _SHAPE_DEFAULTS if k.startswith(("thigh_", "shin_"))}


@dataclass(frozen=True, eq=False)
class BodyModel:
    """Rest pose and shape of one mannequin body (metres, world frame, see the module docstring).

    Attributes:
        height: standing height (head top above the floor), metres.
        joints: ``(31, 3)`` rest joint positions (bone heads), in :data:`JOINT_NAMES` order.
        tails: ``(31, 3)`` bone tail positions.
        connected: per joint, whether its head is exactly its parent's tail (Blender ``use_connect``).
        roll_axes: ``(31, 3)`` unit vectors the bones' local Z axes are aligned to (Blender roll): the body's
            front ``-Y`` for every bone except feet, toes and thumbs, which use up ``+Z``.
        shape: radii and other mesh dimensions, metres (keys as in the module's defaults).
        landmarks: named z heights (metres) of trunk stations used by the mesh, and ``heel_y`` (the
            heel's y, metres).
        factors: the proportion factors used (1.0 = average body).
        seed: the int seed the factors came from, ``None`` when not drawn from an int seed.
    """

    height: float
    joints: np.ndarray
    tails: np.ndarray
    connected: tuple[bool, ...]
    roll_axes: np.ndarray
    shape: dict[str, float]
    landmarks: dict[str, float]
    factors: dict[str, float]
    seed: int | None = None
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)
    parents: tuple[int, ...] = field(default=PARENTS)

    def joint(self, name: str) -> np.ndarray:
        """Rest position of joint ``name`` (bone head), metres, world frame."""
        return self.joints[self.joint_names.index(name)]

    def tail(self, name: str) -> np.ndarray:
        """Rest position of the tail of bone ``name``, metres, world frame."""
        return self.tails[self.joint_names.index(name)]

    @property
    def head_top(self) -> np.ndarray:
        """Top of the head (tail of ``Head``), metres."""
        return self.tail("Head")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (joints and tails as nested lists, metres)."""
        return {
            "height": self.height, "seed": self.seed, "factors": dict(self.factors),
            "joint_names": list(self.joint_names), "parents": list(self.parents),
            "joints": self.joints.tolist(), "tails": self.tails.tolist(), "shape": dict(self.shape),
        }


def _check_height(height: float) -> float:
    if isinstance(height, bool) or not isinstance(height, (int, float, np.floating, np.integer)):
        raise ValueError(f"height must be a number of metres in [{MIN_HEIGHT}, {MAX_HEIGHT}], got {height!r}")
    h = float(height)
    if not math.isfinite(h) or not MIN_HEIGHT <= h <= MAX_HEIGHT:
        raise ValueError(f"height must be between {MIN_HEIGHT} and {MAX_HEIGHT} m (standing adult), got {height!r}")
    return h


def sample_factors(rng: np.random.Generator) -> dict[str, float]:
    """Draw the proportion factors of :data:`FACTOR_SPREADS` (clipped normals around 1), deterministically."""
    out: dict[str, float] = {}
    for name, (limit, std) in FACTOR_SPREADS.items():
        out[name] = 1.0 + float(np.clip(rng.normal(0.0, std), -limit, limit))
    return out


def _resolve_factors(factors: Mapping[str, float] | None) -> dict[str, float]:
    out = dict.fromkeys(FACTOR_SPREADS, 1.0)
    if factors:
        unknown = set(factors) - set(out)
        if unknown:
            raise ValueError(f"unknown proportion factors {sorted(unknown)}; known: {sorted(out)}")
        out.update({k: float(v) for k, v in factors.items()})
    for name, value in out.items():
        limit = FACTOR_SPREADS[name][0]
        if not (math.isfinite(value) and abs(value - 1.0) <= limit + 1e-12):
            raise ValueError(f"proportion factor {name}={value} is outside 1 +- {limit}")
    return out


def _girth(f: dict[str, float], region: str) -> float:
    return float(np.clip(f["girth"] * f[region], 1.0 - GIRTH_LIMIT, 1.0 + GIRTH_LIMIT))


def make_body_model(height: float = DEFAULT_HEIGHT, rng: np.random.Generator | int | None = None,
                    factors: Mapping[str, float] | None = None) -> BodyModel:
    """Rest skeleton and shape of a mannequin of standing ``height`` metres.

    Args:
        height: standing height in metres, 1.4 to 2.1 (``ValueError`` otherwise). The head top is at
            exactly this height above the floor ``z = 0``.
        rng: ``None`` for the average body, or a ``numpy.random.Generator`` / int seed to draw
            proportion factors (:func:`sample_factors`). Deterministic for a seed.
        factors: explicit proportion factors (see :data:`FACTOR_SPREADS`; missing ones are 1), used instead
            of ``rng`` (e.g. to rebuild a body from stored metadata).

    Returns:
        The :class:`BodyModel`, world frame (metres, Z up, facing -Y, left = +X, T-pose).
    """
    H = _check_height(height)
    f, seed = _proportion_factors(rng, factors)
    P, T, z, y_heel = _rest_points(f)
    joints, tails = _joints_and_tails(P, T, H)
    connected = tuple(bool(p >= 0 and np.array_equal(joints[i], tails[p])) for i, p in enumerate(PARENTS))

    roll_axes = np.tile((0.0, -1.0, 0.0), (len(JOINT_NAMES), 1))
    for i, name in enumerate(JOINT_NAMES):
        if name.endswith(("Foot", "ToeBase", "Thumb")):
            roll_axes[i] = (0.0, 0.0, 1.0)

    shape = _shape(f, H)

    landmarks = {key: value * H for key, value in z.items()}
    landmarks["crotch_bottom"] = landmarks["crotch"] - 0.03 * H
    landmarks["heel_y"] = y_heel * H

    for arr in (joints, tails, roll_axes):
        arr.setflags(write=False)
    return BodyModel(height=H, joints=joints, tails=tails, connected=connected, roll_axes=roll_axes,
                     shape=shape, landmarks=landmarks, factors=f, seed=seed)


def _proportion_factors(rng: np.random.Generator | int | None,
                        factors: Mapping[str, float] | None) -> tuple[dict[str, float], int | None]:
    """The proportion factors of :func:`make_body_model` (explicit, drawn from ``rng`` or all 1) and the int seed."""
    seed: int | None = None
    if factors is not None:
        f = _resolve_factors(factors)
    elif rng is None:
        f = _resolve_factors(None)
    else:
        if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
            seed = int(rng)
            rng = np.random.default_rng(seed)
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, an int seed or None, got {type(rng).__name__}")
        f = sample_factors(rng)
    return f, seed


def _rest_points(f: dict[str, float]) -> tuple[dict[str, tuple[float, float, float]],
                                               dict[str, tuple[float, float, float]], dict[str, float], float]:
    """Left-side and centre joint positions ``P`` and explicit tails ``T`` (fractions of H) for factors ``f``.

    Also returns the trunk heights ``z`` (fractions of H, keyed as :data:`_Z_TRUNK`) and the heel's ``y``.
    """
    # ---- vertical chain (fractions of H)
    z_hip = _Z_HIP * f["leg"]
    z_ankle = _Z_ANKLE * f["foot"]
    z_knee = z_ankle + (z_hip - z_ankle) * ((_Z_KNEE - _Z_ANKLE) / (_Z_HIP - _Z_ANKLE)) * f["knee_split"]
    z_head_joint = 1.0 - (1.0 - _Z_HEAD_JOINT) * f["head"]

    def trunk(key: str) -> float:
        t = (_Z_TRUNK[key] - _Z_HIP) / (_Z_HEAD_JOINT - _Z_HIP)
        return z_hip + t * (z_head_joint - z_hip)

    z = {key: trunk(key) for key in _Z_TRUNK}
    z_neck1 = 0.5 * (z["Spine1"] + z_head_joint)

    x_hip = _X_HIP * f["hip_width"]
    x_sh = _X_SHOULDER * f["shoulder_width"]
    arm = _ARM * f["arm"]
    l_upper = arm * _ELBOW_SPLIT * f["elbow_split"]
    hand = _HAND * f["hand"]
    palm = hand * _PALM
    thumb = _THUMB * f["hand"]
    foot = _FOOT * f["foot"]
    y_heel = foot * _HEEL_BACK
    y_ball = y_heel - foot * _BALL
    y_toe = y_heel - foot

    P: dict[str, tuple[float, float, float]] = {}
    T: dict[str, tuple[float, float, float]] = {}
    P["Hips"] = (0.0, 0.0, z["Hips"])
    T["Hips"] = (0.0, 0.0, z["Hips"] + 0.5 * (z["Spine"] - z["Hips"]))
    P["LHipJoint"] = P["Hips"]
    P["LeftUpLeg"] = (x_hip, 0.0, z_hip)
    P["LeftLeg"] = (x_hip, 0.0, z_knee)
    P["LeftFoot"] = (x_hip, 0.0, z_ankle)
    P["LeftToeBase"] = (x_hip, y_ball, _Z_BALL * f["foot"])
    T["LeftToeBase"] = (x_hip, y_toe, _Z_TOE_TIP * f["foot"])
    P["LowerBack"] = P["Hips"]
    P["Spine"] = (0.0, 0.0, z["Spine"])
    P["Spine1"] = (0.0, 0.0, z["Spine1"])
    T["Spine1"] = (0.0, 0.0, z["Spine1"] + 0.5 * (z_neck1 - z["Spine1"]))
    P["Neck"] = P["Spine1"]
    P["Neck1"] = (0.0, 0.0, z_neck1)
    P["Head"] = (0.0, 0.0, z_head_joint)
    T["Head"] = (0.0, 0.0, 1.0)
    P["LeftShoulder"] = P["Spine1"]
    P["LeftArm"] = (x_sh, 0.0, z["shoulder"])
    P["LeftForeArm"] = (x_sh + l_upper, 0.0, z["shoulder"])
    x_wrist = x_sh + arm
    P["LeftHand"] = (x_wrist, 0.0, z["shoulder"])
    T["LeftHand"] = (x_wrist + 0.5 * palm, 0.0, z["shoulder"])
    P["LeftFingerBase"] = P["LeftHand"]
    P["LeftHandIndex1"] = (x_wrist + palm, 0.0, z["shoulder"])
    T["LeftHandIndex1"] = (x_wrist + hand, 0.0, z["shoulder"])
    P["LThumb"] = P["LeftHand"]
    c45 = math.sqrt(0.5)
    T["LThumb"] = (x_wrist + thumb * c45, -thumb * c45, z["shoulder"])
    return P, T, z, y_heel


def _joints_and_tails(P: Mapping[str, tuple[float, float, float]], T: Mapping[str, tuple[float, float, float]],
                      H: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint and tail positions (metres) of every joint: the right side mirrors the left; a tail is explicit
    (``T``) or the single child's joint."""
    names = JOINT_NAMES
    joints = np.zeros((len(names), 3))
    tails = np.zeros((len(names), 3))
    for i, name in enumerate(names):  # the right side is the mirror of the left
        joints[i] = P[name] if name in P else np.multiply(P[mirror_name(name)], (-1.0, 1.0, 1.0))
    joints *= H
    # tails: explicit ones, otherwise the single child
    children: dict[int, list[int]] = {i: [] for i in range(len(names))}
    for i, p in enumerate(PARENTS):
        if p >= 0:
            children[p].append(i)
    for i, name in enumerate(names):
        src = mirror_name(name)
        if name in T:
            tails[i] = np.asarray(T[name]) * H
        elif src in T and src != name:
            tails[i] = np.multiply(T[src], (-1.0, 1.0, 1.0)) * H
        else:
            kids = children[i]
            if len(kids) != 1:
                raise AssertionError(f"{name}: needs an explicit tail")  # pragma: no cover - table error
            tails[i] = joints[kids[0]]
    return joints, tails


def _shape(f: dict[str, float], H: float) -> dict[str, float]:
    """The shape parameters (metres): :data:`_SHAPE_DEFAULTS` scaled by the head, girth, foot and hand factors."""
    shape: dict[str, float] = {}
    for key, value in _SHAPE_DEFAULTS.items():
        if key.startswith("head_") or key == "nose_r":
            g = f["head"]
        elif key in _TORSO_KEYS:
            g = _girth(f, "girth_torso")
        elif key in _ARM_KEYS:
            g = _girth(f, "girth_arms")
        elif key in _LEG_KEYS:
            g = _girth(f, "girth_legs")
        elif key.startswith(("foot_", "heel_")):
            g = f["foot"]
        else:  # pragma: no cover - table error
            raise AssertionError(key)
        shape[key] = value * g * H
    # hands and feet scale with their length factor too (a longer hand is a wider hand)
    for key in ("palm_hw", "palm_ht", "fingers_hw", "fingers_ht", "thumb_r"):
        shape[key] *= f["hand"]
    return shape
