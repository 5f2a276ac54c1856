"""Environment scenes in a worker: load a .blend once, place the body per sample without collisions.

See docs/environments.md. :func:`environment_file` finds (or builds and caches) the file of a
``scene.blend`` entry; :func:`load_environment` appends its objects into the stage's scene
(cameras dropped, lights kept) and returns an :class:`Environment`; :meth:`Environment.place`
maps a sample's candidate placements (uniform numbers drawn in the plan) into the placement
area and returns the first where

* no body vertex more than :data:`FLOOR_CLEARANCE_M` above the floor lies inside the bounding
  box (oriented, the object's own) of an environment object; an object whose box holds the
  placement area's centre 1 m above the floor (a one-mesh room shell) is tested by its faces
  instead (BVH overlap with the body's faces above the floor clearance);
* the external camera is outside every object's box (:data:`CAMERA_MARGIN_M` grown) and above
  the floor, and at least :data:`MIN_SEEN_FRACTION` of the joints are in its line of sight
  (a ray from the camera to the joint hits no environment face; partial occlusion is fine:
  the visibility labels see it in the depth image).

Frames: world metres, Z up; a placement is (x, y) on the area, the floor z there, and a heading
(radians, anticlockwise about +Z) that turns the body (which faces -Y at heading 0).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import bpy
import numpy as np

from datagen.blender import compat
from datagen.blender.environment_builders import ENVIRONMENT_VERSION, build_environment
from datagen.dataset.environments import PLACEMENT_AREA, environment_cache_dir

#: Body vertices this close above the floor are not tested (feet touch the floor), metres.
FLOOR_CLEARANCE_M = 0.05
#: The camera stays this far outside every object's bounding box, metres.
CAMERA_MARGIN_M = 0.15
#: The least share of the joints the external camera must have a clear line of sight to.
MIN_SEEN_FRACTION = 0.5


class EnvironmentError(ValueError):
    """An environment file is unusable or no placement works; the message names the file and why."""


def environment_file(entry: dict[str, Any]) -> Path:
    """The .blend of plan entry ``entry`` (``{"environment", "file"}``): the user's file, or the built-in one's
    cached file, built here on first use (an atomic write: workers may race)."""
    if entry.get("file"):
        return Path(entry["file"])
    name = entry["environment"]
    major, minor = compat.BLENDER_VERSION[:2]
    path = environment_cache_dir() / f"{name}-v{ENVIRONMENT_VERSION}-blender{major}.{minor}.blend"
    if not path.is_file():
        write_environment(name, path)
    return path


def write_environment(name: str, path: Path) -> Path:
    """Build built-in environment ``name`` and write it to ``path`` as a library file (objects with fake users),
    leaving the current data as it was."""
    path.parent.mkdir(parents=True, exist_ok=True)
    coll = build_environment(name)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    bpy.data.libraries.write(str(tmp), {coll}, fake_user=True)
    os.replace(tmp, path)
    objs = list(coll.all_objects)
    data = [o.data for o in objs if o.data is not None]
    mats = [m for o in objs if o.type == "MESH" for m in o.data.materials if m is not None]
    bpy.data.batch_remove([coll, *objs, *data, *set(mats)])
    return path


@dataclass
class Environment:
    """An environment loaded into a scene (world metres, Z up)."""

    name: str
    file: str
    objects: list[bpy.types.Object]
    #: (T, 3, 3) triangles of the placement area, world metres, and their areas (m^2)
    area_triangles: np.ndarray
    area_weights: np.ndarray
    #: per obstacle: (world-to-local 4x4, local box min (3,), local box max (3,), world top z)
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = field(default_factory=list)
    shells: list[Any] = field(default_factory=list)  # BVHTrees of objects tested by their faces
    bvh: Any = None  # BVHTree of every obstacle's faces (lines of sight)

    def set_visible(self, visible: bool) -> None:
        """Show the environment in renders (area excepted) or hide all of it."""
        for obj in self.objects:
            obj.hide_render = (not visible) or obj.name.startswith(PLACEMENT_AREA) or bool(obj.get("_ps_hidden"))

    def point(self, u: Sequence[float]) -> np.ndarray:
        """The area point (3,) of uniform numbers ``u`` = (triangle pick, a, b) (area-uniform)."""
        cum = np.cumsum(self.area_weights) / self.area_weights.sum()
        t = int(min(np.searchsorted(cum, float(u[0]), side="right"), len(cum) - 1))
        r1, r2 = np.sqrt(float(u[1])), float(u[2])
        A, B, C = self.area_triangles[t]
        return (1 - r1) * A + r1 * (1 - r2) * B + r1 * r2 * C

    def collides(self, verts: np.ndarray, faces: np.ndarray, floor_z: float) -> bool:
        """Whether body vertices ``verts`` (N, 3, world) lie in an obstacle's box (floor-flat ones, whose top is
        within the floor clearance, excepted), or the body's faces (F, 3 vertex ids) higher than the floor
        clearance cut a shell's faces."""
        high = verts[:, 2] > floor_z + FLOOR_CLEARANCE_M
        for inv, lo, hi, top in self.boxes:
            if top <= floor_z + FLOOR_CLEARANCE_M:
                continue  # the floor, a rug, a path: the feet stand on it
            local = verts @ inv[:3, :3].T + inv[:3, 3]
            if np.any(np.all((local >= lo) & (local <= hi), axis=1)):
                return True
        if self.shells:
            from mathutils.bvhtree import BVHTree

            keep = faces[np.all(high[faces], axis=1)]
            if len(keep):
                body = BVHTree.FromPolygons([tuple(v) for v in verts], [tuple(int(i) for i in f) for f in keep])
                if any(body.overlap(shell) for shell in self.shells):
                    return True
        return False

    def camera_ok(self, eye: np.ndarray, joints: np.ndarray, floor_z: float) -> bool:
        """Whether a camera at ``eye`` (world) is outside every box, above the floor and sees enough joints."""
        if eye[2] < floor_z + FLOOR_CLEARANCE_M:
            return False
        for inv, lo, hi, _ in self.boxes:
            local = inv[:3, :3] @ eye + inv[:3, 3]
            scale = np.linalg.norm(inv[:3, :3], axis=1)  # local units per metre along each local axis
            if np.all((local >= lo - CAMERA_MARGIN_M * scale) & (local <= hi + CAMERA_MARGIN_M * scale)):
                return False
        return self.seen_fraction(eye, joints) >= MIN_SEEN_FRACTION

    def seen_fraction(self, eye: np.ndarray, joints: np.ndarray) -> float:
        """Share of ``joints`` (K, 3, world) whose segment from ``eye`` hits no environment face."""
        from mathutils import Vector

        seen = 0
        for j in joints:
            d = np.asarray(j) - eye
            dist = float(np.linalg.norm(d))
            hit = self.bvh.ray_cast(Vector(eye.tolist()), Vector((d / max(dist, 1e-9)).tolist()), dist)
            seen += hit[0] is None
        return seen / max(len(joints), 1)

    # long function: maps candidates, transforms the body and tests each in turn (kept together for the record)
    def place(self, candidates: Sequence[Sequence[float]], verts: np.ndarray, faces: np.ndarray, joints: np.ndarray,
              pelvis: np.ndarray, camera_eye: Callable[[np.ndarray], np.ndarray | None]) -> dict[str, Any]:
        """The first candidate placement free of collisions with a usable camera.

        ``verts``/``faces``: the posed body's evaluated meshes at the origin placement (world metres; faces as
        vertex ids), ``joints`` (K, 3) and ``pelvis`` (3,) likewise; ``camera_eye(joints_world)``: the camera
        position for the placed joints (None: no camera to check, e.g. egocentric). Returns
        ``{"matrix": 4x4 body placement, "position_m", "heading_rad", "floor_z_m", "candidate", "camera_ok"}``.
        A candidate whose body is free but whose camera fails is kept as a fallback (``camera_ok`` False) when no
        candidate passes both; :class:`EnvironmentError` when none is free of collisions.
        """
        fallback = None
        for k, cand in enumerate(candidates):
            p = self.point(cand[:3])
            heading = float(cand[3]) * 2.0 * np.pi
            c, s = np.cos(heading), np.sin(heading)
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            t = np.array([p[0], p[1], p[2]]) - R @ np.array([pelvis[0], pelvis[1], 0.0])
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = R, t
            placed = verts @ R.T + t
            if self.collides(placed, faces, float(p[2])):
                continue
            J = joints @ R.T + t
            eye = camera_eye(J)
            result = {"matrix": M, "position_m": [float(x) for x in p], "heading_rad": heading,
                      "floor_z_m": float(p[2]), "candidate": k, "camera_ok": True}
            if eye is None or self.camera_ok(np.asarray(eye, dtype=np.float64), J, float(p[2])):
                return result
            if fallback is None:
                fallback = {**result, "camera_ok": False}
        if fallback is not None:
            return fallback
        raise EnvironmentError(f"environment {self.name!r} ({self.file}): no collision-free placement of the body in "
                               f"{len(candidates)} tries (is {PLACEMENT_AREA!r} free enough of furniture?)")


