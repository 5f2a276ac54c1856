"""The PoseSynth add-on (addon/): registration, every operator headless, panel drawing, the built zip.

* bpy tests (bpy 5.0.1 in .venv, 4.2 in .venv-bpy42): the add-on is enabled with ``addon_utils``
  as module ``posesynth`` (a symlink to addon/); ``render_dataset`` runs synchronously (the operator's
  ``execute``; the modal timer path needs a window) in a Blender binary process (the bpy wheels
  have none of their own: ``$POSESYNTH_BLENDER`` or ``blender`` on PATH, here Debian's 3.4); the
  sample it renders is imported back through ``posesynth.import_estimate`` (ROUND TRIP).
  The zip of ``addon/build.py`` is validated and installed as an extension by Blender's own
  extension CLI and enabled in a fresh process, where ``datagen`` is the vendored copy.
* blender_binary test: the zip installed the legacy way in the Debian Blender 3.4 binary
  (``preferences.addon_install`` + ``addon_enable``), driven by tests/blender_scripts/addon_check.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from datagen.core.paths import REPO_ROOT, data_dir
from datagen.dataset import estimate_file as ef

ADDON_DIR = REPO_ROOT / "addon"
SCRIPTS = Path(__file__).parent / "blender_scripts"
OPERATORS = ("retarget_mocap", "setup_camera", "render_preview", "render_dataset", "cancel_dataset",
             "estimate_image", "import_estimate")
CLIP = data_dir() / "mocap" / "cmu_bvh_mb" / "02_01.bvh"
PREFERENCES = ("data_dir", "estimator_python", "checkpoint_a", "checkpoint_b", "device", "blender_binary")


def short_clip(path: Path, frames: int = 12) -> Path:
    """The first ``frames`` frames of the CMU clip 02_01 as a BVH file (a quick retarget)."""
    lines = CLIP.read_text().splitlines()
    i = lines.index("MOTION")
    path.write_text("\n".join([*lines[: i + 1], f"Frames: {frames}", lines[i + 2], *lines[i + 3: i + 3 + frames]])
                    + "\n")
    return path


def build_zip(out: Path) -> Path:
    proc = subprocess.run([sys.executable, str(ADDON_DIR / "build.py"), "--out", str(out)], capture_output=True,
                          text=True, check=True)
    return Path(proc.stdout.strip())


# =========================================================================== bpy-free: the build


def test_build_zip_contents(tmp_path: Path) -> None:
    import tomllib
    import zipfile

    zpath = build_zip(tmp_path)
    assert zpath.name == "posesynth-0.1.0.zip"
    names = zipfile.ZipFile(zpath).namelist()
    assert all(n.startswith("posesynth/") for n in names)
    for must in ("posesynth/__init__.py", "posesynth/blender_manifest.toml", "posesynth/operators.py",
                 "posesynth/panels.py", "posesynth/datagen/__init__.py", "posesynth/datagen/__main__.py",
                 "posesynth/datagen/blender/estimate_import.py", "posesynth/datagen/blender/addon_actions.py",
                 "posesynth/datagen/dataset/estimate_file.py",
                 "posesynth/datagen/mocap/bvh.py", "posesynth/datagen/mocap/skeletons/canonical.json",
                 "posesynth/datagen/mocap/skeletons/xr_egopose16.json",
                 "posesynth/datagen/bodies/bone_maps/mannequin.json",
                 "posesynth/datagen/dataset/presets/external_pinhole.toml"):
        assert must in names, must
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", "build.py")) or "/tests/" in n
                or n.endswith((".bvh", ".amc", ".obj", ".glb", ".blend"))]
    # every data file datagen reads at run time travels with it (the fetch manifest is for the CLI only)
    root = REPO_ROOT / "datagen"
    data_files = {f"posesynth/datagen/{p.relative_to(root)}" for p in root.rglob("*")
                  if p.is_file() and p.suffix in (".json", ".toml", ".md") and "core/data" not in p.as_posix()}
    assert data_files and not data_files - set(names), sorted(data_files - set(names))
    manifest = tomllib.loads(zipfile.ZipFile(zpath).read("posesynth/blender_manifest.toml").decode())
    assert (manifest["schema_version"], manifest["id"], manifest["blender_version_min"]) == ("1.0.0", "posesynth",
                                                                                           "4.2.0")
    assert build_zip(tmp_path).read_bytes() == zpath.read_bytes()  # reproducible


def test_bl_info_for_legacy_installs() -> None:
    import ast

    tree = ast.parse((ADDON_DIR / "__init__.py").read_text())
    bl_info = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                   and getattr(n.targets[0], "id", "") == "bl_info")
    assert bl_info["blender"] == (3, 4, 0) and bl_info["name"] == "PoseSynth"


# =========================================================================== bpy: the add-on in this bpy


@pytest.fixture(scope="module")
def bpy_addon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """bpy with ``posesynth`` (= addon/) importable; the add-on disabled again at the end."""
    bpy = pytest.importorskip("bpy")
    import addon_utils

    mods = tmp_path_factory.mktemp("addons")
    (mods / "posesynth").symlink_to(ADDON_DIR, target_is_directory=True)
    sys.path.insert(0, str(mods))
    bpy.ops.wm.read_factory_settings(use_empty=True)  # before enabling: a factory reset disables add-ons
    try:
        yield bpy
    finally:
        addon_utils.disable("posesynth", default_set=True)
        sys.path.remove(str(mods))
        for name in [m for m in sys.modules if m == "posesynth" or m.startswith("posesynth.")]:
            del sys.modules[name]


def _registered(bpy: Any) -> bool:
    return (all(hasattr(bpy.types, f"POSESYNTH_OT_{op}") for op in OPERATORS)
            and hasattr(bpy.types.Scene, "posesynth") and hasattr(bpy.types, "POSESYNTH_PT_mocap"))


@pytest.mark.bpy
def test_register_and_unregister_twice(bpy_addon: Any) -> None:
    import addon_utils

    bpy = bpy_addon
    for _ in range(2):
        mod = addon_utils.enable("posesynth", default_set=True, handle_error=None)
        assert mod is not None and _registered(bpy)
        assert "posesynth" in bpy.context.preferences.addons
        addon_utils.disable("posesynth", default_set=True)
        assert not _registered(bpy) and "posesynth" not in bpy.context.preferences.addons
    for _ in range(2):  # the module's own functions too
        mod.register()
        assert _registered(bpy)
        mod.unregister()
        assert not _registered(bpy)


@pytest.fixture(scope="module")
def session(bpy_addon: Any, tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """The add-on enabled, a short clip retargeted onto a mannequin with ``posesynth.retarget_mocap``."""
    import addon_utils

    bpy = bpy_addon
    addon_utils.enable("posesynth", default_set=True, handle_error=None)
    work = tmp_path_factory.mktemp("addon")
    clip = short_clip(work / "short.bvh")
    assert bpy.ops.posesynth.retarget_mocap(filepath=str(clip), body="mannequin") == {"FINISHED"}
    return SimpleNamespace(bpy=bpy, work=work, clip=clip, body=bpy.context.scene.posesynth.body_object)


@pytest.mark.bpy
def test_retarget_mocap(session: SimpleNamespace) -> None:
    bpy, arm = session.bpy, session.body
    scene = bpy.context.scene
    assert arm is not None and arm.type == "ARMATURE" and arm["posesynth_body"] == "mannequin"
    assert (scene.frame_start, scene.frame_end) == (1, 12)
    assert arm.animation_data is not None and arm.animation_data.action is not None
    with pytest.raises(RuntimeError, match=r"PoseSynth: motion file .* not found"):
        bpy.ops.posesynth.retarget_mocap(filepath=str(session.work / "none.bvh"), body="mannequin")
    with pytest.raises(RuntimeError, match="choose a mocap file"):
        bpy.ops.posesynth.retarget_mocap(filepath="", body="mannequin")


@pytest.mark.bpy
def test_setup_camera_external_and_egocentric(session: SimpleNamespace) -> None:
    from datagen.blender.addon_actions import body_joints
    from datagen.core.cameras import from_dict
    from datagen.core.geometry import world_to_camera_from_blender

    bpy = session.bpy
    scene = bpy.context.scene
    assert bpy.ops.posesynth.setup_camera(model="PINHOLE", width=64, height=64) == {"FINISHED"}
    cam = scene.camera
    model = from_dict(json.loads(cam["posesynth_camera"]))
    assert (model.model, model.width, model.height) == ("pinhole", 64, 64)
    assert (scene.render.resolution_x, scene.render.resolution_y, cam.data.type) == (64, 64, "PERSP")
    names, J = body_joints(session.body)
    T = world_to_camera_from_blender(np.array(cam.matrix_world))
    uv = model.project((J @ T[:3, :3].T + T[:3, 3])[[names.index("pelvis")]])[0]
    np.testing.assert_allclose(uv, [31.5, 31.5], atol=0.5)  # looks at the pelvis
    # randomised egocentric fisheye: drawn like the presets, written back to the panel, on the head bone
    assert bpy.ops.posesynth.setup_camera(model="FISHEYE", width=64, height=64, egocentric=True, randomise=True,
                                          seed=5) == {"FINISHED"}
    cam = scene.camera
    model = from_dict(json.loads(cam["posesynth_camera"]))
    assert model.model == "kannala_brandt" and cam.data.type == "PANO"
    assert scene.posesynth.focal_px == pytest.approx(model.fx) and scene.posesynth.k1 == pytest.approx(model.k[0])
    assert cam.parent == session.body and cam.parent_type == "BONE" and cam.parent_bone
    with pytest.raises(RuntimeError, match="non-monotonic"):
        bpy.ops.posesynth.setup_camera(model="FISHEYE", width=64, height=64, k1=-0.5, k2=0.0)


@pytest.mark.bpy
def test_render_preview(session: SimpleNamespace) -> None:
    import cv2

    from datagen.dataset.estimators import camera_file_of

    bpy = session.bpy
    scene = bpy.context.scene
    for model in ("PINHOLE", "FISHEYE"):
        bpy.ops.posesynth.setup_camera(model=model, width=64, height=64)
        path = session.work / f"preview_{model}.png"
        assert bpy.ops.posesynth.render_preview(samples=4, filepath=str(path)) == {"FINISHED"}
        img = cv2.imread(str(path))
        assert img.shape == (64, 64, 3)
        assert img.std() > 5  # the body is in view (not a flat image)
        assert scene.posesynth.last_render == str(path)
        cam = json.loads(camera_file_of(path).read_text())
        assert cam["model"] == ("pinhole" if model == "PINHOLE" else "equidistant") and "world_to_camera" in cam
        assert (scene.render.resolution_x, scene.render.resolution_y) == (64, 64)  # display settings restored


@pytest.mark.bpy
def test_estimate_image_without_estimator_is_a_clear_error(session: SimpleNamespace) -> None:
    from tests.test_estimate_import import bare_python

    bpy = session.bpy
    bpy.ops.posesynth.setup_camera(model="PINHOLE", width=64, height=64)
    bpy.ops.posesynth.render_preview(samples=1, filepath=str(session.work / "for_estimate.png"))
    bare = str(bare_python(session.work / "bare_venv"))  # an environment without the estimators' packages
    for estimator in ("A", "B"):
        with pytest.raises(RuntimeError, match="no estimator is installed"):
            bpy.ops.posesynth.estimate_image(use_last_render=True, estimator=estimator, python=bare)
    with pytest.raises(RuntimeError, match="no estimator Python set"):
        bpy.ops.posesynth.estimate_image(use_last_render=True, estimator="B")
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.posesynth.estimate_image(image=str(session.work / "none.png"), python=sys.executable)


@pytest.mark.bpy
def test_estimate_image_runs_the_estimator_and_imports(session: SimpleNamespace) -> None:
    """The whole Estimate flow with a stand-in estimator environment (tests.test_estimate_import.fake_estimator):
    the last render and its camera go in, the estimate of the body comes back under that camera."""
    from datagen.blender.addon_actions import body_joints
    from datagen.blender.estimate_import import armature_joints
    from datagen.core.geometry import transform_points
    from datagen.dataset.estimators import known_camera_of
    from tests.test_estimate_import import fake_estimator

    bpy = session.bpy
    scene = bpy.context.scene
    bpy.ops.posesynth.setup_camera(model="PINHOLE", width=64, height=64)
    bpy.ops.posesynth.render_preview(samples=1, filepath=str(session.work / "to_estimate.png"))
    camera = known_camera_of(scene.posesynth.last_render)
    rendered_from = np.array(scene.camera.matrix_world)
    names, J = body_joints(session.body)
    est = {"estimator": "x", "image": None, "joint_names": names, "joints_2d": None, "scores": None,
           "joints_3d_cam": transform_points(np.asarray(camera["world_to_camera"]), J).tolist(), "camera": {}}
    python = fake_estimator(session.work, est)
    out = session.work / "estimate.json"
    assert bpy.ops.posesynth.estimate_image(use_last_render=True, estimator="B", python=str(python),
                                            checkpoint="/w.pt", filepath=str(out)) == {"FINISHED"}
    assert scene.posesynth.estimate_path == str(out)
    args = json.loads((session.work / "args.json").read_text())
    assert args[args.index("--estimator") + 1] == "fisheye" and args[args.index("--checkpoint") + 1] == "/w.pt"
    assert args[args.index("--image") + 1] == scene.posesynth.last_render
    arm = next(o for o in scene.objects if o.get("posesynth_estimator") == "fisheye")
    _, world = armature_joints(arm)
    assert float(np.abs(world - J).max()) < 1e-3  # the body, seen through the estimate's (known) camera
    assert scene.camera == arm.parent
    np.testing.assert_allclose(np.array(arm.parent.matrix_world), rendered_from, atol=1e-6)


@pytest.mark.bpy
def test_render_dataset_and_import_round_trip(session: SimpleNamespace) -> None:
    """A real 64x64 sample of the generator, rendered by the operator, imported back (1 mm, 1e-6)."""
    from datagen.core.blender_process import BlenderNotFoundError, find_blender
    from datagen.core.geometry import blender_camera_matrix_world

    try:
        find_blender()
    except BlenderNotFoundError as exc:
        pytest.skip(str(exc))
    bpy = session.bpy
    out = session.work / "dataset"
    assert bpy.ops.posesynth.render_dataset(preset="external_pinhole", count=1, directory=str(out), width=64,
                                            height=64, samples=1, clip=str(session.clip), body="mannequin",
                                            timeout=240) == {"FINISHED"}
    label = json.loads((out / "labels" / "00000000.json").read_text())
    assert (label["width"], label["body"]["kind"]) == (64, "mannequin")
    est_path = ef.write_estimate(session.work / "gt.json", ef.estimate_from_label(label, out))
    assert bpy.ops.posesynth.import_estimate(filepath=str(est_path)) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    assert arm.type == "ARMATURE" and arm["posesynth_estimator"] == "ground_truth"
    mw = np.array(arm.matrix_world)
    tails = np.array([mw[:3, :3] @ np.array(arm.data.bones[n].tail_local) + mw[:3, 3] for n in label["joint_names"]])
    err = float(np.abs(tails - np.asarray(label["joints_3d_world"])).max())
    cam_err = float(np.abs(np.array(arm.parent.matrix_world)
                           - blender_camera_matrix_world(np.asarray(label["camera"]["world_to_camera"]))).max())
    print(f"rendered-sample round trip: joints {err * 1e3:.4f} mm, camera {cam_err:.2e}")
    assert err < 1e-3 and cam_err < 1e-6
    assert arm["posesynth_image_loaded"]
    assert tuple(arm.parent.data.background_images[0].image.size) == (64, 64)
    with pytest.raises(RuntimeError, match="choose an output folder"):
        bpy.ops.posesynth.render_dataset(directory="", count=1)


@pytest.mark.bpy
def test_import_estimate_onto_body(session: SimpleNamespace) -> None:
    """``onto_body``: the imported estimate also poses a new body template (datagen.blender.estimate_retarget):
    its pelvis on the estimate's, its limb bones along the estimate's segments."""
    from datagen.blender.estimate_retarget import SOURCE_PROP, joint_errors, segment_angles

    bpy = session.bpy
    work = session.work / "onto"
    work.mkdir(exist_ok=True)
    est_path = _fixture_estimates(work)[0]
    before = set(bpy.context.scene.objects)
    assert bpy.ops.posesynth.import_estimate(filepath=str(est_path), onto_body=True, body="mannequin") == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    bodies = [o for o in set(bpy.context.scene.objects) - before if o.get(SOURCE_PROP) == arm.name]
    assert len(bodies) == 1 and bodies[0].get("posesynth_body") == "mannequin"
    assert joint_errors(arm, bodies[0])["pelvis"] < 1e-4
    angles = segment_angles(arm, bodies[0])
    limbs = [k for k in angles if k.split("->")[1] in ("l_elbow", "l_wrist", "r_knee", "r_ankle")]
    assert len(limbs) == 4 and max(angles[k] for k in limbs) < 0.5, angles


@pytest.mark.bpy
def test_dataset_job_progress_and_cancel(session: SimpleNamespace) -> None:
    """What the modal operator drives: a job reports progress and stops on cancel (samples kept)."""
    import time

    from datagen.core.blender_process import BlenderNotFoundError, find_blender
    from datagen.dataset.jobs import dataset_config, start_dataset_job

    try:
        find_blender()
    except BlenderNotFoundError as exc:
        pytest.skip(str(exc))
    cfg = dataset_config("external_pinhole", 64, 64, 1, [str(session.clip)], ["mannequin"])
    job = start_dataset_job(cfg, session.work / "cancelled", 50)
    time.sleep(0.5)
    assert job.poll() is None and 0.0 <= job.fraction() < 1.0
    job.cancel()
    assert job.cancelled and job.poll() is not None
    assert job.done() < 50
    job.cleanup()
    assert not job.config.exists()
    # in background mode the interactive path (invoke) runs synchronously, with the same checks
    with pytest.raises(RuntimeError, match="choose an output folder"):
        session.bpy.ops.posesynth.render_dataset("INVOKE_DEFAULT", directory="", count=1)


@pytest.mark.bpy
def test_import_estimate_errors_name_the_field(session: SimpleNamespace) -> None:
    bpy = session.bpy
    bad = session.work / "bad.json"
    bad.write_text(json.dumps({"estimator": "x", "image": None, "joint_names": ["pelvis"], "joints_2d": None,
                               "joints_3d_cam": [[0, 0]], "camera": {}, "scores": None}))
    with pytest.raises(RuntimeError, match=r"bad\.json: field 'joints_3d_cam'"):
        bpy.ops.posesynth.import_estimate(filepath=str(bad))


# --------------------------------------------------------------------------- panels


class FakeLayout:
    """Records what a draw function lays out; sub-layouts share the record; operators return a namespace."""

    def __init__(self, calls: list[tuple[Any, ...]], progress: bool = True) -> None:
        self.calls, self._progress = calls, progress

    def __getattr__(self, name: str) -> Any:
        if name in ("row", "column", "box", "split", "column_flow", "grid_flow"):
            return lambda *a, **k: FakeLayout(self.calls, self._progress)
        if name == "progress" and not self._progress:
            raise AttributeError(name)
        if name == "operator":
            def operator(idname: str, **kwargs: Any) -> SimpleNamespace:
                props = SimpleNamespace()
                self.calls.append(("operator", idname, props))
                return props
            return operator

        def record(*args: Any, **kwargs: Any) -> None:
            self.calls.append((name, args, kwargs))
        return record


def _draw(draw: Any, context: Any, owner: Any = None, progress: bool = True) -> list[tuple[Any, ...]]:
    calls: list[tuple[Any, ...]] = []
    draw(SimpleNamespace(layout=FakeLayout(calls, progress)) if owner is None else owner(calls), context)
    return calls


def _check_calls(bpy: Any, calls: list[tuple[Any, ...]]) -> tuple[list[str], list[str]]:
    """Every drawn property exists on its owner; every operator property set exists on the operator."""
    props, ops = [], []
    for call in calls:
        if call[0] == "prop":
            owner, name = call[1][:2]
            assert name in owner.bl_rna.properties, name
            props.append(name)
        elif call[0] == "operator":
            _, idname, values = call
            cat, op = idname.split(".")
            rna = getattr(getattr(bpy.ops, cat), op).get_rna_type()
            for key in vars(values):
                assert key in rna.properties, f"{idname}.{key}"
            ops.append(idname)
    return props, ops


@pytest.mark.bpy
def test_panels_draw(session: SimpleNamespace) -> None:
    bpy = session.bpy
    panels = sys.modules["posesynth"].panels
    context, s = bpy.context, bpy.context.scene.posesynth
    _, ops = _check_calls(bpy, _draw(panels.MocapPanel.draw, context))
    assert ops == ["posesynth.retarget_mocap"]
    for model in ("PINHOLE", "FISHEYE"):
        s.camera_model = model
        props, ops = _check_calls(bpy, _draw(panels.CameraPanel.draw, context))
        assert ("k1" in props) == (model == "FISHEYE")
        assert ops == ["posesynth.setup_camera", "posesynth.setup_camera", "posesynth.render_preview"]
    state = context.window_manager.posesynth_job
    _, ops = _check_calls(bpy, _draw(panels.DatasetPanel.draw, context))
    assert ops == ["posesynth.render_dataset"]
    state.running, state.progress, state.status = True, 50.0, "1 / 2"
    try:
        for progress in (True, False):  # UILayout.progress (4.0+) or a label
            calls = _draw(panels.DatasetPanel.draw, context, progress=progress)
            _, ops = _check_calls(bpy, calls)
            assert ops == ["posesynth.cancel_dataset"]
            assert any(c[0] == ("progress" if progress else "label") for c in calls)
    finally:
        state.running, state.progress, state.status = False, 0.0, ""
    for last, onto in ((True, False), (False, True)):
        s.use_last_render, s.estimate_onto_body = last, onto
        calls = _draw(panels.EstimatePanel.draw, context)
        props, ops = _check_calls(bpy, calls)
        assert ("image_path" in props) == (not last)
        assert "estimate_onto_body" in props and ("estimate_body" in props) == onto
        assert ops == ["posesynth.estimate_image", "posesynth.import_estimate"]
        assert all(vars(c[2])["onto_body"] == onto for c in calls if c[0] == "operator")
    s.estimate_onto_body = False
    _, ops = _check_calls(bpy, _draw(panels.menu_import, context))
    assert ops == ["posesynth.import_estimate"]
    prefs = context.preferences.addons["posesynth"].preferences
    props, _ = _check_calls(bpy, _draw(type(prefs).draw, context,
                                       owner=lambda calls: SimpleNamespace(layout=FakeLayout(calls), **{
                                           k: getattr(prefs, k) for k in PREFERENCES}, bl_rna=prefs.bl_rna)))
    assert props == list(PREFERENCES)
    assert all(p.bl_category == "PoseSynth" and p.bl_region_type == "UI" and p.bl_space_type == "VIEW_3D"
               for p in (panels.MocapPanel, panels.CameraPanel, panels.DatasetPanel, panels.EstimatePanel))


# --------------------------------------------------------------------------- the zip as an extension


def _blender_ext_cli(bpy: Any) -> Path:
    import addon_utils

    core = next(Path(p) for p in addon_utils.paths() if Path(p).name == "addons_core")
    return core / "bl_pkg" / "cli" / "blender_ext.py"


def _venv_only_env(tmp: Path) -> dict[str, str]:
    """This environment without the checkout on PYTHONPATH, with scratch Blender user folders."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys([sysconfig.get_paths()["purelib"],
                                                       sysconfig.get_paths()["platlib"]]))
    for var in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_DATAFILES", "BLENDER_USER_EXTENSIONS"):
        env[var] = str(tmp / var.lower())
    return env


