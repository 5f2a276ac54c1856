"""The bodies PoseSynth renders, as skeletons for mocap pairs (bpy-free): body-proportion augmentation.

A rendered sample's 3D joints are not the CMU skeleton's: datagen retargets the take onto the
sample's body rig (:func:`datagen.retarget.transfer.retarget`) and labels that rig's canonical joints
(MakeHuman's joints differ from CMU's in placement as well as in bone lengths). So that the lifting
sees what the renders show, :class:`BodyBank` draws body plans exactly as
:func:`datagen.dataset.sampling.plan_sample` does (kind, height, the mannequin's proportion seed,
the MakeHuman macro shape from ``body.shape``'s ranges) and builds each one's rest rig without
Blender:

* ``mannequin``: :func:`datagen.bodies.body_model.make_body_model` (height, proportion seed), bone map
  ``mannequin``;
* ``makehuman``: :func:`datagen.bodies.makehuman.load_makehuman` with the macro shape (skeleton
  re-fitted to the shaped mesh), scaled to the planned height as the stage scales it, bone map
  :data:`datagen.bodies.makehuman.BONE_MAP`.

:func:`retarget_clip` runs the same retarget on that rig and returns the rig's canonical joints and
its head bone's rotation since rest (the egocentric camera rides on it, as in
``datagen.blender.scene.camera_pose``). Bone rest frames are built with an arbitrary roll: joint
positions and the head's turn do not depend on it (a bone's posed frame is its rest frame turned by
a roll-free rotation). World frame: Blender (metres, Z up).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from datagen import mocap
from datagen.bodies import body_model
from datagen.bodies import makehuman as mh
from datagen.bodies.bone_map import BoneMap, load_bone_map
from datagen.bodies.mh_shape import MacroShape
from datagen.dataset.config import DEFAULTS
from datagen.dataset.rigs import body_facing
from datagen.dataset.sampling import sample_seed, sample_shape
from datagen.retarget.rig import TargetRig
from datagen.retarget.transfer import retarget

#: Body kinds the bank can build without Blender.
BANK_KINDS = ("mannequin", "makehuman")


@dataclass(frozen=True)
class BankBody:
    """One body of the bank: its plan (as in a dataset label's ``body``), rest rig and bone map."""

    name: str
    plan: dict[str, Any]
    rig: TargetRig
    bone_map: BoneMap

    @property
    def head_bone(self) -> str:
        """The bone whose head is the canonical ``head`` joint (the egocentric camera's mount)."""
        return next(b for b, (h, _) in self.bone_map.mapped.items() if h == "head")


def _frames_from(heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """Rest frames with Y along each bone (roll arbitrary: positions do not depend on it)."""
    y = tails - heads
    y = y / np.linalg.norm(y, axis=1, keepdims=True)
    ref = np.where(np.abs(y[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(y, ref)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=2)


def _rig(name: str, names: list[str], parents: list[int], heads: np.ndarray, tails: np.ndarray) -> TargetRig:
    return TargetRig(name, names, parents, _frames_from(heads, tails), heads, tails)


def build_body(plan: dict[str, Any], name: str | None = None) -> BankBody:
    """The rest rig of a body plan (``kind`` mannequin or makehuman, ``height_m``, ``seed``, ``shape``)."""
    kind = plan["kind"]
    height = float(plan["height_m"])
    label = name or f"{kind}-{height:.2f}m"
    if kind == "mannequin":
        bm = body_model.make_body_model(height, rng=int(plan["seed"]))
        rig = _rig(label, list(bm.joint_names), list(bm.parents), bm.joints, bm.tails)
        return BankBody(label, dict(plan), rig, load_bone_map("mannequin"))
    if kind == "makehuman":
        shape = MacroShape.from_dict(plan["shape"]) if plan.get("shape") is not None else None
        body = mh.load_makehuman(shape=shape)
        s = height / float(body.height)  # the stage scales the shaped body to the planned height about the origin
        names = [b.name for b in body.bones]
        parents = [names.index(b.parent) if b.parent else -1 for b in body.bones]
        heads = np.array([b.head for b in body.bones], dtype=np.float64) * s
        tails = np.array([b.tail for b in body.bones], dtype=np.float64) * s
        return BankBody(label, dict(plan), _rig(label, names, parents, heads, tails), load_bone_map(mh.BONE_MAP))
    raise ValueError(f"body bank: body kind {kind!r} is not one of {BANK_KINDS}")


def draw_body_plans(count: int, seed: int, spec: dict[str, Any] | None = None,
                    kinds: tuple[str, ...] = BANK_KINDS) -> list[dict[str, Any]]:
    """``count`` body plans drawn as datagen draws them (``spec``: a config's ``body`` table, default
    datagen's defaults): height uniform in ``height_m``, the mannequin's proportion seed, the macro
    shape of ``shape``; kinds cycle through ``kinds`` so each is equally represented."""
    spec = spec or DEFAULTS["body"]
    lo, hi = (float(v) for v in spec["height_m"])
    out = []
    for i in range(count):
        s = sample_seed(seed, i)
        rng = np.random.default_rng(s)
        kind = kinds[i % len(kinds)]
        plan = {"kind": kind, "height_m": float(rng.uniform(lo, hi)), "seed": int(rng.integers(1 << 31))}
        plan["shape"] = sample_shape(spec["shape"], s) if kind == "makehuman" else None
        out.append(plan)
    return out


@dataclass(frozen=True)
class BodyMotion:
    """A take on one body: canonical joints ``(F, K, 3)`` and the head bone's rotation since rest ``(F, 3, 3)``
    (world, metres), the rig's rest facing (unit, from its rest hips)."""

    names: list[str]
    joints: np.ndarray
    head_turn: np.ndarray
    rest_facing: np.ndarray


def retarget_clip(motion: mocap.Motion, body: BankBody) -> BodyMotion:
    """Retarget ``motion`` (every frame) onto ``body``'s rig: the rig's canonical joints and head turn."""
    res = retarget(motion, body.rig, body.bone_map)
    names, joints = res.target_canonical()
    h = body.rig.index(body.head_bone)
    rest = body.rig.world_rest_rotations[h]
    turn = res.world_rotations[:, h] @ rest.T
    rest_names, rest_j = body.bone_map.positions(body.rig.bone_names, body.rig.world_heads, body.rig.world_tails)
    facing = body_facing(rest_j[rest_names.index("l_hip")], rest_j[rest_names.index("r_hip")])
    return BodyMotion(list(names), joints, turn, facing)


class BodyBank:
    """``count`` bodies drawn by :func:`draw_body_plans` (built lazily, cached)."""

    def __init__(self, count: int = 16, seed: int = 0, spec: dict[str, Any] | None = None,
                 kinds: tuple[str, ...] = BANK_KINDS) -> None:
        if count < 1:
            raise ValueError(f"BodyBank: count={count} must be >= 1")
        self.plans = draw_body_plans(count, seed, spec, kinds)
        self._bodies: dict[int, BankBody] = {}

    def __len__(self) -> int:
        return len(self.plans)

    def __getitem__(self, i: int) -> BankBody:
        if i not in self._bodies:
            self._bodies[i] = build_body(self.plans[i], name=f"{self.plans[i]['kind']}-{i}")
        return self._bodies[i]


__all__ = ["BANK_KINDS", "BankBody", "BodyBank", "BodyMotion", "build_body", "draw_body_plans", "retarget_clip"]
