"""Training pairs for the lifting + calibration part, made from CMU mocap without rendering.

    pairs = MocapPairs(split="train", length=1_000_000, seed=0)
    sample = pairs[17]                 # same dict keys as pipeline.common.dataset.PoseDataset (no image)
    batch = pairs.batch(range(0, 64))  # stacked (64, ...) tensors, fast path for training

For each sample index (deterministic: everything is drawn from ``sample_seed(seed, index)``):

1. a frame, uniformly over all frames of the split's clips (leading T-pose / blend-in frames
   skipped, :meth:`datagen.mocap.Motion.leading_reference_frames`);
2. the canonical joints of that frame (``datagen.mocap.to_canonical``) mapped to ``joint_set``
   (``to_target``, default xr_egopose16), world frame (Blender, Z up), metres; with ``bodies``
   (body-proportion augmentation, :mod:`pipeline.fisheye.body_bank`) the frame may instead be that
   of the take retargeted onto a body PoseSynth renders (MakeHuman shapes, mannequins of the
   height range): the rig's joints, as a rendered label has them;
3. a head-mounted camera, :func:`datagen.rigs.egocentric_camera` at the canonical ``head`` joint
   with the head's own forward/up axes (see ``head_frame``; on a bank body, the rig's head bone), the
   datagen egocentric defaults
   (``datagen.dataset.config.DEFAULTS["camera"]``: 0.20 m ahead, 0.10 m above, pitch 55-75 degrees,
   mount jitter +-3 degrees and +-1 cm on each axis);
4. a random paper-B lens from :class:`datagen.core.camera_samplers.FisheyeSampler` (256 x 256, 190 degrees,
   f x [0.9, 1.1], principal point +-3 %, k1 in [-0.06, 0.06], k2 in [-0.01, 0.01]);
5. ``joints_3d_cam`` = world_to_camera applied to the joints (OpenCV camera frame, metres) and
   ``joints_2d`` = ``lens.project(joints_3d_cam)`` (pixels, OpenCV convention); visibility 2 where
   ``lens.in_image`` (inside the field of view and on the image), else 0 (no occlusion without a
   render).

``head_frame="bone"`` (default) turns the rest pose's facing (from the rest hips) and world up by
the source head joint's global rotation, exactly as datagen does for rendered egocentric samples
(``datagen.blender.scene.camera_pose``), so the camera distribution matches the rendered data;
``head_frame="joints"`` uses up = head - neck and forward = the hips' facing made orthogonal to it
(no head yaw relative to the hips).

Held-out clips (``HELD_OUT_CLIPS``) are CMU take ids, matched on the file stem's leading
``SS_TT`` (so ``cmu_bvh_mb/02_01.bvh`` and an ``02_01.amc`` are the same take): 02_01 (walk,
subject 2), 09_06 (run, subject 9) and 131_04 (dance: start, hop, stop, subject 131) — three
activities and three whole subjects that appear in no training clip of the shared data.
"""

from __future__ import annotations

import glob as _glob
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from datagen import mocap
from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.cameras import KannalaBrandt, kannala_brandt_project
from datagen.core.paths import data_dir
from datagen.dataset.config import DEFAULTS
from datagen.dataset.rigs import body_facing, egocentric_camera, egocentric_cameras
from datagen.dataset.sampling import sample_seed
from pipeline.fisheye.body_bank import BankBody, BodyBank, retarget_clip

#: Motion files used by default (data-dir relative globs, ``**`` recursive: the ASF/AMC takes sit in
#: per-subject folders): every shared take. FBX is not readable without Blender.
DEFAULT_CLIP_GLOBS = ("mocap/cmu_bvh_mb/*.bvh", "mocap/cmu_asfamc/**/*.amc", "mocap/cmu_bvh_daz/*.bvh")
#: CMU takes held out of training (walk, run, dance; subjects 2, 9, 131).
HELD_OUT_CLIPS = ("02_01", "09_06", "131_04")
SPLITS = ("train", "test", "all")
HEAD_FRAMES = ("bone", "joints")

_CAM = DEFAULTS["camera"]


