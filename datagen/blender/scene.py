"""Build the Blender scene of one dataset sample from its plan (datagen.dataset.sampling.plan_sample).

Everything random was drawn in the plan; this module only turns it into Blender data:
a body (posed at the planned frame of the retargeted clip), its appearance, lights,
a world (procedural noise or an HDRI: :mod:`datagen.blender.worlds`), a floor, occluders
(:mod:`datagen.blender.occluders`), and the camera pose.
Frames: world = Blender world (metres, Z up); cameras as OpenCV world-to-camera 4x4.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import bpy
import numpy as np

from datagen import mocap
from datagen.blender import clothes as blender_clothes
from datagen.blender import compat
from datagen.blender.clothes import texture_material
from datagen.blender.landmarks import face_keypoints
from datagen.blender.render_passes import face_majority, split_materials_by_part
from datagen.blender.retarget import read_rig
from datagen.blender.worlds import WorldNodes
from datagen.bodies.bone_map import BONE_MAP_PROP, BoneMap, body_bone_map, derived_joint_names, load_bone_map
from datagen.dataset import parts
from datagen.dataset.rigs import body_facing, egocentric_camera, external_camera
from datagen.dataset.sampling import dominant_sex, load_motion
from datagen.render.conversions import blackbody_rgb
from datagen.retarget.transfer import Retargeted, matrices_to_quaternions, retarget

PERSON_PASS_INDEX = 1
#: Seconds of motion on each side of a sample's frame that are retargeted with it.
RETARGET_WINDOW_S = 1.0


@dataclass
class SampleScene:
    """The built scene of a sample (``joints_world``: canonical joints, ``keypoints_world``: the face keypoints
    ``keypoint_names`` of :func:`datagen.blender.landmarks.face_keypoints`; world metres, posed)."""

    scene: bpy.types.Scene
    armature: bpy.types.Object
    meshes: list[bpy.types.Object]
    bone_map: BoneMap
    result: Retargeted
    frame: int
    joint_names: list[str]
    joints_world: np.ndarray
    appearance: dict[str, Any]
    #: canonical joints derived for this body (datagen.bodies.derived_joints), canonical order
    derived_joints: list[str] = field(default_factory=list)
    keypoint_names: list[str] = field(default_factory=list)
    keypoints_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    keypoint_source: str = "none"
    #: index of the sample's frame in ``result`` (the retargeted window around it)
    result_frame: int = 0
    #: where the body stands in the plan's environment (:func:`datagen.blender.environment.place_body`), else None
    placement: dict[str, Any] | None = None
    #: the world as set (:meth:`datagen.blender.worlds.WorldNodes.set`: kind, HDRI name, path, rotation, strength)
    world: dict[str, Any] = field(default_factory=dict)


def _scale_body(arm: bpy.types.Object, height_m: float) -> None:
    """Scale an asset body to ``height_m`` in its data (armature and meshes), not its objects."""
    from mathutils import Matrix

    S = Matrix.Scale(float(height_m) / float(arm["posesynth_height"]), 4)
    arm.data.transform(S)
    for mesh_obj in _meshes(arm):
        mesh_obj.data.transform(S)
    arm["posesynth_height"] = float(height_m)


def sole_lift(meshes: list[bpy.types.Object]) -> float:
    """Metres to raise a dressed body so that its shoes, not its bare feet, stand on the floor: how far the
    lowest vertex of its shoes lies below the lowest vertex of its skin (rest pose, mesh data coordinates,
    which are world coordinates for a dataset body); 0 without shoes."""
    from datagen.blender.bodies import _coords
    from datagen.bodies.clothes import list_clothes

    shoes = {c.name for c in list_clothes() if c.is_shoes}

    def lowest(objs: list[bpy.types.Object]) -> float:
        z = [float(np.min(_coords(o)[:, 2])) for o in objs if len(o.data.vertices)]
        return min(z) if z else 0.0

    worn = [m for m in meshes if m.get(blender_clothes.CLOTHES_PROP) in shoes]
    if not worn:
        return 0.0
    skin = blender_clothes.skin_meshes(meshes)
    return max(0.0, lowest(skin) - lowest(worn))


def _meshes(arm: bpy.types.Object) -> list[bpy.types.Object]:
    return [o for o in bpy.data.objects if o.type == "MESH" and (o.parent == arm or any(
        m.type == "ARMATURE" and m.object == arm for m in o.modifiers))]


def ensure_part_ids(arm: bpy.types.Object, bone_map: BoneMap, meshes: list[bpy.types.Object]) -> None:
    """Give every body mesh an integer face attribute ``part_id``: the part of the dominant bone of
    most of the face's vertices (bodies built without one; the mannequin has its own)."""
    rig = read_rig(arm)
    bone_part = dict(zip(rig.bone_names, parts.bone_parts(rig.bone_names, rig.parents, bone_map.mapped),
                         strict=True))
    for mesh_obj in meshes:
        mesh = mesh_obj.data
        if "part_id" in mesh.attributes:
            continue
        n = len(mesh.vertices)
        best_w = np.zeros(n)
        best_p = np.full(n, parts.PART_IDS["torso"], dtype=np.int32)
        groups = {g.index: g.name for g in mesh_obj.vertex_groups}
        for v in mesh.vertices:
            for g in v.groups:
                name = groups.get(g.group)
                if name in bone_part and g.weight > best_w[v.index]:
                    best_w[v.index], best_p[v.index] = g.weight, bone_part[name]
        # per face (the majority of its corners), so that every face renders one part in the part pass
        attr = mesh.attributes.new("part_id", "INT", "FACE")
        attr.data.foreach_set("value", face_majority(mesh, best_p).astype(np.int32))


