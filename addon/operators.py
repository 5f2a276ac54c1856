"""Operators: each parses its properties and calls ``datagen.blender`` (no logic here).

Ids (a contract): ``posesynth.retarget_mocap``, ``posesynth.setup_camera``,
``posesynth.render_preview``, ``posesynth.render_dataset`` (+ ``posesynth.cancel_dataset``),
``posesynth.estimate_image``, ``posesynth.import_estimate``. ``datagen`` is imported inside
``execute`` so that a missing dependency becomes a clear error report, not a failed add-on.
"""

from pathlib import Path
from typing import Any

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from . import preferences
from .properties import BODY_ITEMS, CAMERA_MODEL_ITEMS, ESTIMATOR_ITEMS, PRESET_ITEMS

#: Seconds between two progress updates of a dataset job.
JOB_POLL_S = 0.5


def _fail(op: bpy.types.Operator, exc: BaseException | str) -> set[str]:
    op.report({"ERROR"}, f"PoseSynth: {exc}")
    return {"CANCELLED"}


def _path(text: str) -> str:
    """A UI path as an absolute file-system path ("//" = the .blend's folder)."""
    return str(Path(bpy.path.abspath(text)).expanduser()) if text else ""


# --------------------------------------------------------------------------- mocap


class RetargetMocap(bpy.types.Operator):
    """Retarget a mocap clip onto a new body (or the active PoseSynth body) and bake it as an action"""

    bl_idname = "posesynth.retarget_mocap"
    bl_label = "Retarget"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    filepath: StringProperty(name="Mocap file", subtype="FILE_PATH", default="")
    body: EnumProperty(name="Body", items=BODY_ITEMS, default="mannequin")
    use_active: BoolProperty(name="Onto active body", default=False,
                             description="Retarget onto the active PoseSynth armature instead of a new body")

    def execute(self, context: bpy.types.Context) -> set[str]:
        if not self.filepath:
            return _fail(self, "choose a mocap file (.bvh or .amc)")
        target = context.active_object if self.use_active else None
        if self.use_active and (target is None or target.type != "ARMATURE" or "posesynth_bone_map" not in target):
            return _fail(self, "the active object is not a PoseSynth body")
        try:
            from datagen.blender.addon_actions import retarget_mocap

            arm = retarget_mocap(context.scene, _path(self.filepath), self.body, target,
                                 _path(preferences.get(context).data_dir) or None)
        except Exception as exc:  # reported to the user, the scene keeps what was made
            return _fail(self, exc)
        context.scene.posesynth.body_object = arm
        self.report({"INFO"}, f"PoseSynth: {Path(self.filepath).name} retargeted onto {arm.name}")
        return {"FINISHED"}


# --------------------------------------------------------------------------- camera


class SetupCamera(bpy.types.Operator):
    """Create or update the PoseSynth camera (pinhole or fisheye, external or egocentric)"""

    bl_idname = "posesynth.setup_camera"
    bl_label = "Set up camera"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    model: EnumProperty(name="Model", items=CAMERA_MODEL_ITEMS, default="PINHOLE")
    focal_px: FloatProperty(name="Focal (px)", default=0.0, min=0.0)
    fov_deg: FloatProperty(name="Field of view", default=190.0, min=10.0, max=220.0)
    k1: FloatProperty(name="k1", default=0.0)
    k2: FloatProperty(name="k2", default=0.0)
    egocentric: BoolProperty(name="Egocentric", default=False)
    width: IntProperty(name="Width", default=256, min=8, max=8192)
    height: IntProperty(name="Height", default=256, min=8, max=8192)
    randomise: BoolProperty(name="Randomise", default=False,
                            description="Draw the intrinsics like the dataset presets (and show them in the panel)")
    seed: IntProperty(name="Seed", default=0, min=0)

    def execute(self, context: bpy.types.Context) -> set[str]:
        settings = context.scene.posesynth
        body = settings.body_object
        if body is not None and (body.type != "ARMATURE" or body.name not in context.scene.objects):
            body = None
        try:
            from datagen.blender import addon_actions as actions
            from datagen.core.camera_samplers import random_camera_model, ui_camera_model

            if self.randomise:
                model = random_camera_model(self.model, self.width, self.height, self.seed, self.fov_deg)
                settings.focal_px = model.fx
                settings.k1, settings.k2 = (tuple(model.k[:2]) if hasattr(model, "k") else (0.0, 0.0))
                settings.camera_seed = self.seed + 1
            else:
                model = ui_camera_model(self.model, self.width, self.height, self.focal_px, self.fov_deg,
                                           self.k1, self.k2)
            cam = actions.setup_camera(context.scene, model, self.egocentric, body)
        except Exception as exc:
            return _fail(self, exc)
        self.report({"INFO"}, f"PoseSynth: {cam.name}: {model.model} camera, "
                              f"{'egocentric' if self.egocentric else 'external'}")
        return {"FINISHED"}


