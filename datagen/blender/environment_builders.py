"""The built-in environment scenes, made from primitives (docs/environments.md).

:func:`build_environment` builds ``"room"`` or ``"outdoor"`` into a new collection of the current
Blender data; the same every time (fixed seeds), metres, Z up, floor at z = 0. Each holds a
mesh object :data:`~datagen.dataset.environments.PLACEMENT_AREA` (faces on the floor where the
body may stand; hidden in renders) and every piece of furniture as its own object (the collision
test of :mod:`datagen.blender.environment` uses each object's bounding box).

* ``room``: 10 m x 9 m, walls 2.8 m high with no ceiling (the sky and the planned lights come in
  from above; a camera above the walls still sees in), a plank floor, a window (emissive panel),
  an area light under the ceiling height, boxes, two tables, chairs and a shelf.
* ``outdoor``: a 60 m x 60 m ground with a grass-like noise texture, rocks, benches and trees.
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Sequence

import bmesh
import bpy
import numpy as np

from datagen.blender import compat
from datagen.dataset.environments import BUILTIN_ENVIRONMENTS, PLACEMENT_AREA

#: Bump when a builder changes: cached files of another version are rebuilt.
ENVIRONMENT_VERSION = 1

Box = tuple[tuple[float, float, float], tuple[float, float, float]]  # (centre, size), metres


def _material(name: str, colour1: Sequence[float], colour2: Sequence[float], texture: str = "noise",
              scale: float = 5.0, roughness: float = 0.6, emission: float = 0.0) -> bpy.types.Material:
    """A Principled material whose base colour is a ``texture`` (noise | wave | checker | brick) between two
    RGB colours; ``emission`` > 0 makes it glow with ``colour1`` (W/m^2-ish strength)."""
    mat = bpy.data.materials.new(name)
    compat.ensure_material_nodes(mat)
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Roughness"].default_value = roughness
    node = {"noise": "ShaderNodeTexNoise", "wave": "ShaderNodeTexWave", "checker": "ShaderNodeTexChecker",
            "brick": "ShaderNodeTexBrick"}[texture]
    tex = nt.nodes.new(node)
    tex.inputs["Scale"].default_value = scale
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (*colour1, 1.0)
    ramp.color_ramp.elements[1].color = (*colour2, 1.0)
    nt.links.new(tex.outputs["Fac"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    if emission > 0:
        key = "Emission Color" if "Emission Color" in bsdf.inputs else "Emission"
        bsdf.inputs[key].default_value = (*colour1, 1.0)
        bsdf.inputs["Emission Strength"].default_value = emission
    return mat


def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    return colorsys.hsv_to_rgb(h % 1.0, s, v)


def _box_geometry(boxes: Sequence[Box]) -> tuple[list[tuple[float, ...]], list[tuple[int, ...]]]:
    verts: list[tuple[float, ...]] = []
    faces: list[tuple[int, ...]] = []
    for (cx, cy, cz), (sx, sy, sz) in boxes:
        o = len(verts)
        for dz in (-0.5, 0.5):
            for dx, dy in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)):
                verts.append((cx + dx * sx, cy + dy * sy, cz + dz * sz))
        faces += [(o, o + 3, o + 2, o + 1), (o + 4, o + 5, o + 6, o + 7), (o, o + 1, o + 5, o + 4),
                  (o + 1, o + 2, o + 6, o + 5), (o + 2, o + 3, o + 7, o + 6), (o + 3, o, o + 4, o + 7)]
    return verts, faces


def _object(coll: bpy.types.Collection, name: str, verts: Sequence[Sequence[float]], faces: Sequence[Sequence[int]],
            mat: bpy.types.Material, location: Sequence[float] = (0, 0, 0), heading: float = 0.0) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in verts], [], [tuple(f) for f in faces])
    mesh.materials.append(mat)
    obj = bpy.data.objects.new(name, mesh)
    obj.location = tuple(location)
    obj.rotation_euler = (0.0, 0.0, heading)
    coll.objects.link(obj)
    return obj


def _boxes(coll: bpy.types.Collection, name: str, boxes: Sequence[Box], mat: bpy.types.Material,
           location: Sequence[float] = (0, 0, 0), heading: float = 0.0) -> bpy.types.Object:
    """One object made of axis-aligned boxes (in its own frame), placed at ``location`` turned by ``heading``."""
    verts, faces = _box_geometry(boxes)
    return _object(coll, name, verts, faces, mat, location, heading)


def _table(w: float, d: float, h: float, leg: float = 0.06, top: float = 0.04) -> list[Box]:
    legs = [((sx * (w / 2 - leg), sy * (d / 2 - leg), (h - top) / 2), (leg, leg, h - top))
            for sx in (-1, 1) for sy in (-1, 1)]
    return [((0, 0, h - top / 2), (w, d, top)), *legs]


def _chair(s: float = 0.45, h: float = 0.46, back: float = 0.45) -> list[Box]:
    return [*_table(s, s, h, leg=0.04, top=0.05), ((0, s / 2 - 0.025, h + back / 2), (s, 0.05, back))]


def _placement_area(coll: bpy.types.Collection, corners: Sequence[Sequence[float]]) -> bpy.types.Object:
    """The placement area: one flat polygon (floor height) hidden in renders, drawn as a wireframe."""
    mat = bpy.data.materials.get("PoseSynthPlacementArea") or _material("PoseSynthPlacementArea", (0, 1, 0), (0, 1, 0))
    obj = _object(coll, PLACEMENT_AREA, corners, [tuple(range(len(corners)))], mat)
    obj.hide_render = True
    obj.display_type = "WIRE"
    return obj


def _light(coll: bpy.types.Collection, name: str, kind: str, energy: float, location: Sequence[float],
           size: float = 1.0, colour: Sequence[float] = (1.0, 1.0, 1.0)) -> bpy.types.Object:
    light = bpy.data.lights.new(name, kind)
    light.energy = energy
    light.color = tuple(colour)
    if kind == "AREA":
        light.size = size
    obj = bpy.data.objects.new(name, light)
    obj.location = tuple(location)
    coll.objects.link(obj)
    return obj


def build_room(coll: bpy.types.Collection) -> None:
    """The ``room`` environment into ``coll`` (see the module docstring)."""
    rng = np.random.default_rng(1001)
    sx, sy, wall_h, t = 5.0, 4.5, 2.8, 0.15
    floor = _material("RoomFloor", _hsv(0.08, 0.55, 0.45), _hsv(0.07, 0.6, 0.25), "wave", 3.0, 0.5)
    walls = _material("RoomWall", _hsv(0.12, 0.15, 0.6), _hsv(0.1, 0.2, 0.45), "noise", 8.0, 0.9)
    brick = _material("RoomBrick", _hsv(0.03, 0.6, 0.5), _hsv(0.05, 0.3, 0.8), "brick", 4.0, 0.9)
    _boxes(coll, "RoomFloor", [((0, 0, -0.05), (2 * sx, 2 * sy, 0.1))], floor)
    _boxes(coll, "RoomWallNorth", [((0, sy + t / 2, wall_h / 2), (2 * sx + 2 * t, t, wall_h))], walls)
    _boxes(coll, "RoomWallSouth", [((0, -sy - t / 2, wall_h / 2), (2 * sx + 2 * t, t, wall_h))], brick)
    _boxes(coll, "RoomWallEast", [((sx + t / 2, 0, wall_h / 2), (t, 2 * sy, wall_h))], walls)
    _boxes(coll, "RoomWallWest", [((-sx - t / 2, 0, wall_h / 2), (t, 2 * sy, wall_h))], walls)
    window = _material("RoomWindow", (0.85, 0.92, 1.0), (0.85, 0.92, 1.0), emission=1.5)
    _boxes(coll, "RoomWindow", [((0, sy - 0.01, 1.6), (2.4, 0.02, 1.2))], window)
    _light(coll, "RoomCeilingLight", "AREA", 150.0, (0.0, 0.0, 2.7), size=2.0, colour=(1.0, 0.95, 0.88))
    wood = _material("RoomWood", _hsv(0.07, 0.5, 0.5), _hsv(0.06, 0.6, 0.3), "wave", 6.0, 0.45)
    metal = _material("RoomTableGrey", (0.35, 0.37, 0.4), (0.25, 0.26, 0.28), "noise", 20.0, 0.3)
    _boxes(coll, "RoomTable1", _table(1.6, 0.8, 0.75), wood, (1.2, 1.3, 0.0), 0.1)
    _boxes(coll, "RoomTable2", _table(1.2, 1.2, 0.72), metal, (-3.2, -2.6, 0.0), 0.0)
    for i, (x, y, h) in enumerate(((1.0, 0.55, math.pi), (1.6, 2.05, 0.0), (-3.2, -1.65, 0.0), (-2.2, -2.6, 1.57),
                                   (-1.5, 1.8, 2.4))):
        colour = _hsv(rng.uniform(), rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.8))
        mat = _material(f"RoomChair{i}", colour, tuple(c * 0.6 for c in colour), "noise", 12.0, 0.5)
        _boxes(coll, f"RoomChair{i}", _chair(), mat, (x, y, 0.0), h)
    for i, (x, y) in enumerate(((-4.3, 3.8), (-3.6, 3.9), (4.2, -3.7), (-0.8, -1.2), (3.9, 1.0), (-1.9, 0.9))):
        size = rng.uniform(0.35, 0.8, 3)
        colour = _hsv(rng.uniform(0.05, 0.12), rng.uniform(0.3, 0.6), rng.uniform(0.4, 0.75))
        mat = _material(f"RoomBox{i}", colour, tuple(c * 0.7 for c in colour), "checker" if i % 2 else "noise",
                        float(rng.uniform(3, 9)), 0.8)
        _boxes(coll, f"RoomBox{i}", [((0, 0, size[2] / 2), tuple(size))], mat, (x, y, 0.0), float(rng.uniform(0, 1.5)))
    shelf = [((0, 0, 0.9), (1.8, 0.4, 0.04)), ((0, 0, 1.5), (1.8, 0.4, 0.04)), ((0, 0, 0.3), (1.8, 0.4, 0.04)),
             ((-0.88, 0, 1.0), (0.04, 0.4, 2.0)), ((0.88, 0, 1.0), (0.04, 0.4, 2.0)),
             ((0, 0.19, 1.0), (1.8, 0.02, 2.0))]
    _boxes(coll, "RoomShelf", shelf, wood, (sx - 0.25, -1.5, 0.0), math.pi / 2)
    _placement_area(coll, [(-3.5, -3.0, 0.0), (3.5, -3.0, 0.0), (3.5, 3.0, 0.0), (-3.5, 3.0, 0.0)])


def _rock(coll: bpy.types.Collection, name: str, mat: bpy.types.Material, rng: np.random.Generator,
          location: Sequence[float], radius: float) -> bpy.types.Object:
    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=2, radius=1.0)
    verts = np.array([v.co[:] for v in bm.verts]) * rng.uniform(0.8, 1.2, (len(bm.verts), 1))
    verts *= radius * np.array([rng.uniform(0.9, 1.4), rng.uniform(0.7, 1.1), rng.uniform(0.5, 0.8)])
    verts[:, 2] += radius * 0.35
    faces = [[v.index for v in f.verts] for f in bm.faces]
    bm.free()
    return _object(coll, name, verts.tolist(), faces, mat, location, float(rng.uniform(0, math.pi)))


def _tree(coll: bpy.types.Collection, name: str, bark: bpy.types.Material, leaves: bpy.types.Material,
          location: Sequence[float], height: float) -> None:
    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=True, segments=10, radius1=0.18, radius2=0.12, depth=height * 0.6)
    bmesh.ops.translate(bm, vec=(0.0, 0.0, height * 0.3), verts=bm.verts)
    trunk = _object(coll, f"{name}Trunk", [v.co[:] for v in bm.verts], [[v.index for v in f.verts] for f in bm.faces],
                    bark, location)
    bm.free()
    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=2, radius=height * 0.3)
    bmesh.ops.translate(bm, vec=(0.0, 0.0, height * 0.75), verts=bm.verts)
    _object(coll, f"{name}Crown", [v.co[:] for v in bm.verts], [[v.index for v in f.verts] for f in bm.faces],
            leaves, location)
    bm.free()
    trunk["posesynth_tree"] = True


def build_outdoor(coll: bpy.types.Collection) -> None:
    """The ``outdoor`` environment into ``coll`` (see the module docstring)."""
    rng = np.random.default_rng(2002)
    grass = _material("OutdoorGrass", _hsv(0.27, 0.7, 0.35), _hsv(0.22, 0.6, 0.55), "noise", 40.0, 0.95)
    _boxes(coll, "OutdoorGround", [((0, 0, -0.05), (60.0, 60.0, 0.1))], grass)
    path = _material("OutdoorPath", _hsv(0.09, 0.25, 0.6), _hsv(0.08, 0.3, 0.4), "noise", 25.0, 0.9)
    _boxes(coll, "OutdoorPath", [((0, 0, 0.005), (1.6, 30.0, 0.01))], path, (2.5, 0, 0), 0.3)
    stone = _material("OutdoorRock", _hsv(0.1, 0.05, 0.45), _hsv(0.1, 0.08, 0.25), "noise", 6.0, 0.85)
    for i in range(9):
        r = float(rng.uniform(0.2, 0.6))
        xy = rng.uniform(-9, 9, 2)
        _rock(coll, f"OutdoorRock{i}", stone, rng, (float(xy[0]), float(xy[1]), 0.0), r)
    wood = _material("OutdoorBench", _hsv(0.07, 0.55, 0.45), _hsv(0.06, 0.6, 0.25), "wave", 8.0, 0.6)
    bench = [*_table(1.6, 0.45, 0.45, leg=0.08, top=0.06), ((0, 0.2, 0.75), (1.6, 0.05, 0.35))]
    for i, (x, y, h) in enumerate(((-2.5, 3.0, 0.2), (4.0, -3.5, 2.0), (-6.5, -5.0, 1.0))):
        _boxes(coll, f"OutdoorBench{i}", bench, wood, (x, y, 0.0), h)
    bark = _material("OutdoorBark", _hsv(0.07, 0.5, 0.3), _hsv(0.06, 0.4, 0.15), "wave", 12.0, 0.9)
    leaves = _material("OutdoorLeaves", _hsv(0.3, 0.7, 0.3), _hsv(0.25, 0.6, 0.15), "noise", 8.0, 0.8)
    for i in range(8):
        angle = 2 * math.pi * i / 8 + float(rng.uniform(-0.3, 0.3))
        d = float(rng.uniform(6.5, 12.0))
        _tree(coll, f"OutdoorTree{i}", bark, leaves, (d * math.cos(angle), d * math.sin(angle), 0.0),
              float(rng.uniform(3.5, 6.0)))
    _tree(coll, "OutdoorTreeNear", bark, leaves, (1.2, 1.0, 0.0), 4.0)
    _light(coll, "OutdoorSun", "SUN", 3.0, (0.0, 0.0, 20.0), colour=(1.0, 0.96, 0.9)).rotation_euler = (0.6, 0.2, 0.8)
    _placement_area(coll, [(-5.0, -5.0, 0.0), (5.0, -5.0, 0.0), (5.0, 5.0, 0.0), (-5.0, 5.0, 0.0)])


def build_environment(name: str, collection: bpy.types.Collection | None = None) -> bpy.types.Collection:
    """Build built-in environment ``name`` into ``collection`` (a new one named ``PoseSynthEnv_<name>``, linked to
    no scene, when None); returns it."""
    builders = {"room": build_room, "outdoor": build_outdoor}
    if name not in builders:
        raise ValueError(f"unknown environment {name!r}; built-in environments: {', '.join(BUILTIN_ENVIRONMENTS)}")
    coll = collection or bpy.data.collections.new(f"PoseSynthEnv_{name}")
    builders[name](coll)
    coll["posesynth_environment"] = name
    coll["posesynth_environment_version"] = ENVIRONMENT_VERSION
    return coll