def _world_triangles(obj: bpy.types.Object) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) world vertices and (T, 3) triangle vertex ids of a mesh object's evaluated mesh."""
    deps = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(deps)
    mesh = ev.to_mesh()
    try:
        mesh.calc_loop_triangles()
        n = len(mesh.vertices)
        co = np.zeros(n * 3)
        mesh.vertices.foreach_get("co", co)
        tris = np.zeros(len(mesh.loop_triangles) * 3, dtype=np.int64)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        ev.to_mesh_clear()
    mw = np.array(obj.matrix_world)
    return co.reshape(-1, 3) @ mw[:3, :3].T + mw[:3, 3], tris.reshape(-1, 3)


def mesh_triangles(objects: Sequence[bpy.types.Object]) -> tuple[np.ndarray, np.ndarray]:
    """All world vertices (V, 3) and triangles (T, 3, ids into them) of ``objects`` (evaluated meshes)."""
    verts, tris, offset = [], [], 0
    for obj in objects:
        v, t = _world_triangles(obj)
        verts.append(v)
        tris.append(t + offset)
        offset += len(v)
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(verts), np.concatenate(tris)


def _bvh(verts: np.ndarray, tris: np.ndarray) -> Any:
    from mathutils.bvhtree import BVHTree

    return BVHTree.FromPolygons([tuple(v) for v in verts.tolist()], [tuple(t) for t in tris.tolist()])


