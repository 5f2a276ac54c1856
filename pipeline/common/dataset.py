"""The one dataset reader of the pipeline: a ``torch.utils.data.Dataset`` over a PoseSynth dataset.

    ds = PoseDataset("out/ego", joint_set="xr_egopose16")
    sample = ds[0]          # dict of tensors, see PoseDataset.__getitem__
    train, test = split_by_clip(ds, ["02_01"])

Labels hold the canonical joints (``datagen.mocap.canonical_joints()``); a ``joint_set``
other than ``"canonical"`` maps them through a target skeleton file (``datagen/mocap/skeletons/
<name>.json``, :func:`datagen.mocap.load_target`): 3D joints are the target's combination of
canonical 3D joints, and 2D joints are the *projection* of those 3D joints through the labelled
camera (exact also for a target joint that is a mean of canonical joints, whose 2D point is
not the mean of the 2D points under a fisheye). Visibility of a target joint taken from one
canonical joint is copied; for a mean of several it is the minimum over them, raised to 1
when the projection is inside the image and set to 0 when it is outside.

Frames and units: 3D in metres in the OpenCV camera frame (x right, y down, z forward);
pixels in the OpenCV convention ((0, 0) = centre of the top-left pixel). Never imports Blender.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, Subset

from datagen.core.cameras import CameraModelError, from_dict
from datagen.dataset.layout import DatasetError, label_path, relative_to_root
from datagen.dataset.reader import existing_ids, read_depth, read_image, read_label, read_manifest, read_mask
from datagen.mocap import SkeletonError, TargetSet, canonical_joints, canonical_parents, load_target

#: Joint sets PoseDataset knows by name (any target skeleton file name or path also works).
JOINT_SETS = ("canonical", "xr_egopose16", "humaneva15")
#: Order of the ``intrinsics`` vector.
INTRINSICS_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")

Sample = dict[str, Any]


def intrinsics_vector(camera: dict[str, Any]) -> np.ndarray:
    """(8,) float64 [fx, fy, cx, cy, k1, k2, k3, k4] of a label's camera (pixels; k = 0 for a pinhole)."""
    k = [float(v) for v in (camera.get("k") or [])][:4]
    k += [0.0] * (4 - len(k))
    return np.array([camera["fx"], camera["fy"], camera["cx"], camera["cy"], *k], dtype=np.float64)