@dataclass(frozen=True)
class MountConfig:
    """Head-mounted camera placement (datagen's egocentric defaults).

    Attributes:
        forward_m, up_m: camera offset ahead of / above the head joint along the head's axes (metres).
        pitch_deg: (low, high) downward tilt of the optical axis (degrees, uniform).
        jitter_deg: max mount rotation about each camera axis (degrees, uniform +-).
        jitter_m: max mount shift along each head axis (metres, uniform +-).
    """

    forward_m: float = float(_CAM["mount_forward_m"])
    up_m: float = float(_CAM["mount_up_m"])
    pitch_deg: tuple[float, float] = (float(_CAM["mount_pitch_deg"][0]), float(_CAM["mount_pitch_deg"][1]))
    jitter_deg: float = float(_CAM["mount_jitter_deg"])
    jitter_m: float = float(_CAM["mount_jitter_m"])


def clip_id(path: str | Path) -> str:
    """The CMU take id of a motion file: the stem's leading ``SS_TT`` ("07_05-walk" -> "07_05"), else the stem."""
    stem = Path(path).stem
    m = re.match(r"^(\d+_\d+)", stem)
    return m.group(1) if m else stem


def find_clips(globs: Sequence[str | Path] = DEFAULT_CLIP_GLOBS, root: str | Path | None = None,
               unique_takes: bool = False) -> list[Path]:
    """Motion files matching ``globs`` (relative ones under ``root``, default the data directory; ``**``
    matches folders recursively), sorted. ``unique_takes``: one file per CMU take (:func:`clip_id`), the
    first in sorted order, so a take shared in two formats is not drawn twice as often."""
    base = Path(root) if root is not None else data_dir()
    out: set[Path] = set()
    for g in globs:
        pattern = Path(g) if Path(g).is_absolute() else base / g
        out.update(Path(p) for p in _glob.glob(str(pattern), recursive=True))
    paths = sorted(out)
    if unique_takes:
        seen: set[str] = set()
        paths = [p for p in paths if not (clip_id(p) in seen or seen.add(clip_id(p)))]  # type: ignore[func-returns-value]
    return paths


@dataclass
class _Clip:
    """One motion's frames, precomputed: joints (F, T, 3), head position/axes (F, 3) in world metres."""

    path: Path
    id: str
    frames: np.ndarray     # source frame numbers (F,)
    joints: np.ndarray     # (F, T, 3) target joints, world, metres
    head: np.ndarray       # (F, 3) canonical head joint
    forward: np.ndarray    # (F, 3) head forward (unit)
    up: np.ndarray         # (F, 3) head up (unit)
    body: str = "source"   # the skeleton: "source" (the take's own) or a bank body's name


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _body_clip(path: Path, motion: mocap.Motion, sel: np.ndarray, body: BankBody, joint_set: str) -> _Clip:
    """The take retargeted onto a bank body: the rig's joints, the camera on the rig's head bone."""
    bm = retarget_clip(motion, body)
    canonical = bm.joints[sel]
    _, joints = mocap.to_target(canonical, joint_set, bm.names)
    turn = bm.head_turn[sel]
    return _Clip(path=path, id=clip_id(path), frames=motion.frame_ids[sel].copy(), joints=joints,
                 head=canonical[:, bm.names.index("head")], forward=_unit(turn @ bm.rest_facing),
                 up=_unit(turn @ np.array([0.0, 0.0, 1.0])), body=body.name)


def _load_clip(path: Path, joint_set: str, head_frame: str, frame_step: int,
               bodies: Sequence[BankBody] = (), source: bool = True) -> list[_Clip]:
    """The take on its own skeleton (``source``) and on each of ``bodies`` (same frames)."""
    motion = mocap.load(path, scale="auto")
    skip = motion.leading_reference_frames()
    sel = np.arange(skip, motion.num_frames, frame_step)
    out = [_body_clip(path, motion, sel, b, joint_set) for b in bodies]
    if source:
        out.insert(0, _source_clip(path, motion, sel, joint_set, head_frame))
    return out


