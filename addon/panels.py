"""Sidebar panels (View3D > Sidebar > PoseSynth) and the File > Import entry.

Panels only lay out ``Scene.posesynth`` and hand its values to the operators' properties.
"""

import bpy

from .operators import ImportEstimate


class _PoseSynthPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "PoseSynth"


def _column(layout: bpy.types.UILayout) -> bpy.types.UILayout:
    """A panel's column in Blender's property-split layout (labels left, values right), so that every
    label reads whole at the default sidebar width."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout.column()


class MocapPanel(_PoseSynthPanel, bpy.types.Panel):
    """Mocap: a clip, a body template and the Retarget button."""

    bl_idname = "POSESYNTH_PT_mocap"
    bl_label = "Mocap"

    def draw(self, context: bpy.types.Context) -> None:
        s = context.scene.posesynth
        col = _column(self.layout)
        col.prop(s, "mocap_path", text="Clip")
        col.prop(s, "body")
        op = col.operator("posesynth.retarget_mocap", icon="ARMATURE_DATA")
        op.filepath, op.body = s.mocap_path, s.body
        if s.body_object is not None:
            col.label(text=f"Body: {s.body_object.name}", icon="OUTLINER_OB_ARMATURE")


class CameraPanel(_PoseSynthPanel, bpy.types.Panel):
    """Camera: model, intrinsics (pixels), rig, random draw and a preview render."""

    bl_idname = "POSESYNTH_PT_camera"
    bl_label = "Camera"

    def draw(self, context: bpy.types.Context) -> None:
        s = context.scene.posesynth
        col = _column(self.layout)
        col.prop(s, "camera_model", expand=True)
        sub = col.column(align=True)
        sub.prop(s, "width")
        sub.prop(s, "height")
        col.prop(s, "focal_px", text="Focal px")
        if s.camera_model == "FISHEYE":
            col.prop(s, "fov_deg", text="FOV")
            sub = col.column(align=True)
            sub.prop(s, "k1")
            sub.prop(s, "k2")
        col.prop(s, "egocentric")
        row = col.row(align=True)
        for randomise in (False, True):
            op = row.operator("posesynth.setup_camera", text="Randomise" if randomise else "Set up",
                              icon="FILE_REFRESH" if randomise else "CAMERA_DATA")
            op.model, op.width, op.height, op.egocentric = s.camera_model, s.width, s.height, s.egocentric
            op.focal_px, op.fov_deg, op.k1, op.k2 = s.focal_px, s.fov_deg, s.k1, s.k2
            op.randomise, op.seed = randomise, s.camera_seed
        col.prop(s, "preview_samples")
        op = col.operator("posesynth.render_preview", text="Preview", icon="RENDER_STILL")
        op.samples = s.preview_samples
        if s.last_render:
            col.label(text=f"Last: {bpy.path.basename(s.last_render)}", icon="IMAGE_DATA")


class DatasetPanel(_PoseSynthPanel, bpy.types.Panel):
    """Dataset: preset, size and output; renders in a background Blender with progress and cancel."""

    bl_idname = "POSESYNTH_PT_dataset"
    bl_label = "Dataset"

    def draw(self, context: bpy.types.Context) -> None:
        s = context.scene.posesynth
        state = context.window_manager.posesynth_job
        col = _column(self.layout)
        col.prop(s, "preset")
        sub = col.column(align=True)
        sub.prop(s, "count")
        sub.prop(s, "dataset_seed")
        col.prop(s, "output_dir")
        sub = col.column(align=True)
        sub.prop(s, "dataset_width")
        sub.prop(s, "dataset_height")
        col.prop(s, "dataset_samples")
        col.prop(s, "use_mocap", text="Mocap clip")
        if state.running:
            if hasattr(col, "progress"):  # UILayout.progress exists from Blender 4.0 (feature test)
                col.progress(factor=state.progress / 100.0, type="BAR", text=state.status)
            else:
                col.label(text=f"{state.status} ({state.progress:.0f} %)", icon="RENDER_ANIMATION")
            col.operator("posesynth.cancel_dataset", icon="CANCEL")
            return
        op = col.operator("posesynth.render_dataset", text="Render", icon="RENDER_ANIMATION")
        op.preset, op.count, op.seed, op.directory = s.preset, s.count, s.dataset_seed, s.output_dir
        op.width, op.height, op.samples = s.dataset_width, s.dataset_height, s.dataset_samples
        op.clip, op.body = (s.mocap_path, s.body) if s.use_mocap else ("", "")
        if state.status:
            col.label(text=f"Last: {state.status}")


class EstimatePanel(_PoseSynthPanel, bpy.types.Panel):
    """Estimate: run estimator A or B on an image, a folder, a video or the last render; import an estimate or
    sequence file (optionally retargeted onto a body template)."""

    bl_idname = "POSESYNTH_PT_estimate"
    bl_label = "Estimate"

    def draw(self, context: bpy.types.Context) -> None:
        s = context.scene.posesynth
        col = _column(self.layout)
        col.prop(s, "use_last_render", text="Last render")
        if not s.use_last_render:
            col.prop(s, "image_path", text="Input")
        col.prop(s, "estimator", text="")
        col.prop(s, "estimate_onto_body", text="Onto body")
        if s.estimate_onto_body:
            col.prop(s, "estimate_body", text="Body")
        op = col.operator("posesynth.estimate_image", text="Run", icon="PLAY")
        op.image, op.use_last_render, op.estimator = s.image_path, s.use_last_render, s.estimator
        op.onto_body, op.body = s.estimate_onto_body, s.estimate_body
        op = col.operator("posesynth.import_estimate", text="Import", icon="IMPORT")
        op.filepath, op.onto_body, op.body = s.estimate_path, s.estimate_onto_body, s.estimate_body
        if s.estimate_path:
            col.label(text=f"File: {bpy.path.basename(s.estimate_path)}", icon="FILE")


def menu_import(self: bpy.types.Menu, context: bpy.types.Context) -> None:
    """File > Import > PoseSynth estimate (.json)."""
    self.layout.operator(ImportEstimate.bl_idname, text="PoseSynth estimate (.json)")


CLASSES = (MocapPanel, CameraPanel, DatasetPanel, EstimatePanel)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
