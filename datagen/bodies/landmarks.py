"""Face landmarks of a body: COCO's nose, eyes and ears as points on the body's mesh (bpy-free).

A landmark is a fixed combination of mesh vertices, so it rides on the skin whatever the pose:
``point = sum_i w_i * vertex[i]`` over the listed vertex ids of one mesh of the built body (the
mean when no weights are given). It is written in the bone-map grammar (``"landmarks"``,
docs/bodies.md) or, for bodies whose mesh is made procedurally (the mannequin), recorded by the
builder on the armature as the custom property :data:`LANDMARKS_PROP` (JSON, same grammar).

COCO semantics (the names are COCO's; left = the character's left, +X in the rest frame):
``nose`` = the nose tip, ``left_eye``/``right_eye`` = the eye centres (the middle of the eyelid
opening), ``left_ear``/``right_ear`` = the centre of the ear (the concha, next to the tragus),
where COCO annotators put them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The face keypoints, in COCO order (the names of the label's ``keypoint_names``).
FACE_KEYPOINTS: tuple[str, ...] = ("nose", "left_eye", "right_eye", "left_ear", "right_ear")
#: Custom property (on a body's armature object) with landmarks made by the body's builder (JSON object).
LANDMARKS_PROP = "posesynth_landmarks"
#: Custom property (on a body's mesh objects) with the mesh's name as the landmarks' ``"mesh"`` refers to it.
MESH_NAME_PROP = "posesynth_mesh"

_LANDMARK_KEYS = {"vertices", "weights", "mesh"}


class LandmarkError(ValueError):
    """A landmark definition is invalid; the message names where it came from and every problem."""


@dataclass(frozen=True)
class Landmark:
    """One face landmark: ``sum(weights[i] * vertex[vertices[i]])`` of mesh ``mesh`` (rest or posed, metres).

    Attributes:
        name: one of :data:`FACE_KEYPOINTS`.
        vertices: vertex ids in the built body's mesh.
        weights: one per vertex, summing to 1 (equal weights when the definition gives none).
        mesh: the mesh's name (its :data:`MESH_NAME_PROP`, or the object name without Blender's ``.NNN``
            suffix and the armature's ``NAME_`` prefix); ``None``: the body's only mesh.
    """

    name: str
    vertices: tuple[int, ...]
    weights: tuple[float, ...]
    mesh: str | None = None

    def to_json(self) -> dict[str, Any]:
        """The grammar form (``weights`` omitted when they are equal)."""
        out: dict[str, Any] = {"vertices": list(self.vertices)}
        if not np.allclose(self.weights, 1.0 / len(self.vertices), rtol=0, atol=1e-12):
            out["weights"] = [float(w) for w in self.weights]
        if self.mesh is not None:
            out["mesh"] = self.mesh
        return out


def _is_index(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def parse_landmarks(raw: Any, errors: list[str], field: str = "landmarks") -> dict[str, Landmark]:
    """The ``"landmarks"`` object as name -> :class:`Landmark` (FACE_KEYPOINTS order); problems are appended to
    ``errors``, each naming ``field`` and the landmark.

    Grammar: ``{name: {"vertices": [id, ...], "weights": [w, ...] (optional, positive), "mesh": str (optional)}}``
    with names from :data:`FACE_KEYPOINTS` (any subset).
    """
    if not isinstance(raw, dict):
        errors.append(f"'{field}' must be an object {{name: {{\"vertices\": [id, ...]}}}} with names from "
                      f"{list(FACE_KEYPOINTS)}, got {type(raw).__name__}")
        return {}
    out: dict[str, Landmark] = {}
    for name, spec in raw.items():
        where = f"'{field}' {name!r}"
        if name not in FACE_KEYPOINTS:
            errors.append(f"'{field}': unknown landmark {name!r} (allowed: {list(FACE_KEYPOINTS)})")
            continue
        if not isinstance(spec, dict):
            errors.append(f"{where}: expected {{\"vertices\": [id, ...], \"weights\": [...], \"mesh\": name}}, "
                          f"got {spec!r}")
            continue
        unknown = sorted(set(spec) - _LANDMARK_KEYS)
        if unknown:
            errors.append(f"{where}: unknown keys {unknown} (allowed: {sorted(_LANDMARK_KEYS)})")
        ids = spec.get("vertices")
        if not isinstance(ids, list) or not ids or not all(_is_index(v) for v in ids):
            errors.append(f"{where}: 'vertices' must be a non-empty list of vertex ids (integers >= 0), got {ids!r}")
            continue
        if len(set(ids)) != len(ids):
            errors.append(f"{where}: 'vertices' lists a vertex twice: {sorted({v for v in ids if ids.count(v) > 1})}")
            continue
        weights = spec.get("weights")
        if weights is None:
            w = np.full(len(ids), 1.0 / len(ids))
        elif (not isinstance(weights, list) or len(weights) != len(ids)
              or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in weights)):
            errors.append(f"{where}: 'weights' must be a list of {len(ids)} positive numbers (one per vertex), "
                          f"got {weights!r}")
            continue
        else:
            w = np.asarray(weights, dtype=np.float64) / float(np.sum(weights))
        mesh = spec.get("mesh")
        if mesh is not None and (not isinstance(mesh, str) or not mesh):
            errors.append(f"{where}: 'mesh' must be a mesh name, got {mesh!r}")
            continue
        out[name] = Landmark(name, tuple(int(v) for v in ids), tuple(float(x) for x in w), mesh)
    return {n: out[n] for n in FACE_KEYPOINTS if n in out}


def load_landmarks(raw: Any, where: str) -> dict[str, Landmark]:
    """:func:`parse_landmarks` that raises :class:`LandmarkError` naming ``where`` (a file, a property)."""
    errors: list[str] = []
    out = parse_landmarks(raw, errors)
    if errors:
        raise LandmarkError(f"{where}: invalid landmarks:\n  - " + "\n  - ".join(errors))
    return out


def landmarks_to_json(landmarks: Mapping[str, Landmark]) -> dict[str, Any]:
    """The grammar form of ``landmarks`` (what :func:`parse_landmarks` reads)."""
    return {n: lm.to_json() for n, lm in landmarks.items()}


def same_landmarks(a: Mapping[str, Landmark], b: Mapping[str, Landmark], weight_tol: float = 1e-4) -> bool:
    """Whether two definitions name the same landmarks, meshes and vertex ids, with weights within ``weight_tol``
    (a derivation's barycentric weights differ in the last digits between Blender versions)."""
    return list(a) == list(b) and all(
        a[n].mesh == b[n].mesh and a[n].vertices == b[n].vertices
        and np.allclose(a[n].weights, b[n].weights, rtol=0, atol=weight_tol) for n in a)


def check_vertex_ids(landmarks: Mapping[str, Landmark], sizes: Mapping[str | None, int], where: str) -> None:
    """Raise :class:`LandmarkError` (naming ``where``) unless every landmark's mesh exists and its ids are in range.

    ``sizes``: vertex count per mesh name (``None``: the body's only mesh, when it has one).
    """
    problems = []
    for lm in landmarks.values():
        if lm.mesh not in sizes:
            named = sorted(k for k in sizes if k is not None)
            problems.append(f"{lm.name!r}: mesh {lm.mesh!r} not in the body (its meshes: {named}"
                            + ("" if lm.mesh is not None else "; name one with \"mesh\"") + ")")
            continue
        bad = [v for v in lm.vertices if v >= sizes[lm.mesh]]
        if bad:
            problems.append(f"{lm.name!r}: vertex ids {bad} beyond the {sizes[lm.mesh]} vertices of mesh {lm.mesh!r}")
    if problems:
        raise LandmarkError(f"{where}: landmarks do not fit the body:\n  - " + "\n  - ".join(problems))


def landmark_points(landmarks: Mapping[str, Landmark], vertices: Mapping[str | None, np.ndarray]) -> np.ndarray:
    """(K, 3) landmark positions (same frame and units as ``vertices``: mesh name -> (V, 3))."""
    return np.array([np.asarray(lm.weights) @ np.asarray(vertices[lm.mesh], dtype=np.float64)[list(lm.vertices)]
                     for lm in landmarks.values()]).reshape(-1, 3)


def surface_point_weights(vertices: np.ndarray, triangles: np.ndarray, target: Sequence[float],
                          candidates: int = 64) -> tuple[tuple[int, ...], tuple[float, ...], np.ndarray]:
    """The point of a triangle mesh nearest to ``target`` as (vertex ids, barycentric weights, the point).

    Searches the ``candidates`` triangles whose centroids are nearest; the point is inside or on the edge
    of the returned triangle (weights >= 0, summing to 1), so it lies on the rendered surface.
    """
    V = np.asarray(vertices, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64)
    p = np.asarray(target, dtype=np.float64)
    cent = V[T].mean(axis=1)
    order = np.argsort(np.linalg.norm(cent - p, axis=1))[:candidates]
    best: tuple[float, tuple[int, ...], np.ndarray] | None = None
    for t in order:
        a, b, c = V[T[t]]
        w = _closest_barycentric(p, a, b, c)
        q = w @ np.array([a, b, c])
        d = float(np.linalg.norm(q - p))
        if best is None or d < best[0]:
            best = (d, tuple(int(i) for i in T[t]), w)
    assert best is not None
    _, ids, w = best
    keep = w > 1e-9
    ids_k = tuple(i for i, k in zip(ids, keep, strict=True) if k)
    w_k = w[keep] / w[keep].sum()
    return ids_k, tuple(float(x) for x in w_k), w_k @ V[list(ids_k)]


def _closest_barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric weights of the point of triangle abc nearest to p (the projection, else the nearest edge point)."""
    n = np.cross(b - a, c - a)
    nn = float(n @ n)
    if nn > 0:
        q = p - ((p - a) @ n) / nn * n
        w = np.array([np.cross(c - b, q - b) @ n, np.cross(a - c, q - c) @ n, np.cross(b - a, q - a) @ n]) / nn
        if (w >= 0).all():
            return w
    best_w, best_d = np.array([1.0, 0.0, 0.0]), np.inf
    pts = (a, b, c)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        e = pts[j] - pts[i]
        t = float(np.clip((p - pts[i]) @ e / max(float(e @ e), 1e-30), 0.0, 1.0))
        d = float(np.linalg.norm(pts[i] + t * e - p))
        if d < best_d:
            best_d, best_w = d, np.zeros(3)
            best_w[i], best_w[j] = 1.0 - t, t
    return best_w


def triangulate(faces: Sequence[Sequence[int]]) -> np.ndarray:
    """(T, 3) fan triangles of polygon faces (vertex-index tuples)."""
    return np.array([(f[0], f[k], f[k + 1]) for f in faces for k in range(1, len(f) - 1)], dtype=np.int64)


def face_geometry(points: Mapping[str, np.ndarray], head: np.ndarray) -> dict[str, float]:
    """Measures of a body's rest-pose face landmarks (metres; rest frame: Z up, front -Y, left +X).

    ``eye_distance``, ``ear_distance``; ``mirror_error`` (the largest distance of a left landmark from the
    mirror image of its right one); ``nose_off_midline`` (|x|); ``eyes_above_nose`` (mean eye z - nose z);
    ``nose_ahead_of_eyes`` (mean eye y - nose y); ``*_ahead_of_head`` (head joint y - landmark y, > 0 in
    front of the head joint). The tests hold every body to anatomical ranges of these.
    """
    P = {n: np.asarray(p, dtype=np.float64) for n, p in points.items()}
    eyes = 0.5 * (P["left_eye"] + P["right_eye"])
    mirror = np.array([-1.0, 1.0, 1.0])
    out = {
        "eye_distance": float(np.linalg.norm(P["left_eye"] - P["right_eye"])),
        "ear_distance": float(np.linalg.norm(P["left_ear"] - P["right_ear"])),
        "mirror_error": float(max(np.linalg.norm(P[f"left_{k}"] - mirror * P[f"right_{k}"]) for k in ("eye", "ear"))),
        "nose_off_midline": float(abs(P["nose"][0])),
        "eyes_above_nose": float(eyes[2] - P["nose"][2]),
        "nose_ahead_of_eyes": float(eyes[1] - P["nose"][1]),
        "left_eye_x": float(P["left_eye"][0]),
        "left_ear_x": float(P["left_ear"][0]),
    }
    for n in FACE_KEYPOINTS:
        out[f"{n}_ahead_of_head"] = float(head[1] - P[n][1])
    return out