def _new_material(name: str, colour: tuple[float, float, float], roughness: float) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    compat.ensure_material_nodes(mat)
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    return mat


@lru_cache(maxsize=1)
def _skins() -> list[Any]:
    from datagen.bodies.skins import list_skins

    return list_skins()


def _skin_material(name: str, skin: Any) -> bpy.types.Material:
    """A Principled material whose base colour is the skin's texture (base mesh UVs) times its colour.

    The image is loaded once per process and kept (fake user) for the next samples."""
    mat = texture_material(name, skin.diffuse_texture, skin.diffuse_color, roughness=0.5)
    mat["posesynth_skin"] = skin.name
    return mat


def apply_appearance(arm: bpy.types.Object, meshes: list[bpy.types.Object], kind: str, seed: int,
                     sex: str | None = None) -> dict[str, Any]:
    """Skin and clothing colours from ``seed`` (mannequin: its own materials; MakeHuman: one of the shared
    skins, textured, among those tagged ``sex`` when given (a shaped body's dominant sex,
    :func:`datagen.dataset.sampling.dominant_sex`); others: tinted). Returns what the label records:
    ``{"skin": name or None}``."""
    rng = np.random.default_rng(seed)
    if kind == "mannequin":
        from datagen.blender.mannequin import apply_appearance as mannequin_appearance
        from datagen.blender.mannequin import mannequin_mesh

        mannequin_appearance(arm, rng)
        for mat in mannequin_mesh(arm).data.materials:
            if mat is not None and mat.get("posesynth_material_group") in ("upper_clothing", "lower_clothing"):
                _clothing_texture(mat, rng)
        return {"skin": None}
    from datagen.bodies.appearance import sample_skin_tone

    skin = tuple(float(c) for c in sample_skin_tone(rng)[0])
    skins = _skins() if kind == "makehuman" else []
    if sex is not None:
        skins = [k for k in skins if sex in k.tags] or skins
    chosen = skins[int(rng.integers(len(skins)))] if skins else None
    for mesh_obj in meshes:
        mats = [s.material for s in mesh_obj.material_slots if s.material is not None]
        if not mats:  # the MakeHuman base mesh has no material: a MakeHuman skin, else a skin colour
            mat = (_skin_material(f"{arm.name}_skin", chosen) if chosen is not None
                   else _new_material(f"{arm.name}_skin", skin, 0.5))
            mesh_obj.data.materials.append(mat)
            continue
        for mat in mats:
            compat.ensure_material_nodes(mat)
            bsdf = next((n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
            if bsdf is None or bsdf.inputs["Base Color"].is_linked:
                continue
            h, s, v = rng.uniform(), rng.uniform(0.2, 0.8), rng.uniform(0.1, 0.8)
            bsdf.inputs["Base Color"].default_value = (*colorsys.hsv_to_rgb(h, s, v), 1.0)
    return {"skin": chosen.name if chosen is not None else None}


def _clothing_texture(mat: bpy.types.Material, rng: np.random.Generator) -> None:
    """Replace a flat clothing colour by a random procedural pattern (stripes, checks or noise)
    between the material's colour and a second random one."""
    nt = mat.node_tree
    bsdf = next((n for n in nt.nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is None or bsdf.inputs["Base Color"].is_linked:
        return
    base = tuple(bsdf.inputs["Base Color"].default_value)
    kind = ("ShaderNodeTexWave", "ShaderNodeTexChecker", "ShaderNodeTexNoise", None)[int(rng.integers(4))]
    if kind is None:
        return  # plain fabric
    tex = nt.nodes.new(kind)
    tex.inputs["Scale"].default_value = float(rng.uniform(2.0, 12.0))
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = base
    ramp.color_ramp.elements[1].color = (*colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.1, 0.8),
                                                              rng.uniform(0.05, 0.9)), 1.0)
    nt.links.new(tex.outputs["Fac"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])


def pose_frame(arm: bpy.types.Object, result: Retargeted, frame: int) -> None:
    """Set the armature's pose to frame ``frame`` of a retarget (no keyframes)."""
    q = matrices_to_quaternions(result.local_rotations[frame])  # this frame only (the sign does not matter)
    for b, name in enumerate(result.rig.bone_names):
        pb = arm.pose.bones[name]
        pb.rotation_mode = "QUATERNION"
        pb.rotation_quaternion = tuple(q[b])
        if name == result.bone_map.root:
            pb.location = tuple(result.root_location[frame])
    bpy.context.view_layer.update()


def posed_joints(arm: bpy.types.Object, result: Retargeted) -> tuple[list[str], np.ndarray]:
    """Canonical joints (K, 3, world metres) of the posed armature as Blender evaluates it."""
    mw = np.array(arm.matrix_world)
    heads = np.array([mw[:3, :3] @ np.array(arm.pose.bones[n].head) + mw[:3, 3] for n in result.rig.bone_names])
    tails = np.array([mw[:3, :3] @ np.array(arm.pose.bones[n].tail) + mw[:3, 3] for n in result.rig.bone_names])
    return result.bone_map.positions(result.rig.bone_names, heads, tails)


def _external_pose(pose: dict[str, Any], names: list[str], J: np.ndarray) -> np.ndarray:
    """The OpenCV world-to-camera of the planned external camera ``pose`` for joints ``J`` (K, 3, world)."""
    facing = body_facing(J[names.index("l_hip")], J[names.index("r_hip")])
    target = J[names.index("pelvis")] + np.asarray(pose["target_offset_m"])
    return external_camera(target, facing, pose["azimuth"], pose["elevation"], pose["distance_m"], pose["roll"])


def _external_eye(pose: dict[str, Any], names: list[str], J: np.ndarray) -> np.ndarray:
    """The world position (3,) of the planned external camera for joints ``J``."""
    w2c = _external_pose(pose, names, J)
    return -w2c[:3, :3].T @ w2c[:3, 3]


def body_anchor(sample: SampleScene) -> tuple[np.ndarray, np.ndarray]:
    """(pelvis (3,) world metres, horizontal unit facing) of the posed body: what an external camera aims at."""
    names, J = sample.joint_names, sample.joints_world
    return J[names.index("pelvis")], body_facing(J[names.index("l_hip")], J[names.index("r_hip")])


def camera_pose(plan: dict[str, Any], sample: SampleScene) -> np.ndarray:
    """The OpenCV world-to-camera of the planned rig for the posed body."""
    names, J = sample.joint_names, sample.joints_world
    pose = plan["pose"]
    if plan["rig"] == "external":
        return _external_pose(pose, names, J)
    # egocentric: the head bone's rotation since rest turns the rest facing and up with the head
    head_bone = next(b for b, (h, _) in sample.bone_map.mapped.items() if h == "head")
    arm = sample.armature
    mw = np.array(arm.matrix_world)[:3, :3]
    posed = mw @ np.array(arm.pose.bones[head_bone].matrix)[:3, :3]
    rest = mw @ np.array(arm.data.bones[head_bone].matrix_local)[:3, :3]
    turn = posed @ rest.T
    rig = sample.result.rig
    rest_names, rest_J = sample.bone_map.positions(rig.bone_names, rig.world_heads, rig.world_tails)
    rest_facing = body_facing(rest_J[rest_names.index("l_hip")], rest_J[rest_names.index("r_hip")])
    return egocentric_camera(J[names.index("head")], turn @ rest_facing, turn @ np.array([0.0, 0.0, 1.0]),
                             pose["pitch"], pose["forward_m"], pose["up_m"], np.asarray(pose["jitter_rot"]),
                             np.asarray(pose["jitter_shift_m"]))


#: Collection (not linked to any scene) holding the asset bodies a stage copies per sample.
TEMPLATE_COLLECTION = "PoseSynthBodyTemplates"


class SampleStage:
    """One Blender scene per worker, changed per sample instead of rebuilt (see docs/rendering.md).

    The world, the floor, the lights and the cameras are built once and only have their
    values changed; the body of the previous sample is removed and the next one made:
    the mannequin from its seed (its geometry depends on it), an asset body as a copy of
    a template built once per kind (a file import costs seconds), a MakeHuman copy given
    the planned macro shape (vertex coordinates and bones, :mod:`datagen.blender.shapes`),
    scaled in its data.
    Every data block a sample created is removed before the next one (memory stays flat).
    The labels are those of a scene built from nothing for the same plan.
    """

    def __init__(self) -> None:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.scene = bpy.context.scene
        self.templates: dict[str, bpy.types.Object] = {}
        self.clothes_templates: dict[str, bpy.types.Object] = {}
        self.cameras: dict[str, bpy.types.Object] = {}
        self.environments: dict[str, Any] = {}  # scene.blend entry -> datagen.blender.environment.Environment
        self._body: list[bpy.types.ID] = []
        self._lights: list[bpy.types.Object] = []
        self._occluders: list[bpy.types.ID] = []
        self.occluder_info: list[dict[str, Any]] = []  # what the label records of the current occluders
        self.worlds = WorldNodes(self.scene)
        self._build_floor()

    # ----------------------------------------------------------------- persistent parts

    def _build_floor(self) -> None:
        size = 15.0
        mesh = bpy.data.meshes.new("PoseSynthFloor")
        mesh.from_pydata([(-size, -size, 0), (size, -size, 0), (size, size, 0), (-size, size, 0)], [],
                         [(0, 1, 2, 3)])
        self.floor = bpy.data.objects.new("PoseSynthFloor", mesh)
        self.scene.collection.objects.link(self.floor)
        mat = _new_material("PoseSynthFloor", (0.5, 0.5, 0.5), 0.8)
        nt = mat.node_tree
        self._floor_checker = nt.nodes.new("ShaderNodeTexChecker")
        bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
        nt.links.new(self._floor_checker.outputs["Color"], bsdf.inputs["Base Color"])
        self._floor_bsdf = bsdf
        mesh.materials.append(mat)
        self.floor.pass_index = 0

    def camera(self, kind: str) -> bpy.types.Object:
        """The stage's camera object of ``kind`` (made once; the renderer configures it per sample)."""
        from datagen.blender.render_setup import new_camera

        if kind not in self.cameras:
            self.cameras[kind] = new_camera(self.scene, f"PoseSynth{kind.capitalize()}")
        return self.cameras[kind]

    def set_world(self, background: dict[str, Any], world: dict[str, Any] | None = None) -> dict[str, Any]:
        """The planned world (:mod:`datagen.blender.worlds`); returns what the label records."""
        return self.worlds.set(background, world)

    def set_occluders(self, occluders: list[dict[str, Any]], world_to_camera: np.ndarray,
                      pelvis_world: np.ndarray) -> list[dict[str, Any]]:
        """Replace the previous sample's occluders by the planned ones (:mod:`datagen.blender.occluders`)."""
        from datagen.blender.occluders import place_occluders

        self.clear_occluders()
        self._occluders, self.occluder_info = place_occluders(self.scene, occluders, world_to_camera, pelvis_world)
        return self.occluder_info

    def clear_occluders(self) -> None:
        """Remove the occluders (objects, meshes, materials) of the previous sample."""
        if self._occluders:
            bpy.data.batch_remove(self._occluders)
            self._occluders = []
        self.occluder_info = []

    def set_floor(self, background: dict[str, Any]) -> None:
        """Show the floor (or not) with the planned colours and checker scale."""
        self.floor.hide_render = not background["floor"]
        h, s, v = background["hue"], background["saturation"], background["value"]
        colour1 = (*colorsys.hsv_to_rgb((h + 0.5) % 1.0, s * 0.6, v * 0.7), 1.0)
        self._floor_bsdf.inputs["Base Color"].default_value = colour1
        self._floor_checker.inputs["Scale"].default_value = float(background["noise_scale"]) * 2.0
        self._floor_checker.inputs["Color1"].default_value = colour1
        self._floor_checker.inputs["Color2"].default_value = (*colorsys.hsv_to_rgb((h + 0.6) % 1.0, s * 0.4,
                                                                                   v * 0.4), 1.0)

    def set_lights(self, lights: list[dict[str, Any]], centre: np.ndarray) -> None:
        """Point lights as planned, placed around ``centre`` (world metres); unused ones are hidden."""
        while len(self._lights) < len(lights):
            i = len(self._lights)
            obj = bpy.data.objects.new(f"PoseSynthLight{i}", bpy.data.lights.new(f"PoseSynthLight{i}", "POINT"))
            obj.data.shadow_soft_size = 0.3
            self.scene.collection.objects.link(obj)
            self._lights.append(obj)
        for i, obj in enumerate(self._lights):
            obj.hide_render = i >= len(lights)
            if i >= len(lights):
                continue
            spec = lights[i]
            obj.data.energy = float(spec["power_w"])
            obj.data.color = blackbody_rgb(float(spec["colour_temperature_k"]))
            el, az, d = spec["elevation"], spec["azimuth"], spec["distance_m"]
            obj.location = tuple(centre + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                                                        math.sin(el)]))

    # ----------------------------------------------------------------- the body

    def _template(self, body: dict[str, Any]) -> bpy.types.Object:
        """The asset body of plan body ``body`` (its ``kind``, or for kind ``"file"`` its ``file``) as built
        from its files, with part ids and derived joints, outside every scene; built once per worker."""
        from datagen.blender.bodies import build_body
        from datagen.blender.user_rig import build_user_rig, store_derived_joints

        kind = body["kind"]
        key = kind if kind != "file" else f"file:{body['file']}"
        if key not in self.templates:
            coll = bpy.data.collections.get(TEMPLATE_COLLECTION) or bpy.data.collections.new(TEMPLATE_COLLECTION)
            coll.use_fake_user = True
            if kind == "file":
                arm = build_user_rig(body["file"], collection=coll, bone_map_dirs=body.get("bone_map_dirs") or None)
            else:
                arm = build_body(kind, collection=coll)
                store_derived_joints(arm, load_bone_map(str(arm[BONE_MAP_PROP])), f"body {kind!r}: ")
            meshes = _meshes(arm)
            ensure_part_ids(arm, body_bone_map(arm), meshes)
            for obj in [arm, *meshes]:  # the importers may link to the scene as well
                for c in list(obj.users_collection):
                    if c != coll:
                        c.objects.unlink(obj)
            self.templates[key] = arm
        return self.templates[key]

    def _clothes_template(self, name: str) -> bpy.types.Object:
        """Clothing item ``name`` fitted to the (unshaped) MakeHuman template, with part ids, worn by no body."""
        if name not in self.clothes_templates:
            arm = self._template({"kind": "makehuman"})
            coll = bpy.data.collections[TEMPLATE_COLLECTION]
            (garment,) = blender_clothes.build_clothes(arm, [name], collection=coll, hide_skin=False)
            ensure_part_ids(arm, body_bone_map(arm), [garment])
            blender_clothes.detach(garment)  # a sample wears a copy and hides its own skin
            self.clothes_templates[name] = garment
        return self.clothes_templates[name]

    def _dress(self, arm: bpy.types.Object, names: list[str], shaped: Any = None) -> None:
        """Put the clothing items ``names`` on the (unscaled) MakeHuman copy ``arm`` and hide the skin they cover;
        ``shaped`` is the :class:`~datagen.bodies.makehuman.MakeHumanBody` the copy was reshaped to (or None):
        the garments are then refitted to its base mesh."""
        skin = _meshes(arm)
        garments = [blender_clothes.attach_copy(self._clothes_template(n), arm, self.scene.collection) for n in names]
        if shaped is not None and shaped.shape is not None:
            from datagen.bodies.mh_shape import MacroShape, shaped_vertices

            base = shaped_vertices(MacroShape.from_dict(shaped.shape))
            for garment in garments:
                blender_clothes.refit(garment, base, shaped.translation)
        hidden = blender_clothes.items(names)
        for mesh_obj in skin:
            blender_clothes.hide_covered_skin(mesh_obj, hidden, blender_clothes.source_index())

    def _copy_template(self, body: dict[str, Any]) -> bpy.types.Object:
        template = self._template(body)
        arm = template.copy()
        arm.data = template.data.copy()
        self.scene.collection.objects.link(arm)
        for src in _meshes(template):
            obj = src.copy()
            obj.data = src.data.copy()
            for slot in obj.material_slots:  # the appearance edits materials: never the template's
                if slot.material is not None:
                    slot.material = slot.material.copy()
            if obj.parent == template:
                obj.parent = arm
            for mod in obj.modifiers:
                if mod.type == "ARMATURE" and mod.object == template:
                    mod.object = arm
            self.scene.collection.objects.link(obj)
        return arm

    def clear_body(self) -> None:
        """Remove the current body and every data block it used that nothing else uses."""
        if self._body:
            bpy.data.batch_remove([i for i in self._body if i is not None])
            self._body = []
        for coll in (bpy.data.meshes, bpy.data.armatures, bpy.data.materials, bpy.data.images,
                     bpy.data.node_groups, bpy.data.textures):
            orphans = [i for i in coll if i.users == 0 and not i.use_fake_user]
            if orphans:
                bpy.data.batch_remove(orphans)

    def _new_body(self, body: dict[str, Any]) -> bpy.types.Object:
        from datagen.blender.bodies import build_body

        if body["kind"] == "mannequin":
            return build_body("mannequin", height=float(body["height_m"]), rng=int(body["seed"]))
        arm = self._copy_template(body)
        shaped = None
        if body["kind"] == "makehuman" and body.get("shape") is not None:
            from datagen.blender.shapes import reshape_makehuman
            from datagen.bodies.mh_shape import MacroShape

            shaped = reshape_makehuman(arm, MacroShape.from_dict(body["shape"]))  # at the template's size, then scaled
        if body.get("clothes"):  # after the reshape (it sets the one body mesh), before the scaling
            self._dress(arm, list(body["clothes"]), shaped)
        _scale_body(arm, float(body["height_m"]))
        return arm

    def _place_in_environment(self, plan: dict[str, Any], arm: bpy.types.Object, meshes: list[bpy.types.Object],
                              names: list[str], joints: np.ndarray) -> dict[str, Any] | None:
        """Show the plan's environment (loaded once per worker; the others and the stage's floor hidden) and move
        the body to its collision-free placement; None (and every environment hidden) for the open world."""
        spec = plan.get("scene")
        key = (spec.get("file") or spec["environment"]) if spec else None
        if spec and key not in self.environments:
            from datagen.blender.environment import load_environment

            self.environments[key] = load_environment(self.scene, spec)
        for k, env in self.environments.items():
            env.set_visible(k == key)
        if not spec:
            return None
        from datagen.blender.environment import place_body

        def eye(J: np.ndarray) -> np.ndarray | None:
            return _external_eye(plan["pose"], names, J) if plan["rig"] == "external" else None

        return place_body(self.environments[key], spec["candidates"], arm, meshes, names, joints, eye)

    # ----------------------------------------------------------------- a sample

    def build(self, plan: dict[str, Any], frames: tuple[int, int] | None = None) -> SampleScene:
        """The scene of ``plan``: the posed, dressed body, lights, world and floor. ``frames`` = (first, last)
        mocap frames the body will be posed at (a sequence, :mod:`datagen.blender.sequence_render`): the
        retarget covers them all. The occluders need the camera pose: :meth:`set_occluders`."""
        self.clear_occluders()
        self.clear_body()
        arm = self._new_body(plan["body"])
        meshes = _meshes(arm)
        self._body = [arm, arm.data, *meshes, *(m.data for m in meshes)]
        bone_map = body_bone_map(arm)  # with the joints derived for the body (Quaternius' neck and toes, ...)
        missing = [j for j in mocap.canonical_joints() if j not in bone_map.terms]
        if missing:
            raise ValueError(f"body {plan['body']['kind']!r} does not realise the canonical joints {missing}; "
                             "dataset labels need all of them (choose another body.kinds)")
        ensure_part_ids(arm, bone_map, meshes)
        for m in meshes:
            m.pass_index = PERSON_PASS_INDEX
        appearance = apply_appearance(arm, meshes, plan["body"]["kind"], int(plan["appearance_seed"]),
                                      dominant_sex(plan["body"].get("shape")))
        for m in meshes:  # part labels from the beauty render's Material Index pass
            split_materials_by_part(m)
        motion = load_motion(plan["clip"])
        # retarget a window of the clip around the frame (the foot-contact correction looks at
        # neighbouring frames; the whole clip would cost more and change nothing visible)
        window = round(RETARGET_WINDOW_S * motion.fps)
        first, last = frames or (int(plan["frame"]), int(plan["frame"]))
        start = max(0, min(first, int(plan["frame"])) - window)
        result = retarget(motion.slice(start, max(last, int(plan["frame"])) + window + 1), read_rig(arm), bone_map)
        frame = int(plan["frame"]) - start
        appearance["sole_lift_m"] = lift = sole_lift(meshes)
        arm.location.z = lift  # shoes on the floor (the retarget grounds the bare feet)
        pose_frame(arm, result, frame)
        names, joints = posed_joints(arm, result)
        placement = self._place_in_environment(plan, arm, meshes, names, joints)
        if placement is not None:
            names, joints = posed_joints(arm, result)
        skin = blender_clothes.skin_meshes(meshes)  # the landmarks are on the body's mesh
        kp_names, kp_world, kp_source = face_keypoints(arm, skin, bone_map)
        world = self.set_world(plan["background"], plan.get("world"))
        self.set_floor(plan["background"])
        self.floor.hide_render |= placement is not None  # the environment has its own floor
        scale = float((plan.get("world") or {}).get("light_scale", 1.0))  # dimmer beside an HDRI
        self.set_lights([{**light, "power_w": light["power_w"] * scale} for light in plan["lights"]],
                        joints[names.index("pelvis")])
        return SampleScene(self.scene, arm, meshes, bone_map, result, int(plan["frame"]), names, joints, appearance,
                           derived_joint_names(arm), kp_names, kp_world, kp_source, result_frame=frame,
                           placement=placement, world=world)


def build_sample_scene(plan: dict[str, Any]) -> SampleScene:
    """A fresh scene for ``plan`` (a new :class:`SampleStage`; workers keep one stage for all samples)."""
    return SampleStage().build(plan)