def _fixture_estimates(tmp: Path) -> list[Path]:
    from tests.fixtures_dataset import make_synthetic_dataset

    ds = make_synthetic_dataset(tmp / "ds", n=2, width=64, height=48)
    return [ef.write_estimate(tmp / f"est_{p.stem}.json", ef.estimate_from_label(json.loads(p.read_text()), ds))
            for p in sorted((ds / "labels").glob("*.json"))]


def _assert_addon_check(result: dict[str, Any], install_dir: Path) -> None:
    failed = {k: v["error"] + "\n" + v["traceback"] for k, v in result["checks"].items() if not v["ok"]}
    assert not failed, failed
    c = result["checks"]
    assert Path(result["datagen_file"]).is_relative_to(install_dir)  # the vendored copy, not the checkout
    assert c["register_twice"]["states"] == [False, True, False, True]
    assert c["retarget_mocap"]["frames"] == [1, 12]
    assert c["preview_pinhole"]["png"] and c["preview_pinhole"]["size"] == [64, 64]
    assert c["preview_pinhole"]["std"] > 0.02
    assert c["preview_fisheye_egocentric"]["camera"] == "kannala_brandt"
    assert c["preview_fisheye_egocentric"]["parent_bone"]
    assert "no estimator is installed" in c["estimate_image_error"]["error"]
    imports = c["import_estimate"]["imports"]
    assert {i["model"] for i in imports} == {"pinhole", "kannala_brandt"}
    for i in imports:
        assert i["joint_err_m"] < 1e-3 and i["camera_err"] < 1e-6 and i["background"], i
    assert result["unregistered"]


