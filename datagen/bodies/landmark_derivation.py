"""How the shipped bodies' face landmarks (``"landmarks"`` in their bone maps) were found (bpy-free).

Each function derives the landmarks of one body from its mesh by a rule a reader can check;
``scripts/derive_face_landmarks.py`` prints them (``--check`` compares them with the bone maps)
and ``tests/test_face_keypoints.py`` holds the results to anatomical measures
(:func:`datagen.bodies.landmarks.face_geometry`). Frames: PoseSynth's rest frame (metres, Z up,
front -Y, the character's left +X).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from datagen.bodies.landmarks import Landmark, surface_point_weights, triangulate

#: MakeHuman: a head vertex belongs to an ear when it lies this far or farther from the midline (metres):
#: the skull is narrower there, only the ear flaps reach beyond (measured: 175 vertices a side).
MAKEHUMAN_EAR_MIN_X = 0.075
#: Vertices averaged for an ear's centre (the ones nearest the ear region's centre in side view).
EAR_VERTICES = 4


def _ear_centre_ids(V: np.ndarray, region: np.ndarray, k: int = EAR_VERTICES) -> list[int]:
    """The ``k`` vertices of an ear ``region`` on its lateral half nearest (in side view, y-z) its centroid."""
    c = V[region].mean(axis=0)
    lateral = region[np.abs(V[region, 0]) >= np.median(np.abs(V[region, 0]))]
    d = np.hypot(V[lateral, 1] - c[1], V[lateral, 2] - c[2])
    return sorted(int(i) for i in lateral[np.argsort(d, kind="stable")[:k]])


def derive_makehuman(data_dir: str | Path | None = None) -> dict[str, Landmark]:
    """The hm08 base mesh's landmarks: vertex ids of the built body (= ``base.obj`` indices 0-13379).

    * nose: the most forward (smallest y) vertex on the midline (|x| < 1 mm) of the head
      (``Head`` weight > 0.5);
    * eyes: the eyeballs are helper geometry (not in the body mesh): the eyelid ring is the
      body vertices inside the ``helper-l-eye`` / ``helper-r-eye`` sphere (centroid and mean
      radius of the helper's vertices; the lids rest on the eyeball) — 28 a side; their mean is
      the middle of the eyelid opening;
    * ears: the head vertices at least :data:`MAKEHUMAN_EAR_MIN_X` from the midline on that side
      are the ear; the :data:`EAR_VERTICES` of its lateral half nearest its centroid in side view
      give the ear's centre (the concha).
    """
    from datagen.bodies.assets import asset_path
    from datagen.bodies.makehuman import MAKEHUMAN_FILES, OBJ_TO_BLENDER, load_makehuman, read_obj, read_vertex_groups

    body = load_makehuman(data_dir)
    V = body.vertices
    groups = read_vertex_groups(asset_path(MAKEHUMAN_FILES["vertex_groups"], data_dir))
    obj = read_obj(asset_path(MAKEHUMAN_FILES["mesh"], data_dir))
    world = obj.vertices @ OBJ_TO_BLENDER.T + body.translation
    idx, w = body.weights["Head"]
    head_w = np.zeros(len(V))
    head_w[idx] = w
    head = np.flatnonzero(head_w > 0.5)
    mid = head[np.abs(V[head, 0]) < 1e-3]
    out = {"nose": Landmark("nose", (int(mid[np.argmin(V[mid, 1])]),), (1.0,))}
    for side, tag in (("left", "l"), ("right", "r")):
        E = world[groups[f"helper-{tag}-eye"]]
        c = E.mean(axis=0)
        radius = float(np.linalg.norm(E - c, axis=1).mean())
        ring = np.flatnonzero(np.linalg.norm(V - c, axis=1) < radius)
        out[f"{side}_eye"] = Landmark(f"{side}_eye", tuple(int(i) for i in ring), (1.0 / len(ring),) * len(ring))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        region = head[sign * V[head, 0] >= MAKEHUMAN_EAR_MIN_X]
        ids = _ear_centre_ids(V, region)
        out[f"{side}_ear"] = Landmark(f"{side}_ear", tuple(ids), (1.0 / len(ids),) * len(ids))
    return {n: out[n] for n in ("nose", "left_eye", "right_eye", "left_ear", "right_ear")}


#: Quaternius: the head mesh (glTF mesh name) and its material slots used below.
QUATERNIUS_HEAD_MESH = "Casual_Head"
QUATERNIUS_SKIN, QUATERNIUS_EYE = 0, 2
#: Quaternius: skin vertices at least this far from the midline (metres) are the (left) ear.
QUATERNIUS_EAR_MIN_X = 0.095


def derive_quaternius(vertices: np.ndarray, faces: Sequence[Sequence[int]],
                      materials: Sequence[int]) -> dict[str, Landmark]:
    """The Quaternius head mesh's landmarks (mesh ``Casual_Head`` as built: vertices (V, 3) rest frame, its
    faces and their material slot indices: 0 Skin, 1 Eyebrows, 2 Eye, 3 Hair).

    * nose: the skin vertices at the most forward point of the skin near the midline (|x| < 2 mm;
      the mesh is 0.3 mm off-centre; the tip is 4 coincident vertices);
    * eyes: the mean of the ``Eye`` material's vertices on that side (24 a side: the painted eye);
    * left ear: skin vertices at least :data:`QUATERNIUS_EAR_MIN_X` from the midline, the
      :data:`EAR_VERTICES` of their lateral half nearest their centroid in side view;
    * right ear: the file has no right ear (the hair covers that side): the point of the head
      mesh's surface nearest to the mirror image of the left ear's point (barycentric weights of
      one triangle), where an annotator would put it.
    """
    V = np.asarray(vertices, dtype=np.float64)
    mats = np.asarray(materials)

    def verts_of(m: int) -> np.ndarray:
        return np.array(sorted({int(v) for f, fm in zip(faces, mats, strict=True) if fm == m for v in f}))

    skin, eye = verts_of(QUATERNIUS_SKIN), verts_of(QUATERNIUS_EYE)
    mid = skin[np.abs(V[skin, 0]) < 2e-3]
    tip = V[mid[np.argmin(V[mid, 1])]]
    nose = np.flatnonzero(np.linalg.norm(V - tip, axis=1) < 1e-6)
    out: dict[str, Landmark] = {"nose": Landmark("nose", tuple(int(i) for i in nose), (1.0 / len(nose),) * len(nose),
                                                 QUATERNIUS_HEAD_MESH)}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        ids = eye[sign * V[eye, 0] > 0]
        out[f"{side}_eye"] = Landmark(f"{side}_eye", tuple(int(i) for i in ids), (1.0 / len(ids),) * len(ids),
                                      QUATERNIUS_HEAD_MESH)
    left = _ear_centre_ids(V, skin[V[skin, 0] >= QUATERNIUS_EAR_MIN_X])
    out["left_ear"] = Landmark("left_ear", tuple(left), (1.0 / len(left),) * len(left), QUATERNIUS_HEAD_MESH)
    target = V[left].mean(axis=0) * np.array([-1.0, 1.0, 1.0])
    ids, weights, _ = surface_point_weights(V, triangulate(faces), target)
    out["right_ear"] = Landmark("right_ear", ids, tuple(round(w, 6) for w in weights), QUATERNIUS_HEAD_MESH)
    return {n: out[n] for n in ("nose", "left_eye", "right_eye", "left_ear", "right_ear")}
