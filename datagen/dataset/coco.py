"""Export a PoseSynth dataset as a COCO person-keypoints JSON (loadable by ``pycocotools.coco.COCO``).

    python -m datagen.coco OUT --out coco.json [--joints coco17|canonical]

Conventions of the export (all pixel values refer to the dataset's images, whose folder is
``OUT``; an image's ``file_name`` is the label's relative ``image`` path, e.g. ``images/00000003.png``):

* **Pixel coordinates.** PoseSynth labels use the OpenCV convention, (0, 0) at the *centre*
  of the top-left pixel. COCO uses continuous coordinates with (0, 0) at the top-left
  *corner* of the image, so a pixel centre sits at +0.5: ``x_coco = u + 0.5``,
  ``y_coco = v + 0.5``. Keypoints are written as floats (not rounded).
* **bbox.** The label's ``bbox`` is ``[first column, first row, number of columns, number of
  rows]`` of the person mask, which in COCO's corner-origin coordinates is exactly the box of
  the mask's pixel edges: it is copied unchanged (no +0.5).
* **area** is the number of person pixels in the mask (COCO's segmentation area); the
  ``segmentation`` is the person mask as an uncompressed RLE (``{"counts": [...], "size": [h, w]}``,
  column-major, as pycocotools expects); ``iscrowd`` is 0.
* **Visibility.** Label visibility 0 (outside the image) -> COCO v = 0, written as
  ``[0, 0, 0]`` as COCO does for unlabelled keypoints; 1 (inside, occluded) -> v = 1;
  2 (visible) -> v = 2. ``num_keypoints`` counts v > 0.
* **coco17 joint set.** COCO's 17 keypoints: shoulders, elbows, wrists, hips, knees and
  ankles from the canonical joints, one-to-one (``l_*`` = the person's left = COCO ``left_*``);
  **nose, eyes and ears from the label's face keypoints** (``keypoint_names`` /
  ``keypoints_2d`` / ``keypoint_visibility``, label_version 2: points on the body's mesh with
  visibility from the render, docs/dataset.md "Face keypoints"), with the same v mapping. A
  label without them (datasets written before label_version 2, or a body whose rig defines no
  face landmarks, ``keypoint_source = "none"``) gets **[0, 0, 0] (v = 0, not labelled)** for
  those, never an approximation from the head joint (the head joint is the centre of the head,
  several centimetres behind the nose). COCO evaluation ignores v = 0 keypoints, so these do
  not distort OKS.
* **canonical joint set.** All canonical joints (``datagen.mocap.canonical_joints()``), the
  skeleton from ``canonical_parents()``.
* Images whose annotation would have no labelled keypoint and an empty mask (the person is
  entirely off-image) keep their ``images`` entry but get no annotation.
* ``image.id`` is ``int(sample id)`` when every sample id is a number (stable across partial
  exports), else the 1-based position in id order; ``image.posesynth_id`` holds the sample id
  and ``image.camera`` the label's camera dict (for fisheye-aware tools).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import atomic_write_json
from datagen.dataset.layout import DatasetError, relative_to_root
from datagen.dataset.reader import iter_labels, read_manifest, read_mask
from datagen.mocap import canonical_joints, canonical_parents

#: COCO's 17 person keypoints, in COCO order.
COCO17_NAMES: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
)
#: COCO's person skeleton (1-based keypoint index pairs), as in person_keypoints_*.json.
COCO17_SKELETON: tuple[tuple[int, int], ...] = (
    (16, 14), (14, 12), (17, 15), (15, 13), (12, 13), (6, 12), (7, 13), (6, 7), (6, 8), (7, 9),
    (8, 10), (9, 11), (2, 3), (1, 2), (1, 3), (2, 4), (3, 5), (4, 6), (5, 7),
)
#: Canonical joint of each COCO keypoint; None = no canonical counterpart: a face keypoint, read from the
#: label's ``keypoint_names`` under the COCO name (v = 0 when the label has none).
COCO17_FROM_CANONICAL: dict[str, str | None] = {
    "nose": None, "left_eye": None, "right_eye": None, "left_ear": None, "right_ear": None,
    "left_shoulder": "l_shoulder", "right_shoulder": "r_shoulder",
    "left_elbow": "l_elbow", "right_elbow": "r_elbow",
    "left_wrist": "l_wrist", "right_wrist": "r_wrist",
    "left_hip": "l_hip", "right_hip": "r_hip",
    "left_knee": "l_knee", "right_knee": "r_knee",
    "left_ankle": "l_ankle", "right_ankle": "r_ankle",
}
JOINT_SETS = ("coco17", "canonical")
#: Offset added to OpenCV pixel coordinates to get COCO's continuous coordinates (pixel centre at +0.5).
COCO_PIXEL_OFFSET = 0.5
PERSON_CATEGORY_ID = 1


def joint_set_spec(joint_set: str) -> tuple[list[str], list[str | None], list[list[int]]]:
    """(keypoint names, canonical source joint of each or None, 1-based skeleton pairs) of a joint set."""
    if joint_set == "coco17":
        return (list(COCO17_NAMES), [COCO17_FROM_CANONICAL[n] for n in COCO17_NAMES],
                [list(p) for p in COCO17_SKELETON])
    if joint_set == "canonical":
        names = canonical_joints()
        skeleton = [[p + 1, j + 1] for j, p in enumerate(canonical_parents()) if p >= 0]
        return names, list(names), skeleton
    raise ValueError(f"joint_set={joint_set!r} must be one of {', '.join(JOINT_SETS)}")


def rle_encode(mask: np.ndarray) -> dict[str, Any]:
    """Uncompressed COCO RLE of a boolean (H, W) mask: run lengths in column-major order, zeros first."""
    flat = np.asarray(mask, dtype=bool).flatten(order="F")
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat.size and flat[0]:
        counts = [0, *counts]
    return {"counts": [int(c) for c in counts], "size": [int(mask.shape[0]), int(mask.shape[1])]}


def label_keypoints(label: dict[str, Any], sources: Sequence[str | None], path: Path | str = "label",
                    names: Sequence[str] | None = None) -> list[float]:
    """Flat COCO ``keypoints`` [x, y, v, ...] of one label (see the module docstring for the conventions).

    ``sources[k]``: the canonical joint of keypoint k, or None: the label's face keypoint ``names[k]``
    (``keypoint_names``), [0, 0, 0] when the label has none of that name (or ``names`` is None).
    """
    idx = {n: i for i, n in enumerate(label["joint_names"])}
    face = {n: i for i, n in enumerate(label.get("keypoint_names") or [])}
    out: list[float] = []
    for k, src in enumerate(sources):
        if src is None:
            name = names[k] if names is not None else None
            if name not in face:
                out += [0, 0, 0]
                continue
            j, uv, vis = face[name], label["keypoints_2d"], label["keypoint_visibility"]
        elif src not in idx:
            raise DatasetError(f"has no joint {src!r} needed for the COCO export", path, "joint_names")
        else:
            j, uv, vis = idx[src], label["joints_2d"], label["visibility"]
        v = int(vis[j])
        if v == 0:
            out += [0, 0, 0]
        else:
            out += [float(uv[j][0]) + COCO_PIXEL_OFFSET, float(uv[j][1]) + COCO_PIXEL_OFFSET, v]
    return out


def build_coco(out_dir: str | Path, joint_set: str = "coco17", segmentation: bool = True) -> dict[str, Any]:
    """The COCO person-keypoints dict of dataset ``out_dir`` (see the module docstring)."""
    out = Path(out_dir)
    manifest = read_manifest(out)
    names, sources, skeleton = joint_set_spec(joint_set)
    labels = list(iter_labels(out))
    numeric = all(lab["id"].isdigit() for lab in labels)
    images, annotations = [], []
    for pos, label in enumerate(labels):
        image_id = int(label["id"]) if numeric else pos + 1
        images.append({"id": image_id, "file_name": label["image"], "width": label["width"],
                       "height": label["height"], "posesynth_id": label["id"], "camera": label["camera"]})
        lpath = out / "labels" / f"{label['id']}.json"
        keypoints = label_keypoints(label, sources, lpath, names)
        num = sum(1 for v in keypoints[2::3] if v > 0)
        person = read_mask(relative_to_root(out, label["mask"])) > 0
        area = int(person.sum())
        if num == 0 and area == 0:
            continue
        bbox = [float(v) for v in label.get("bbox") or _bbox(person)]
        ann: dict[str, Any] = {"id": len(annotations) + 1, "image_id": image_id, "category_id": PERSON_CATEGORY_ID,
                               "keypoints": keypoints, "num_keypoints": num, "bbox": bbox, "area": float(area),
                               "iscrowd": 0}
        if segmentation:
            ann["segmentation"] = rle_encode(person)
        annotations.append(ann)
    return {
        "info": {"description": f"PoseSynth dataset {out.name} ({joint_set} keypoints)",
                 "version": str(manifest.get("version")), "year": _dt.date.today().year,
                 "contributor": "PoseSynth", "date_created": manifest.get("created", ""),
                 "posesynth": {"code_version": manifest.get("code_version"), "seed": manifest.get("seed"),
                               "joint_set": joint_set,
                               "pixel_convention": "COCO: continuous, (0, 0) = top-left image corner; "
                                                   "x = OpenCV u + 0.5"}},
        "licenses": [],
        "images": images,
        "annotations": annotations,
        "categories": [{"id": PERSON_CATEGORY_ID, "name": "person", "supercategory": "person",
                        "keypoints": names, "skeleton": skeleton}],
    }


def _bbox(person: np.ndarray) -> list[float]:
    ys, xs = np.nonzero(person)
    if len(xs) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    return [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]


def export_coco(out_dir: str | Path, dest_json: str | Path, joint_set: str = "coco17",
                segmentation: bool = True) -> Path:
    """Write the COCO person-keypoints JSON of dataset ``out_dir`` to ``dest_json`` (atomically)."""
    coco = build_coco(out_dir, joint_set, segmentation)
    return atomic_write_json(dest_json, coco, indent=None)