def _source_clip(path: Path, motion: mocap.Motion, sel: np.ndarray, joint_set: str, head_frame: str) -> _Clip:
    """The take on its own (CMU) skeleton; the camera on the source head joint."""
    mapping = mocap.detect_mapping(motion)
    names, canonical = mapping.apply(motion)
    canonical = canonical[sel]
    idx = {n: i for i, n in enumerate(names)}
    _, joints = mocap.to_target(canonical, joint_set, names)
    head = canonical[:, idx["head"]]
    if head_frame == "bone":
        head_terms = mapping.joints["head"]
        source = head_terms[0].name
        if head_terms[0].kind != "joint":
            raise ValueError(f"{path}: mapping {mapping.name!r} takes 'head' from an end site; "
                             "use head_frame='joints'")
        _, rest = mapping.apply(motion.rest_pose())
        rest_facing = body_facing(rest[0, idx["l_hip"]], rest[0, idx["r_hip"]])
        turn = motion.global_rotations()[sel, motion.joint_index(source)]  # (F, 3, 3)
        forward = turn @ rest_facing
        up = turn @ np.array([0.0, 0.0, 1.0])
    else:
        up = _unit(head - canonical[:, idx["neck"]])
        l_hip, r_hip = canonical[:, idx["l_hip"]], canonical[:, idx["r_hip"]]
        side = l_hip - r_hip
        facing = np.cross(side, up)
        forward = _unit(facing - np.sum(facing * up, axis=-1, keepdims=True) * up)
    return _Clip(path=path, id=clip_id(path), frames=motion.frame_ids[sel].copy(), joints=joints, head=head,
                 forward=_unit(forward), up=_unit(up))