class RenderPreview(bpy.types.Operator):
    """Render the scene camera with its exact PoseSynth model (Cycles, CPU)"""

    bl_idname = "posesynth.render_preview"
    bl_label = "Preview render"

    samples: IntProperty(name="Samples", default=16, min=1, max=4096)
    filepath: StringProperty(name="PNG file", subtype="FILE_PATH", default="",
                             description="Where the preview goes (default: Blender's temporary folder)")

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            from datagen.blender.addon_actions import render_preview

            path = render_preview(context.scene, context.scene.camera, self.samples, _path(self.filepath) or None)
        except Exception as exc:
            return _fail(self, exc)
        context.scene.posesynth.last_render = str(path)
        self.report({"INFO"}, f"PoseSynth: preview written to {path} (image 'PoseSynth Preview')")
        return {"FINISHED"}


# --------------------------------------------------------------------------- dataset


class RenderDataset(bpy.types.Operator):
    """Render a dataset in a background Blender process (progress in the panel; Esc or Cancel stops it)"""

    bl_idname = "posesynth.render_dataset"
    bl_label = "Render dataset"

    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default="external_pinhole")
    count: IntProperty(name="Count", default=10, min=1)
    seed: IntProperty(name="Seed", default=0, min=0)
    directory: StringProperty(name="Output", subtype="DIR_PATH", default="")
    width: IntProperty(name="Width", default=256, min=8, max=8192)
    height: IntProperty(name="Height", default=256, min=8, max=8192)
    samples: IntProperty(name="Samples", default=16, min=1, max=4096)
    clip: StringProperty(name="Clip", subtype="FILE_PATH", default="",
                         description="Only this motion file (default: the preset's clips)")
    body: StringProperty(name="Body", default="",
                         description="Only this body kind (default: the preset's bodies)")
    timeout: FloatProperty(name="Timeout (s)", default=0.0, min=0.0,
                           description="Synchronous runs only: stop after this long (0: no limit)")

    _timer = None

    def _start(self, context: bpy.types.Context) -> Any:
        from datagen.blender import addon_actions as actions
        from datagen.dataset.jobs import dataset_config, start_dataset_job

        out = _path(self.directory)
        if not out or out.startswith("//"):
            raise ValueError("choose an output folder (or save the .blend file for a '//' path)")
        prefs = preferences.get(context)
        cfg = dataset_config(self.preset, self.width, self.height, self.samples,
                                [_path(self.clip)] if self.clip else None, [self.body] if self.body else None)
        blender = _path(prefs.blender_binary) or actions.this_blender()
        return start_dataset_job(cfg, out, self.count, self.seed, blender, _path(prefs.data_dir) or None)

    def execute(self, context: bpy.types.Context) -> set[str]:
        """Synchronous: start the job and wait for it (scripts and background mode)."""
        import subprocess

        try:
            job = self._start(context)
        except Exception as exc:
            return _fail(self, exc)
        try:
            status = job.wait(timeout=self.timeout or None)
        except subprocess.TimeoutExpired:
            job.cancel()
            return _fail(self, f"dataset job stopped after {self.timeout:g} s ({job.done()} of {job.num} samples)")
        finally:
            job.cleanup()
        if status != 0:
            return _fail(self, f"dataset Blender exited with status {status}: {job.log_tail()}")
        self.report({"INFO"}, f"PoseSynth: {job.done()} samples in {job.out}")
        return {"FINISHED"}

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        """Interactive: start the job and follow it with a modal timer."""
        if bpy.app.background:
            return self.execute(context)
        state = context.window_manager.posesynth_job
        if state.running:
            return _fail(self, "a dataset job is already running (cancel it first)")
        try:
            from datagen.blender.addon_actions import JOBS

            job = self._start(context)
        except Exception as exc:
            return _fail(self, exc)
        job_id = max(JOBS, default=0) + 1
        JOBS[job_id] = job
        state.job_id, state.running, state.cancel_requested = job_id, True, False
        state.progress, state.status = 0.0, f"0 / {job.num}"
        self._timer = context.window_manager.event_timer_add(JOB_POLL_S, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        from datagen.blender.addon_actions import JOBS

        state = context.window_manager.posesynth_job
        job = JOBS.get(state.job_id)
        if job is None:
            return self._finish(context, {"CANCELLED"})
        if event.type == "ESC" or state.cancel_requested:
            job.cancel()
            self.report({"WARNING"}, f"PoseSynth: dataset cancelled ({job.done()} of {job.num} samples kept)")
            return self._finish(context, {"CANCELLED"})
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        state.progress = 100.0 * job.fraction()
        state.status = f"{job.done()} / {job.num}"
        for area in context.screen.areas if context.screen else ():
            area.tag_redraw()
        status = job.poll()
        if status is None:
            return {"PASS_THROUGH"}
        if status != 0:
            self.report({"ERROR"}, f"PoseSynth: dataset Blender exited with status {status}: {job.log_tail()}")
            return self._finish(context, {"CANCELLED"})
        self.report({"INFO"}, f"PoseSynth: {job.done()} samples in {job.out}")
        return self._finish(context, {"FINISHED"})

    def _finish(self, context: bpy.types.Context, result: set[str]) -> set[str]:
        from datagen.blender.addon_actions import JOBS

        state = context.window_manager.posesynth_job
        job = JOBS.pop(state.job_id, None)
        if job is not None:
            job.cleanup()
        state.running, state.cancel_requested = False, False
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        return result


class CancelDataset(bpy.types.Operator):
    """Stop the running dataset job (finished samples stay; rendering again resumes)"""

    bl_idname = "posesynth.cancel_dataset"
    bl_label = "Cancel"

    def execute(self, context: bpy.types.Context) -> set[str]:
        context.window_manager.posesynth_job.cancel_requested = True
        return {"FINISHED"}


# --------------------------------------------------------------------------- estimates


class EstimateImage(bpy.types.Operator):
    """Run estimator A or B on an image, a video (or the last render) out of process, then import the result"""

    bl_idname = "posesynth.estimate_image"
    bl_label = "Run estimator"

    image: StringProperty(name="Image", subtype="FILE_PATH", default="")
    use_last_render: BoolProperty(name="Use last render", default=False)
    estimator: EnumProperty(name="Estimator", items=ESTIMATOR_ITEMS, default="A")
    python: StringProperty(name="Python", subtype="FILE_PATH", default="",
                           description="Estimator Python (default: the add-on preference)")
    checkpoint: StringProperty(name="Checkpoint", subtype="FILE_PATH", default="",
                               description="Estimator weights (default: the add-on preference of this estimator)")
    filepath: StringProperty(name="Estimate file", subtype="FILE_PATH", default="",
                             description="Where the estimate goes (default: Blender's temporary folder)")
    import_result: BoolProperty(name="Import", default=True)
    onto_body: BoolProperty(name="Onto body", default=False,
                            description="Also pose a new body template like the imported estimate")
    body: EnumProperty(name="Body template", items=BODY_ITEMS, default="mannequin")

    def execute(self, context: bpy.types.Context) -> set[str]:
        settings = context.scene.posesynth
        image = settings.last_render if self.use_last_render else _path(self.image)
        if not image:
            return _fail(self, "no image: choose an image file or render a preview first")
        prefs = preferences.get(context)
        try:
            from datagen.blender import addon_actions as actions
            from datagen.blender.sequence_import import import_file
            from datagen.dataset.estimators import ESTIMATORS, known_camera_of, pipeline_checkout, run_estimator

            name = ESTIMATORS[self.estimator]
            out = _path(self.filepath) or str(actions.default_estimate_path(image, name))
            checkpoint = _path(self.checkpoint) or _path(getattr(prefs, f"checkpoint_{self.estimator.lower()}"))
            run_estimator(_path(self.python) or _path(prefs.estimator_python), name, image, out, prefs.device,
                             known_camera_of(image), checkpoint or None,
                             search_path=pipeline_checkout())
            settings.estimate_path = out
            if self.import_result:
                import_file(out, context.scene, onto_body=self.onto_body, body=self.body,
                            data_dir=_path(prefs.data_dir) or None)
        except Exception as exc:
            return _fail(self, exc)
        self.report({"INFO"}, f"PoseSynth: estimate written to {out}")
        return {"FINISHED"}


class ImportEstimate(bpy.types.Operator, ImportHelper):
    """Import a PoseSynth estimate file as an armature under a camera that matches the image (a sequence
    file: an animated armature, the video as the camera's background clip)"""

    bl_idname = "posesynth.import_estimate"
    bl_label = "Import PoseSynth estimate"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})
    configure_render: BoolProperty(name="Set scene camera and resolution", default=True)
    background_image: BoolProperty(name="Image as camera background", default=True)
    onto_body: BoolProperty(name="Onto body", default=False,
                            description="Also pose a new body template like the estimate (retargeted)")
    body: EnumProperty(name="Body template", items=BODY_ITEMS, default="mannequin",
                       description="The body the estimate is retargeted onto (with Onto body)")

    def execute(self, context: bpy.types.Context) -> set[str]:
        if not self.filepath:
            return _fail(self, "choose an estimate file (.json)")
        try:
            from datagen.blender.sequence_import import import_file

            arm, body, warning = import_file(_path(self.filepath), context.scene,
                                             configure_render=self.configure_render,
                                             background=self.background_image, onto_body=self.onto_body,
                                             body=self.body, data_dir=_path(preferences.get(context).data_dir) or None)
        except Exception as exc:
            return _fail(self, exc)
        context.scene.posesynth.estimate_path = self.filepath
        view_layer = context.view_layer
        if arm.name in view_layer.objects:
            for obj in context.selected_objects:
                obj.select_set(False)
            arm.select_set(True)
            view_layer.objects.active = arm
        if warning:
            self.report({"WARNING"}, f"PoseSynth: {warning}")
        onto = f"; {body.name} posed like it" if body is not None else ""
        self.report({"INFO"}, f"PoseSynth: imported {arm.name} under {arm.parent.name}{onto}")
        return {"FINISHED"}


CLASSES = (RetargetMocap, SetupCamera, RenderPreview, RenderDataset, CancelDataset, EstimateImage, ImportEstimate)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    try:
        from datagen.blender.addon_actions import JOBS
    except Exception:  # datagen not importable: no job can be running
        JOBS = {}
    for job in list(JOBS.values()):
        job.cancel()
    JOBS.clear()
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
