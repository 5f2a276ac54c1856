"""The world of a sample (Blender side): procedural noise, an HDRI, or both, as planned.

The plan (:func:`datagen.dataset.scene_plan.plan_world`) names the world kind and the HDRI (a bundled
name or a file) with its rotation about world Z (radians) and strength. One world node tree is built
per stage; per sample only its values and the link into the World Output change:

* ``procedural``: Background(noise ramp colour, strength ``background.ambient``), no importance map
  (smooth: measured no loss, docs/rendering.md);
* ``hdri`` and ``backplate``: Background(Environment texture, strength), mapped by a Mapping node
  rotated about Z, with a MANUAL importance map of :data:`HDRI_MAP_RESOLUTION` (a backplate's
  transparent film hides it from the camera: :mod:`datagen.render.backplate`);
* ``hdri_procedural``: a Mix Shader by Light Path "Is Camera Ray": camera rays see the noise
  background, every other ray the HDRI.
"""

from __future__ import annotations

import colorsys
from pathlib import Path
from typing import Any

import bpy

from datagen.blender import compat
from datagen.blender.images import resident_image
from datagen.dataset.scene_plan import BUNDLED_HDRIS

#: World importance-map resolution for HDRI (and image) worlds. A map of an image costs little to
#: build (1-spp render calls take the same time at 256 and 1024); at 256 a small bright sun is
#: smeared over many map cells and 16-spp renders show denoised colour blotches (the city HDRI:
#: 30.7 dB at 256, 40.5 dB at 1024 against 512 spp; docs/rendering.md "Worlds").
HDRI_MAP_RESOLUTION = 1024


def bundled_hdri_dir() -> Path:
    """This Blender's folder of bundled HDRIs (``datafiles/studiolights/world``)."""
    return Path(bpy.utils.system_resource("DATAFILES", path="studiolights/world"))


def hdri_path(name: str) -> Path:
    """The file of a planned HDRI: a bundled name (:data:`BUNDLED_HDRIS`) or a path."""
    if name in BUNDLED_HDRIS:
        return bundled_hdri_dir() / f"{name}.exr"
    return Path(name)


class WorldNodes:
    """The stage's world node tree (built once) and :meth:`set`, which applies one sample's plan."""

    def __init__(self, scene: bpy.types.Scene) -> None:
        world = bpy.data.worlds.new("PoseSynthWorld")
        scene.world = world
        compat.ensure_world_nodes(world)
        self.world = world
        nt = world.node_tree
        nt.nodes.clear()
        self.out = nt.nodes.new("ShaderNodeOutputWorld")
        self.bg = nt.nodes.new("ShaderNodeBackground")  # procedural
        self.noise = nt.nodes.new("ShaderNodeTexNoise")
        self.ramp = nt.nodes.new("ShaderNodeValToRGB")
        nt.links.new(self.noise.outputs["Fac"], self.ramp.inputs["Fac"])
        nt.links.new(self.ramp.outputs["Color"], self.bg.inputs["Color"])
        self.hdri_bg = nt.nodes.new("ShaderNodeBackground")
        self.env = nt.nodes.new("ShaderNodeTexEnvironment")
        coords = nt.nodes.new("ShaderNodeTexCoord")
        self.mapping = nt.nodes.new("ShaderNodeMapping")
        nt.links.new(coords.outputs["Generated"], self.mapping.inputs["Vector"])
        nt.links.new(self.mapping.outputs["Vector"], self.env.inputs["Vector"])
        nt.links.new(self.env.outputs["Color"], self.hdri_bg.inputs["Color"])
        self.mix = nt.nodes.new("ShaderNodeMixShader")
        path = nt.nodes.new("ShaderNodeLightPath")
        nt.links.new(path.outputs["Is Camera Ray"], self.mix.inputs["Fac"])
        nt.links.new(self.hdri_bg.outputs["Background"], self.mix.inputs[1])
        nt.links.new(self.bg.outputs["Background"], self.mix.inputs[2])

    def _output(self, socket: bpy.types.NodeSocket) -> None:
        nt = self.world.node_tree
        for link in list(self.out.inputs["Surface"].links):
            nt.links.remove(link)
        nt.links.new(socket, self.out.inputs["Surface"])

    def set(self, background: dict[str, Any], world: dict[str, Any] | None) -> dict[str, Any]:
        """Apply the planned ``background`` (procedural colours, ambient strength) and ``world`` (None: a plan
        from before worlds, procedural). Returns what the label records: ``{"kind", "hdri": {"name",
        "path", "rotation_deg", "strength"} | None, "light_scale"}``."""
        import math

        world = world or {"kind": "procedural", "hdri": None}
        kind = world["kind"]
        self.bg.inputs["Strength"].default_value = float(background["ambient"])
        self.noise.inputs["Scale"].default_value = float(background["noise_scale"])
        h, s, v = background["hue"], background["saturation"], background["value"]
        self.ramp.color_ramp.elements[0].color = (*colorsys.hsv_to_rgb(h, s, v * 0.4), 1.0)
        self.ramp.color_ramp.elements[1].color = (*colorsys.hsv_to_rgb((h + 0.1) % 1.0, s, v), 1.0)
        cycles = self.world.cycles
        if kind == "procedural":
            self.env.image = None
            self._output(self.bg.outputs["Background"])
            # a smooth procedural background needs no importance map (measured: no loss, ~1 s per render saved)
            cycles.sampling_method = "NONE"
            return {"kind": kind, "hdri": None, "light_scale": float(world.get("light_scale", 1.0))}
        spec = world["hdri"]
        path = hdri_path(spec["name"])
        if not path.is_file():
            raise FileNotFoundError(f"world: HDRI {spec['name']!r}: {path} does not exist")
        self.env.image = resident_image(path)
        self.mapping.inputs["Rotation"].default_value = (0.0, 0.0, float(spec["rotation"]))
        self.hdri_bg.inputs["Strength"].default_value = float(spec["strength"])
        self._output(self.mix.outputs["Shader"] if kind == "hdri_procedural" else self.hdri_bg.outputs["Background"])
        cycles.sampling_method = "MANUAL"
        cycles.sample_map_resolution = HDRI_MAP_RESOLUTION
        return {"kind": kind, "hdri": {"name": Path(spec["name"]).stem, "path": str(path),
                                       "rotation_deg": math.degrees(float(spec["rotation"])),
                                       "strength": float(spec["strength"])},
                "light_scale": float(world.get("light_scale", 1.0))}