# long function: appends the file's objects, finds the area and prepares the collision data in one pass
def load_environment(scene: bpy.types.Scene, entry: dict[str, Any]) -> Environment:
    """Append every object of the entry's .blend into a new collection of ``scene`` (cameras are dropped, lights
    and the rest kept) and prepare the placement tests; :class:`EnvironmentError` names the file and what
    is missing."""
    path = environment_file(entry)
    if not path.is_file():
        raise EnvironmentError(f"scene.blend: {path}: file not found")
    try:
        with bpy.data.libraries.load(str(path), link=False) as (src, dst):
            names = list(src.objects)
            dst.objects = list(names)
    except (OSError, RuntimeError) as exc:
        raise EnvironmentError(f"scene.blend: {path}: Blender cannot read it: {exc}") from None
    coll = bpy.data.collections.new(f"PoseSynthEnvironment_{entry['environment']}")
    scene.collection.children.link(coll)
    kept = []
    for name, obj in zip(names, dst.objects, strict=True):
        if obj is None:
            continue
        if obj.type == "CAMERA":
            bpy.data.objects.remove(obj)
            continue
        obj.use_fake_user = False
        coll.objects.link(obj)
        obj["_ps_name"] = name
        if obj.hide_render:
            obj["_ps_hidden"] = True
        obj.pass_index = 0
        kept.append(obj)
    areas = [o for o in kept if o["_ps_name"] == PLACEMENT_AREA]
    if not areas or areas[0].type != "MESH" or not len(areas[0].data.polygons):
        raise EnvironmentError(f"scene.blend: {path}: no mesh object named {PLACEMENT_AREA!r} with faces "
                               "(the floor area where the body may stand; docs/environments.md)")
    area = areas[0]
    area.name = f"{PLACEMENT_AREA}_{entry['environment']}"  # frees the name for the next environment built here
    area.hide_render = True
    bpy.context.view_layer.update()
    av, at = _world_triangles(area)
    tri = av[at]
    weights = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if weights.sum() <= 1e-6:
        raise EnvironmentError(f"scene.blend: {path}: {PLACEMENT_AREA!r} has no area")
    env = Environment(entry["environment"], str(path), kept, tri, weights)
    centre = (tri.reshape(-1, 3).mean(axis=0) + np.array([0.0, 0.0, 1.0]))
    obstacles = [o for o in kept if o.type == "MESH" and o is not area and not o.get("_ps_hidden")]
    for obj in obstacles:
        corners = np.array([tuple(c) for c in obj.bound_box])
        mw = np.array(obj.matrix_world)
        inv = np.linalg.inv(mw)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        local_centre = inv[:3, :3] @ centre + inv[:3, 3]
        if np.all((local_centre >= lo) & (local_centre <= hi)):
            env.shells.append(_bvh(*_world_triangles(obj)))
        else:
            world = corners @ mw[:3, :3].T + mw[:3, 3]
            env.boxes.append((inv, lo, hi, float(world[:, 2].max())))
    env.bvh = _bvh(*mesh_triangles(obstacles))
    return env


def place_body(env: Environment, candidates: Sequence[Sequence[float]], arm: bpy.types.Object,
               meshes: Sequence[bpy.types.Object], names: Sequence[str], joints: np.ndarray,
               camera_eye: Callable[[np.ndarray], np.ndarray | None]) -> dict[str, Any]:
    """Move the posed body ``arm`` (at the origin placement, its ``meshes`` skinned to it; ``joints`` (K, 3) world
    metres named ``names``) to the first usable candidate of :meth:`Environment.place`; returns the placement
    (``position_m``: the pelvis's foot point on the floor, ``heading_rad``, ``floor_z_m``, ``candidate``,
    ``camera_ok``)."""
    from mathutils import Matrix

    verts, faces = mesh_triangles(meshes)
    placement = env.place(candidates, verts, faces, np.asarray(joints), np.asarray(joints[list(names).index("pelvis")]),
                          camera_eye)
    arm.matrix_world = Matrix(placement.pop("matrix").tolist()) @ arm.matrix_world
    bpy.context.view_layer.update()
    return {"environment": env.name, "file": env.file, **placement}