@pytest.mark.bpy
def test_zip_validates_and_installs_as_an_extension(bpy_addon: Any, tmp_path: Path) -> None:
    """Blender's extension CLI validates and installs the zip; a fresh bpy process enables and drives it."""
    zpath = build_zip(tmp_path / "dist")
    cli = _blender_ext_cli(bpy_addon)
    proc = subprocess.run([sys.executable, str(cli), "validate", str(zpath)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    ext = tmp_path / "extensions"
    ext.mkdir()
    version = ".".join(map(str, bpy_addon.app.version))
    proc = subprocess.run([sys.executable, str(cli), "install-files", "--local-dir", str(ext), "--blender-version",
                           version, "--python-version", ".".join(map(str, sys.version_info[:3])), str(zpath)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = tmp_path / "result.json"
    args = ["--install", "extension", "--ext-dir", str(ext), "--out", str(out), "--work", str(tmp_path / "work"),
            "--clip", str(short_clip(tmp_path / "short.bvh")), "--estimator-python", sys.executable,
            "--estimate", *map(str, _fixture_estimates(tmp_path))]
    proc = subprocess.run([sys.executable, str(SCRIPTS / "addon_check.py"), *args], capture_output=True, text=True,
                          env=_venv_only_env(tmp_path), cwd=str(tmp_path), timeout=300)
    assert proc.returncode == 0 and out.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    _assert_addon_check(json.loads(out.read_text()), ext / "posesynth")


# =========================================================================== the Blender 3.4 binary


@pytest.mark.blender_binary
def test_legacy_install_on_blender_34(tmp_path: Path) -> None:
    """The zip installed with preferences.addon_install on the Debian 3.4 binary: register, operators,
    import round trip and a 1-sample dataset rendered from inside the add-on (vendored datagen)."""
    from datagen.core.blender_process import blender_command

    zpath = build_zip(tmp_path / "dist")
    out = tmp_path / "result.json"
    args = ["--zip", str(zpath), "--install", "legacy", "--out", str(out), "--work", str(tmp_path / "work"),
            "--clip", str(short_clip(tmp_path / "short.bvh")), "--estimator-python", sys.executable,
            "--dataset", str(tmp_path / "dataset"), "--estimate", *map(str, _fixture_estimates(tmp_path))]
    env = _venv_only_env(tmp_path)
    proc = subprocess.run(blender_command(SCRIPTS / "addon_check.py", args), capture_output=True, text=True,
                          env=env, cwd=str(tmp_path), timeout=400)
    assert proc.returncode == 0 and out.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "traceback"} for k, v in result["checks"].items()}))
    assert result["blender"][:2] == [3, 4]
    scripts = Path(env["BLENDER_USER_SCRIPTS"])
    assert Path(result["addon_file"]) == scripts / "addons" / "posesynth" / "__init__.py"
    _assert_addon_check(result, scripts / "addons" / "posesynth")
    assert result["checks"]["render_dataset"]["labels"] == ["00000000.json"]