class MocapPairs(Dataset):
    """(2D fisheye joints, 3D camera joints, intrinsics) samples from mocap, without rendering.

    Args:
        split: ``"train"`` (clips not in ``held_out``), ``"test"`` (only those) or ``"all"``.
        clips: motion files or globs (data-dir relative or absolute); default
            :data:`DEFAULT_CLIP_GLOBS`.
        held_out: CMU take ids (:func:`clip_id`) kept out of ``"train"``; each must match a clip.
        length: number of samples (indices 0..length-1; each is an independent random draw, so a
            large length is an endless stream).
        seed: global seed; sample ``i`` depends only on (seed, i, the clips and settings).
        sampler: lens sampler (its width/height are the image size of the 2D joints).
        mount: head-mounted camera placement.
        head_frame: ``"bone"`` or ``"joints"`` (module docstring).
        frame_step: use every n-th frame of each clip.
        joint_set: target skeleton of the joints.
        data_root: base of relative globs (default: the data directory).
        bodies: body-proportion augmentation (:class:`~pipeline.fisheye.body_bank.BodyBank`): each take is
            also retargeted onto ``bodies_per_clip`` of its bodies (drawn per take from ``seed``), so
            pairs carry the rendered bodies' rig joints and head mounts; ``None``: the takes' own
            skeletons only.
        bodies_per_clip: bank bodies per take (with ``bodies``).
        source_skeleton: keep the take on its own skeleton next to its bank bodies.
        unique_takes: one file per take when a take is shared in several formats (:func:`find_clips`).

    Samples are dicts with the keys of :class:`pipeline.common.dataset.PoseDataset` minus the image:
    ``id`` (str), ``joints_2d`` (J, 2) float32 pixels, ``joints_3d_cam`` (J, 3) float32 metres
    (OpenCV camera frame), ``visibility`` (J,) int64 (0 or 2), ``intrinsics`` (8,) float32 [fx, fy,
    cx, cy, k1, k2, k3, k4], ``world_to_camera`` (4, 4) float32, ``image_size`` (2,) int64 (W, H),
    ``camera_model`` ("kannala_brandt"), ``clip`` (the motion file), ``frame`` (source frame number),
    ``body`` (the skeleton: "source" or the bank body's name).
    """

    def __init__(self, split: str = "train", clips: Sequence[str | Path] | None = None,
                 held_out: Sequence[str] = HELD_OUT_CLIPS, length: int = 100_000, seed: int = 0,
                 sampler: FisheyeSampler | None = None, mount: MountConfig | None = None,
                 head_frame: str = "bone", frame_step: int = 1, joint_set: str = "xr_egopose16",
                 data_root: str | Path | None = None, bodies: BodyBank | None = None, bodies_per_clip: int = 2,
                 source_skeleton: bool = True, unique_takes: bool = True) -> None:
        if split not in SPLITS:
            raise ValueError(f"MocapPairs: split={split!r} must be one of {SPLITS}")
        if head_frame not in HEAD_FRAMES:
            raise ValueError(f"MocapPairs: head_frame={head_frame!r} must be one of {HEAD_FRAMES}")
        if length < 1 or frame_step < 1:
            raise ValueError(f"MocapPairs: length={length} and frame_step={frame_step} must be >= 1")
        self.split, self.length, self.seed = split, int(length), int(seed)
        self.sampler = sampler if sampler is not None else FisheyeSampler(256, 256)
        self.mount = mount if mount is not None else MountConfig()
        self.head_frame, self.joint_set = head_frame, joint_set
        self.held_out = tuple(held_out)
        paths = find_clips(clips if clips is not None else DEFAULT_CLIP_GLOBS, data_root, unique_takes)
        if not paths:
            where = data_root if data_root is not None else data_dir()
            raise FileNotFoundError(f"MocapPairs: no motion files match {list(clips or DEFAULT_CLIP_GLOBS)} "
                                    f"under {where}")
        ids = {clip_id(p) for p in paths}
        unknown = [h for h in self.held_out if h not in ids]
        if unknown:
            raise ValueError(f"MocapPairs: held-out clip id(s) {unknown} match no motion file; "
                             f"clip ids: {', '.join(sorted(ids))}")
        if split == "train":
            paths = [p for p in paths if clip_id(p) not in self.held_out]
        elif split == "test":
            paths = [p for p in paths if clip_id(p) in self.held_out]
        if not paths:
            raise ValueError(f"MocapPairs: split {split!r} has no clips")
        if bodies is None and not source_skeleton:
            raise ValueError("MocapPairs: source_skeleton=False needs bodies")
        self.clips = []
        for k, p in enumerate(paths):
            chosen: list[BankBody] = []
            if bodies is not None:
                pick = np.random.default_rng([self.seed, 7, k]).choice(len(bodies), size=min(bodies_per_clip,
                                                                                         len(bodies)), replace=False)
                chosen = [bodies[int(i)] for i in pick]
            self.clips.extend(_load_clip(p, joint_set, head_frame, frame_step, chosen, source_skeleton))
        self.joint_names = list(mocap.load_target(joint_set).joint_names)
        counts = np.array([len(c.frames) for c in self.clips])
        self._cum = np.cumsum(counts)
        self.num_frames = int(self._cum[-1])
        self._flat: dict[str, np.ndarray] | None = None  # every variant's frames in one array (draw_batch)

    def __len__(self) -> int:
        return self.length

    @property
    def clip_ids(self) -> list[str]:
        """Take ids of the split's clip variants (a take repeats once per skeleton: its own and each bank body)."""
        return [c.id for c in self.clips]

    def _draw(self, index: int) -> dict[str, Any]:
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} samples")
        rng = np.random.default_rng(sample_seed(self.seed, index))
        g = int(rng.integers(self.num_frames))
        c = int(np.searchsorted(self._cum, g, side="right"))
        clip = self.clips[c]
        f = g - (int(self._cum[c - 1]) if c > 0 else 0)
        m = self.mount
        pitch = math.radians(rng.uniform(*m.pitch_deg))
        jitter_rot = np.radians(rng.uniform(-1, 1, 3) * m.jitter_deg)
        jitter_shift = rng.uniform(-1, 1, 3) * m.jitter_m
        lens: KannalaBrandt = self.sampler.sample(rng)
        T = egocentric_camera(clip.head[f], clip.forward[f], clip.up[f], pitch, m.forward_m, m.up_m,
                              jitter_rot, jitter_shift)
        cam = clip.joints[f] @ T[:3, :3].T + T[:3, 3]
        uv = np.asarray(lens.project(cam), dtype=np.float64)
        vis = np.where(lens.in_image(cam), 2, 0).astype(np.int64)
        intr = np.array([lens.fx, lens.fy, lens.cx, lens.cy, *lens.k], dtype=np.float64)
        return {"id": f"mocap-{self.split}-{self.seed}-{index:09d}", "joints_2d": uv, "joints_3d_cam": cam,
                "visibility": vis, "intrinsics": intr, "world_to_camera": T, "clip": str(clip.path),
                "frame": int(clip.frames[f]), "body": clip.body}

    def _tensors(self, draws: list[dict[str, Any]]) -> dict[str, Any]:
        def stack(key: str, dtype: torch.dtype) -> torch.Tensor:
            return torch.from_numpy(np.stack([d[key] for d in draws])).to(dtype)

        n = len(draws)
        return {
            "id": [d["id"] for d in draws],
            "joints_2d": stack("joints_2d", torch.float32),
            "joints_3d_cam": stack("joints_3d_cam", torch.float32),
            "visibility": stack("visibility", torch.int64),
            "intrinsics": stack("intrinsics", torch.float32),
            "world_to_camera": stack("world_to_camera", torch.float32),
            "image_size": torch.tensor([[self.sampler.width, self.sampler.height]] * n, dtype=torch.int64),
            "camera_model": ["kannala_brandt"] * n,
            "clip": [d["clip"] for d in draws],
            "body": [d["body"] for d in draws],
            "frame": torch.tensor([d["frame"] for d in draws], dtype=torch.int64),
        }

    def __getitem__(self, index: int) -> dict[str, Any]:
        """One sample (see the class docstring); ``index`` in [0, len)."""
        if index < 0:
            index += self.length
        out = self._tensors([self._draw(int(index))])
        return {k: v[0] for k, v in out.items()}

    def batch(self, indices: Sequence[int] | range) -> dict[str, Any]:
        """The samples ``indices`` stacked along a first batch axis (lists for the string keys)."""
        return self._tensors([self._draw(int(i)) for i in indices])

    def draw_batch(self, step: int, batch_size: int) -> dict[str, Any]:
        """``batch_size`` new pairs drawn at once, vectorised (~50x faster than :meth:`batch`): the same
        distributions as :meth:`__getitem__` from their own stream, ``default_rng([seed, 11, step])``,
        so a training step's batch depends only on (seed, step). Keys as :meth:`batch` (ids
        ``mocap-fast-...``)."""
        if self._flat is None:
            cat = {k: np.concatenate([getattr(c, k) for c in self.clips]) for k in ("joints", "head", "forward", "up",
                                                                                   "frames")}
            cat["clip"] = np.repeat(np.arange(len(self.clips)), [len(c.frames) for c in self.clips])
            self._flat = cat
        flat, m, sam = self._flat, self.mount, self.sampler
        rng = np.random.default_rng([self.seed, 11, int(step)])
        n = int(batch_size)
        g = rng.integers(self.num_frames, size=n)
        pitch = np.radians(rng.uniform(*m.pitch_deg, size=n))
        jitter_rot = np.radians(rng.uniform(-1, 1, (n, 3)) * m.jitter_deg)
        jitter_shift = rng.uniform(-1, 1, (n, 3)) * m.jitter_m
        T = egocentric_cameras(flat["head"][g], flat["forward"][g], flat["up"][g], pitch, m.forward_m, m.up_m,
                               jitter_rot, jitter_shift)
        R, t = T[:, :3, :3], T[:, :3, 3]
        cam = np.einsum("nij,nkj->nki", R, flat["joints"][g]) + t[:, None]
        f, cx, cy, k1, k2 = sam.sample_batch(rng, n)
        uv = np.asarray(kannala_brandt_project(cam, f[:, None], f[:, None], cx[:, None], cy[:, None], k1[:, None],
                                               k2[:, None]))
        theta = np.arctan2(np.linalg.norm(cam[..., :2], axis=-1), cam[..., 2])
        inside = (theta <= math.radians(sam.fov_deg) / 2 + 1e-12) & (uv[..., 0] >= -0.5) \
            & (uv[..., 0] < sam.width - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] < sam.height - 0.5)
        zeros = np.zeros(n)
        clip_of = flat["clip"][g]
        return {
            "id": [f"mocap-fast-{self.split}-{self.seed}-{step}-{i}" for i in range(n)],
            "joints_2d": torch.from_numpy(uv).float(), "joints_3d_cam": torch.from_numpy(cam).float(),
            "visibility": torch.from_numpy(np.where(inside, 2, 0)).long(),
            "intrinsics": torch.from_numpy(np.stack([f, f, cx, cy, k1, k2, zeros, zeros], axis=1)).float(),
            "world_to_camera": torch.from_numpy(T).float(),
            "image_size": torch.tensor([[sam.width, sam.height]] * n, dtype=torch.int64),
            "camera_model": ["kannala_brandt"] * n,
            "clip": [str(self.clips[c].path) for c in clip_of], "body": [self.clips[c].body for c in clip_of],
            "frame": torch.from_numpy(flat["frames"][g].astype(np.int64)),
        }

    def batches(self, batch_size: int, start_step: int = 0) -> Iterator[dict[str, Any]]:
        """Consecutive batches: step s holds indices [s * batch_size, (s + 1) * batch_size) (to ``len``)."""
        steps = self.length // batch_size
        for s in range(start_step, steps):
            yield self.batch(range(s * batch_size, (s + 1) * batch_size))


__all__ = [
    "DEFAULT_CLIP_GLOBS",
    "HEAD_FRAMES",
    "HELD_OUT_CLIPS",
    "SPLITS",
    "MocapPairs",
    "MountConfig",
    "clip_id",
    "find_clips",
]
