"""The panel's settings (``Scene.posesynth``) and the dataset job state (``WindowManager.posesynth_job``).

Units: focal lengths in pixels, angles in degrees (UI boundary), lengths in metres.
"""

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

BODY_ITEMS = [
    ("mannequin", "Mannequin", "The procedural mannequin (needs no asset files)"),
    ("makehuman", "MakeHuman", "The CC0 MakeHuman base mesh (data directory)"),
    ("quaternius", "Quaternius", "The CC0 Quaternius character (data directory; no neck or toe joints)"),
]
CAMERA_MODEL_ITEMS = [
    ("PINHOLE", "Pinhole", "Pinhole camera (no distortion)"),
    ("FISHEYE", "Fisheye", "Kannala-Brandt fisheye (paper B: f, k1, k2)"),
]
PRESET_ITEMS = [
    ("external_pinhole", "Pinhole", "Third-person pinhole views (datagen/dataset/presets)"),
    ("external_fisheye", "Fisheye", "Third-person Kannala-Brandt fisheye views"),
    ("egocentric_fisheye", "Egocentric", "Head-mounted fisheye looking down at the wearer"),
    ("external_pinhole_room", "Room", "Third-person pinhole views in a furnished room"),
]
ESTIMATOR_ITEMS = [
    ("A", "A: self-occlusion", "Paper A, monocular 3D pose with self-occlusion reasoning (pinhole images)"),
    ("B", "B: fisheye", "Paper B, fisheye 3D pose with camera auto-calibration"),
]


class PoseSynthSettings(bpy.types.PropertyGroup):
    """Everything the PoseSynth sidebar panel edits (one per scene)."""

    # Mocap
    mocap_path: StringProperty(name="Mocap file", description="BVH or ASF/AMC motion file",
                               subtype="FILE_PATH", default="")
    body: EnumProperty(name="Body", description="Body template the motion is retargeted onto",
                       items=BODY_ITEMS, default="mannequin")
    # no poll= here: a Python poll function on a pointer property makes the bpy 4.2 wheel crash at exit
    body_object: PointerProperty(name="Body object", type=bpy.types.Object,
                                 description="The body the camera is set up for (the last retargeted one)")
    # Camera
    camera_model: EnumProperty(name="Model", items=CAMERA_MODEL_ITEMS, default="PINHOLE")
    focal_px: FloatProperty(name="Focal (px)", description="Focal length in pixels (0: automatic)",
                            default=0.0, min=0.0, soft_max=4000.0)
    fov_deg: FloatProperty(name="Field of view", description="Fisheye field of view (degrees)",
                           default=190.0, min=10.0, max=220.0)
    k1: FloatProperty(name="k1", description="Kannala-Brandt k1", default=0.0, soft_min=-0.2,
                      soft_max=0.2, precision=4)
    k2: FloatProperty(name="k2", description="Kannala-Brandt k2", default=0.0, soft_min=-0.05,
                      soft_max=0.05, precision=4)
    egocentric: BoolProperty(name="Egocentric", description="Head-mounted camera looking down at the body",
                             default=False)
    camera_seed: IntProperty(name="Seed", description="Seed of the next random camera", default=0,
                             min=0)
    width: IntProperty(name="Width", description="Image width (pixels)", default=256, min=8,
                       max=8192)
    height: IntProperty(name="Height", description="Image height (pixels)", default=256, min=8,
                        max=8192)
    preview_samples: IntProperty(name="Samples", description="Cycles samples of the preview",
                                 default=16, min=1, max=4096)
    last_render: StringProperty(name="Last render", subtype="FILE_PATH", default="")
    # Dataset
    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default="external_pinhole")
    count: IntProperty(name="Count", description="Number of samples", default=10, min=1)
    dataset_seed: IntProperty(name="Seed", description="Global seed of the dataset", default=0,
                              min=0)
    output_dir: StringProperty(name="Output", description="Dataset folder", subtype="DIR_PATH",
                               default="//posesynth_dataset/")
    dataset_width: IntProperty(name="Width", default=256, min=8, max=8192)
    dataset_height: IntProperty(name="Height", default=256, min=8, max=8192)
    dataset_samples: IntProperty(name="Samples", description="Cycles samples per pixel", default=16,
                                 min=1, max=4096)
    use_mocap: BoolProperty(name="Use this clip and body",
                            description="Render only the Mocap section's clip and body instead of the preset's",
                            default=False)
    # Estimate
    image_path: StringProperty(name="Image", description="An image, a folder of images or a video "
                                "(one estimate file per image; one sequence file for a video)",
                                subtype="FILE_PATH", default="")
    use_last_render: BoolProperty(name="Use last render", default=True,
                                  description="Estimate the last preview render instead of an image file")
    estimator: EnumProperty(name="Estimator", items=ESTIMATOR_ITEMS, default="A")
    estimate_path: StringProperty(name="Estimate file", subtype="FILE_PATH", default="")
    estimate_onto_body: BoolProperty(name="Onto body", default=False,
                                     description="Also pose a new body template like the imported estimate "
                                                 "(retargeted: bones along the estimate's segments)")
    estimate_body: EnumProperty(name="Body template", items=BODY_ITEMS, default="mannequin",
                                description="The body an imported estimate is retargeted onto")


class PoseSynthJob(bpy.types.PropertyGroup):
    """State of the running dataset job, shown by the Dataset panel."""

    running: BoolProperty(default=False)
    job_id: IntProperty(default=0)
    progress: FloatProperty(name="Progress", subtype="PERCENTAGE", min=0.0, max=100.0, default=0.0)
    status: StringProperty(default="")
    cancel_requested: BoolProperty(default=False)


CLASSES = (PoseSynthSettings, PoseSynthJob)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.posesynth = PointerProperty(type=PoseSynthSettings)
    bpy.types.WindowManager.posesynth_job = PointerProperty(type=PoseSynthJob)


def unregister() -> None:
    del bpy.types.WindowManager.posesynth_job
    del bpy.types.Scene.posesynth
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