class PoseDataset(Dataset):
    """Samples of a PoseSynth dataset as dicts of tensors.

    Args:
        root: the dataset folder (``manifest.json``, ``labels/``, ...).
        joint_set: ``"canonical"``, ``"xr_egopose16"``, ``"humaneva15"`` or another target
            skeleton name/path.
        transform: optional ``callable(sample) -> sample`` applied last (augmentations that move
            pixels must update ``joints_2d`` and ``intrinsics`` themselves).
        load_images: read the image (``image`` key); False for label-only use.
        load_depth: also return ``depth`` (1, H, W) float32 camera z in metres (0 = no surface).
        load_mask: also return ``mask`` (H, W) int64 (0 background, else 1 + part id).

    Attributes:
        ids: the sample ids (those with a label), sorted.
        joint_names, parents: the chosen joint set's names and parent indices (-1 for a root).
        manifest: the dataset's manifest dict.
    """

    def __init__(self, root: str | Path, joint_set: str = "canonical",
                 transform: Callable[[Sample], Sample] | None = None, load_images: bool = True,
                 load_depth: bool = False, load_mask: bool = False) -> None:
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.ids: list[str] = existing_ids(self.root)
        self.joint_set = joint_set
        self.transform = transform
        self.load_images, self.load_depth, self.load_mask = load_images, load_depth, load_mask
        self._target: TargetSet | None = None
        if joint_set == "canonical":
            self.joint_names = canonical_joints()
            self.parents = canonical_parents()
        else:
            try:
                self._target = load_target(joint_set)
            except SkeletonError as exc:
                raise ValueError(f"PoseDataset: joint_set={joint_set!r}: {exc}") from None
            self.joint_names = list(self._target.joint_names)
            self.parents = list(self._target.parents)
        self._single = None if self._target is None else [len(ts) == 1 for ts in self._target.terms]
        self._clips: list[str] | None = None

    def __len__(self) -> int:
        return len(self.ids)

    def label(self, index: int) -> dict[str, Any]:
        """The validated label dict of sample ``index``."""
        return read_label(label_path(self.root, self.ids[index]))

    def _map_joints(self, label: dict[str, Any], path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(joints_2d (J, 2), joints_3d_cam (J, 3), visibility (J,)) in the chosen joint set."""
        names = label["joint_names"]
        uv = np.asarray(label["joints_2d"], dtype=np.float64)
        cam3 = np.asarray(label["joints_3d_cam"], dtype=np.float64)
        vis = np.asarray(label["visibility"], dtype=np.int64)
        if self._target is None:
            if names != self.joint_names:
                idx = {n: i for i, n in enumerate(names)}
                missing = [n for n in self.joint_names if n not in idx]
                if missing:
                    raise DatasetError(f"lacks canonical joints {missing}", path, "joint_names")
                order = [idx[n] for n in self.joint_names]
                uv, cam3, vis = uv[order], cam3[order], vis[order]
            return uv, cam3, vis
        try:
            _, t3 = self._target.apply(cam3, names)
        except SkeletonError as exc:
            raise DatasetError(str(exc), path, "joint_names") from None
        idx = {n: i for i, n in enumerate(names)}
        try:
            camera = from_dict(label["camera"])
        except CameraModelError as exc:
            raise DatasetError(str(exc), path, "camera") from None
        t2 = np.asarray(camera.project(t3), dtype=np.float64)
        tv = np.zeros(len(self.joint_names), dtype=np.int64)
        W, H = label["width"], label["height"]
        for k, terms in enumerate(self._target.terms):
            src = [idx[t.name] for t in terms]
            if len(src) == 1:
                tv[k] = vis[src[0]]
                t2[k] = uv[src[0]]  # identical up to round-off; keep the label's exact value
                continue
            inside = -0.5 <= t2[k, 0] < W - 0.5 and -0.5 <= t2[k, 1] < H - 0.5
            if camera.model == "pinhole":
                inside = inside and t3[k, 2] > 1e-3
            tv[k] = max(1, int(vis[src].min())) if inside else 0
        return t2, t3, tv

    def __getitem__(self, index: int) -> Sample:
        """One sample.

        Keys: ``id`` (str), ``image`` (3, H, W) float32 RGB in [0, 1] (if ``load_images``),
        ``joints_2d`` (J, 2) float32 pixels, ``joints_3d_cam`` (J, 3) float32 metres,
        ``visibility`` (J,) int64 (0 outside, 1 occluded, 2 visible), ``intrinsics`` (8,) float32
        [fx, fy, cx, cy, k1, k2, k3, k4] (pixels), ``world_to_camera`` (4, 4) float32 (OpenCV),
        ``image_size`` (2,) int64 (W, H), ``camera_model`` (str), ``clip`` (str, the motion
        source), ``frame`` (int); ``depth`` / ``mask`` when requested.
        """
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        sid = self.ids[index]
        path = label_path(self.root, sid)
        label = read_label(path)
        uv, cam3, vis = self._map_joints(label, path)
        motion = label.get("motion") or {}
        sample: Sample = {
            "id": sid,
            "joints_2d": torch.from_numpy(uv.astype(np.float32)),
            "joints_3d_cam": torch.from_numpy(cam3.astype(np.float32)),
            "visibility": torch.from_numpy(vis),
            "intrinsics": torch.from_numpy(intrinsics_vector(label["camera"]).astype(np.float32)),
            "world_to_camera": torch.tensor(label["camera"]["world_to_camera"], dtype=torch.float32),
            "image_size": torch.tensor([label["width"], label["height"]], dtype=torch.int64),
            "camera_model": str(label["camera"]["model"]),
            "clip": str(motion.get("source", "")),
            "frame": int(motion.get("frame", -1)),
        }
        shape = (label["height"], label["width"])
        if self.load_images:
            image_file = relative_to_root(self.root, label["image"])
            rgb = read_image(image_file)
            if rgb.shape[:2] != shape:
                raise DatasetError(f"is {rgb.shape[1]}x{rgb.shape[0]}, the label says {shape[1]}x{shape[0]}",
                                   image_file)
            sample["image"] = torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float().div_(255.0)
        if self.load_depth:
            sample["depth"] = torch.from_numpy(read_depth(relative_to_root(self.root, label["depth"]))[None])
        if self.load_mask:
            sample["mask"] = torch.from_numpy(read_mask(relative_to_root(self.root, label["mask"])).astype(np.int64))
        if self.transform is not None:
            sample = self.transform(sample)
        return sample

    def clips(self) -> list[str]:
        """The motion source (clip) of every sample, in index order (read once, then cached)."""
        if self._clips is None:
            self._clips = [str((self.label(i).get("motion") or {}).get("source", "")) for i in range(len(self))]
        return self._clips


def _clip_matches(source: str, wanted: str) -> bool:
    """A label's motion source matches a clip given as the same path, file name or stem ("02_01")."""
    if not source:
        return False
    src, w = Path(source), Path(wanted)
    return source == wanted or src.name == w.name or (w.suffix == "" and src.stem == w.name)


def split_by_clip(dataset: PoseDataset, test_clips: Iterable[str]) -> tuple[Subset, Subset]:
    """(train, test) subsets: test = samples whose clip is one of ``test_clips`` (held out by motion).

    A clip may be given as the label's motion source, its file name (``02_01.bvh``) or its stem
    (``02_01``). Raises ValueError naming any test clip that matches no sample (a typo would
    otherwise silently give an empty test set).
    """
    wanted = list(test_clips)
    clips = dataset.clips()
    test_idx: list[int] = []
    used: set[str] = set()
    for i, src in enumerate(clips):
        hits = [w for w in wanted if _clip_matches(src, w)]
        if hits:
            test_idx.append(i)
            used.update(hits)
    unused = [w for w in wanted if w not in used]
    if unused:
        known = sorted({Path(c).stem for c in clips if c})
        raise ValueError(f"split_by_clip: no sample of {dataset.root} comes from clip(s) {unused}; "
                         f"clips in the dataset: {', '.join(known)}")
    test_set = set(test_idx)
    train_idx = [i for i in range(len(dataset)) if i not in test_set]
    return Subset(dataset, train_idx), Subset(dataset, test_idx)

