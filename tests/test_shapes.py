"""MakeHuman macro shapes (datagen.bodies.mh_shape): weighting, the MPFB default-human oracle, physical
monotonicity, errors, config and sampling (bpy-free); the shaped body in Blender, per sample, in a
tiny dataset that passes the independent checker, and retargeting onto extreme shapes (bpy)."""

from __future__ import annotations

import gzip
import json
import time
from pathlib import Path

import numpy as np
import pytest

from datagen.bodies import makehuman as ba
from datagen.bodies import mh_shape as shp
from datagen.bodies.assets import BodyAssetError
from datagen.bodies.mh_shape import MacroShape, ShapeError
from datagen.core.paths import data_dir
from tests.generate_checks import labels, run_checker, small_config
from tests.retarget_checks import SHORT_CLIPS

HAVE_TARGETS = (data_dir() / shp.MACRO_DIR / "macro.json").is_file() and all(
    (data_dir() / p).is_file() for p in ba.MAKEHUMAN_FILES.values())
needs_targets = pytest.mark.skipif(not HAVE_TARGETS, reason=f"MakeHuman targets not in {data_dir()}")

#: Extreme adult shapes for the retarget thresholds.
EXTREMES = {
    "old_heavy_short_female": MacroShape(gender=0.0, age=MacroShape.age_value(70), muscle=0.2, weight=1.0,
                                         height=0.0, proportions=0.2),
    "young_muscular_tall_male": MacroShape(gender=1.0, age=MacroShape.age_value(18), muscle=1.0, weight=0.6,
                                           height=1.0, proportions=1.0),
    "thin_uncommon_asian": MacroShape(gender=0.4, age=0.5, muscle=0.0, weight=0.0, height=0.3, proportions=0.0,
                                      african=0.0, asian=1.0, caucasian=0.0),
}


def _widths(body: ba.MakeHumanBody) -> tuple[float, float]:
    """(shoulder width, hip width) in metres: between the upper-arm heads and the thigh heads."""
    def dist(a: str, b: str) -> float:
        return float(np.linalg.norm(body.bone(a).head - body.bone(b).head))

    return dist("LeftArm", "RightArm"), dist("LeftUpLeg", "RightUpLeg")


# =========================================================================== weighting (no data)


def test_age_scale_is_makehumans() -> None:
    assert MacroShape.age_value(1) == 0.0 and MacroShape.age_value(25) == 0.5 and MacroShape.age_value(90) == 1.0
    assert MacroShape.age_value(10) == pytest.approx(0.1875)
    for years in (1.0, 7.5, 18.0, 25.0, 44.0, 70.0, 90.0):
        assert MacroShape(age=MacroShape.age_value(years)).age_years == pytest.approx(years)


@pytest.mark.parametrize("v", [0.0, 0.1, 0.1875, 0.3, 0.5, 0.51, 0.77, 1.0])
def test_family_weights_sum_to_one(v: float) -> None:
    rng = np.random.default_rng(int(v * 1000))
    shape = MacroShape(gender=float(rng.uniform()), age=v, muscle=1 - v, weight=float(rng.uniform()), height=v,
                       proportions=1 - v, african=float(rng.uniform()), asian=0.2, caucasian=0.1)
    w = shp.macro_target_weights(shape)
    assert all(x > 0 for x in w.values())
    universal = sum(x for k, x in w.items() if k.startswith("universal-"))
    ethnic = sum(x for k, x in w.items() if k.split("-")[0] in shp.ETHNIC)
    assert universal == pytest.approx(1.0, abs=1e-12) and ethnic == pytest.approx(1.0, abs=1e-12)
    poles = shp.pole_weights(shape)
    for macro in ("gender", "age", "muscle", "weight"):
        assert sum(poles[macro].values()) == pytest.approx(1.0, abs=1e-12), macro
    height = sum(x for k, x in w.items() if k.startswith("height/"))
    assert height == pytest.approx(abs(2 * v - 1), abs=1e-12)


def test_default_shape_weights() -> None:
    """MPFB's default human: 1/6 of each ethnic-gender young target and half of each average universal one."""
    w = shp.macro_target_weights(MacroShape())
    assert len(w) == 8
    assert w["universal-male-young-averagemuscle-averageweight.target.gz"] == pytest.approx(0.5)
    assert w["caucasian-female-young.target.gz"] == pytest.approx(1 / 6)
    assert not any(k.startswith(("height/", "proportions/")) for k in w)


def test_shape_errors_name_the_field() -> None:
    with pytest.raises(ShapeError, match=r"shape\.age = 1\.2 must lie within \[0, 1\]"):
        MacroShape(age=1.2)
    with pytest.raises(ShapeError, match=r"shape\.weight must be a finite number"):
        MacroShape(weight=float("nan"))
    with pytest.raises(ShapeError, match=r"shape\.gender must be a finite number"):
        MacroShape(gender=True)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"shape\.asian = -0\.1 must be >= 0"):
        MacroShape(asian=-0.1)
    with pytest.raises(ShapeError, match=r"unknown shape fields \['size'\]"):
        MacroShape.from_dict({"size": 1.0})
    with pytest.raises(ShapeError, match=r"age 95 years must lie within \[1, 90\]"):
        MacroShape.age_value(95)
    s = MacroShape(african=2.0, asian=1.0, caucasian=1.0)
    assert (s.african, s.asian, s.caucasian) == (0.5, 0.25, 0.25)
    z = MacroShape(african=0.0, asian=0.0, caucasian=0.0)
    assert z.african == z.asian == z.caucasian == pytest.approx(1 / 3)
    assert MacroShape.from_dict(s.to_dict()) == s


def test_malformed_target_names_the_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.target.gz"
    bad.write_bytes(gzip.compress(b"# comment\n0 0.1 0.2 0.3\n1 0.1 x 0.3\n"))
    with pytest.raises(BodyAssetError, match=r"bad\.target\.gz, line 3: expected 'vertex_index dx dy dz'"):
        shp.read_target(bad)
    short = tmp_path / "short.target"
    short.write_text("0 0.1 0.2 0.3\n\n5 0.1 0.2\n")
    with pytest.raises(BodyAssetError, match=r"short\.target, line 3"):
        shp.read_target(short)
    far = tmp_path / "far.target"
    far.write_text("0 0 0 0\n19158 0.1 0.2 0.3\n")
    with pytest.raises(BodyAssetError, match=r"far\.target, line 2: vertex 19158 is outside"):
        shp.read_target(far)
    broken = tmp_path / "broken.target.gz"
    broken.write_bytes(b"not gzip")
    with pytest.raises(BodyAssetError, match=r"broken\.target\.gz: cannot read"):
        shp.read_target(broken)
    good = tmp_path / "good.target"
    good.write_text("# c\n3 0.5 -1 .25\n")
    idx, off = shp.read_target(good)
    assert idx.tolist() == [3] and off.tolist() == [[0.5, -1.0, 0.25]] and not off.flags.writeable


# =========================================================================== with the targets


@needs_targets
def test_every_weighted_target_exists() -> None:
    """Across the poles of every macro, each target name the weighting produces is a file of the family."""
    import itertools

    folder = data_dir() / shp.MACRO_DIR
    names: set[str] = set()
    for g, a, m, w, h, p in itertools.product([0, 1], [0, 0.1875, 0.5, 1], [0, 0.5, 1], [0, 0.5, 1], [0, 1], [0, 1]):
        names |= set(shp.macro_target_weights(MacroShape(gender=g, age=a, muscle=m, weight=w, height=h,
                                                         proportions=p)))
    missing = sorted(n for n in names if not (folder / n).is_file())
    assert not missing, missing[:5]
    # 3 x 2 x 4 ethnic, 2 x 4 x 3 x 3 universal, x 2 height, 2 x 3 x 3 x 3 x 2 proportions (no baby ones)
    assert len(names) == 24 + 72 + 144 + 108


@needs_targets
def test_default_shape_reproduces_mpfb_default_positions() -> None:
    """The oracle: MPFB's rig default_position values were recorded on its default macro human; the base
    mesh misses them by 3.6 cm on average, the default MacroShape applied hits them (0.04 mm mean, 1.3 mm max)."""
    base = ba.cube_centroids_vs_default_positions()
    shaped = ba.cube_centroids_vs_default_positions(shape=MacroShape())
    err_base = np.linalg.norm(base["computed"] - base["default"], axis=1)
    err = np.linalg.norm(shaped["computed"] - shaped["default"], axis=1)
    assert len(err) == 62 and err_base.mean() > 0.03
    assert err.mean() < 0.0005 and err.max() < 0.003, (err.mean(), err.max())


@needs_targets
def test_shaped_vertices_cover_the_whole_base_mesh() -> None:
    base = shp.shaped_vertices(None)
    v = shp.shaped_vertices(MacroShape())
    assert base.shape == v.shape == (shp.NUM_BASE_VERTICES, 3) and v.dtype == np.float64
    assert np.array_equal(base, ba.read_obj(data_dir() / shp.BASE_MESH).vertices)
    groups = ba.read_vertex_groups(data_dir() / ba.MAKEHUMAN_FILES["vertex_groups"])
    moved = np.linalg.norm(v - base, axis=1) > 1e-4  # decimetres
    assert moved[groups["body"]].mean() > 0.5 and moved[groups["JointCubes"]].mean() > 0.5
    assert moved[groups["HelperGeometry"]].mean() > 0.5
    v[0] += 1.0  # a copy: the cached base is untouched
    assert np.array_equal(shp.shaped_vertices(None), base)


@needs_targets
def test_load_makehuman_without_a_shape_is_the_base_mesh() -> None:
    plain, again = ba.load_makehuman(), ba.load_makehuman(shape=None)
    assert plain.shape is None and np.array_equal(plain.vertices, again.vertices)
    obj = ba.read_obj(data_dir() / ba.MAKEHUMAN_FILES["mesh"])
    world = obj.vertices[plain.source_index] @ ba.OBJ_TO_BLENDER.T + plain.translation
    assert np.array_equal(plain.vertices, world)  # bit-identical to the base mesh
    shaped = ba.load_makehuman(shape=EXTREMES["old_heavy_short_female"])
    assert shaped.shape == EXTREMES["old_heavy_short_female"].to_dict()
    assert np.array_equal(shaped.face_vertices, plain.face_vertices)
    assert all(np.array_equal(shaped.weights[b][1], plain.weights[b][1]) for b in plain.weights)
    assert shaped.vertices[:, 2].min() == 0.0 and np.allclose(shaped.bone("Hips").head[:2], 0.0)
    lo, hi = shaped.vertices.min(axis=0), shaped.vertices.max(axis=0)
    for bone in shaped.bones:  # the refitted skeleton sits inside the shaped mesh
        assert np.all(bone.head >= lo) and np.all(bone.head <= hi), bone.name


@needs_targets
def test_height_and_gender_macros_act_the_right_way() -> None:
    short, mid, tall = (ba.load_makehuman(shape=MacroShape(height=h)) for h in (0.0, 0.5, 1.0))
    assert short.height < mid.height - 0.2 and tall.height > mid.height + 0.2, (short.height, tall.height)
    female, male = (ba.load_makehuman(shape=MacroShape(gender=g)) for g in (0.0, 1.0))
    assert male.height > female.height
    (fs, fh), (ms, mh) = _widths(female), _widths(male)
    assert ms / mh > fs / fh + 0.05, (fs / fh, ms / mh)  # men: broader shoulders for their hips
    thin, average, heavy = (ba.load_makehuman(shape=MacroShape(weight=w)) for w in (0.0, 0.5, 1.0))

    def depth(b: ba.MakeHumanBody) -> float:  # front-to-back depth (m) of the belly at the lower back's height
        z = b.bone("LowerBack").head[2]
        band = b.vertices[(np.abs(b.vertices[:, 2] - z) < 0.02) & (np.abs(b.vertices[:, 0]) < 0.08)]
        return float(np.ptp(band[:, 1]))

    assert depth(thin) < depth(average) < depth(heavy) and depth(heavy) > 1.1 * depth(thin)  # 18.1, 19.8, 21.2 cm


# =========================================================================== config and sampling


def test_body_shape_config_is_validated(tmp_path: Path) -> None:
    from datagen.dataset.config import ConfigError, load_config

    def load(text: str) -> dict:
        path = tmp_path / "c.toml"
        path.write_text(text)
        return load_config(path)

    cfg = load("[body]\nshape = {gender = [1.0, 1.0], age_years = [30, 40]}\n")
    assert cfg["body"]["shape"]["gender"] == [1.0, 1.0] and cfg["body"]["shape"]["weight"] == [0.0, 1.0]
    assert load_config()["body"]["shape"]["age_years"] == [18.0, 70.0]
    for text, message in [
        ("shape = {size = [0, 1]}", r"unknown key body\.shape\.size; valid keys in body\.shape: enabled"),
        ("shape = {weight = [0.2, 1.5]}", r"body\.shape\.weight = \[0\.2, 1\.5\] must lie within \[0\.0, 1\.0\]"),
        ("shape = {age_years = [40, 20]}", r"body\.shape\.age_years = \[40, 20\] has low > high"),
        ("shape = {age_years = [0, 20]}", r"body\.shape\.age_years = \[0, 20\] must lie within \[1\.0, 90\.0\]"),
        ("shape = {enabled = 1}", r"body\.shape\.enabled must be true or false"),
        ("shape = {ethnic = [1, 0, 1]}", r"body\.shape\.ethnic must be 3 positive numbers"),
        ("shape = 3", r"body\.shape must be a table"),
    ]:
        with pytest.raises(ConfigError, match=message):
            load(f"[body]\n{text}\n")


def test_plans_draw_shapes_without_changing_other_draws() -> None:
    import copy

    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config("external_pinhole")
    cfg["motion"]["clips"] = [SHORT_CLIPS[0][0]]
    clips = resolve_clips(cfg)
    off = copy.deepcopy(cfg)
    off["body"]["shape"]["enabled"] = False
    kinds = set()
    for i in range(12):
        plan, plain = plan_sample(cfg, clips, 5, i), plan_sample(off, clips, 5, i)
        assert plan == plan_sample(cfg, clips, 5, i)  # deterministic
        shape = plan["body"].pop("shape")
        # every other draw is the same, but the clothes: a shaped body wears an outfit of its dominant sex
        plan["body"].pop("clothes"), plain["body"].pop("clothes")
        assert plain["body"].pop("shape") is None and plan == plain
        kinds.add(plan["body"]["kind"])
        if plan["body"]["kind"] != "makehuman":
            assert shape is None
            continue
        s = MacroShape.from_dict(shape)
        assert 18.0 <= s.age_years <= 70.0 and s.to_dict() == shape
        assert sum(shape[e] for e in shp.ETHNIC) == pytest.approx(1.0)
    assert kinds == {"mannequin", "makehuman"}


# =========================================================================== Blender


def _copy_body(arm):  # type: ignore[no-untyped-def]
    """A copy of an armature and its mesh as SampleStage makes it (data copied, modifier retargeted)."""
    import bpy

    new = arm.copy()
    new.data = arm.data.copy()
    bpy.context.scene.collection.objects.link(new)
    for src in [o for o in bpy.data.objects if o.parent == arm]:
        obj = src.copy()
        obj.data = src.data.copy()
        obj.parent = new
        for mod in obj.modifiers:
            if mod.type == "ARMATURE":
                mod.object = new
        bpy.context.scene.collection.objects.link(obj)
    return new


@pytest.mark.bpy
@needs_targets
def test_reshaped_copy_equals_a_fresh_shaped_build() -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender.bodies import body_meshes, build_makehuman
    from datagen.blender.shapes import reshape_makehuman

    bpy.ops.wm.read_factory_settings(use_empty=True)
    base = build_makehuman(name="Base")
    shape = EXTREMES["young_muscular_tall_male"]
    ba.load_makehuman(shape=shape)  # targets read once (a worker's steady state)
    times = []
    for _ in range(3):
        copy = _copy_body(base)
        t0 = time.perf_counter()
        reshape_makehuman(copy, shape)
        times.append(time.perf_counter() - t0)
    fresh = build_makehuman(name="Fresh", shape=shape)

    def co(arm) -> np.ndarray:  # type: ignore[no-untyped-def]
        mesh = body_meshes(arm)[0].data
        out = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", out)
        return out.reshape(-1, 3)

    assert np.abs(co(copy) - co(fresh)).max() < 1e-6
    for b in fresh.data.bones:
        c = copy.data.bones[b.name]
        assert np.abs(np.array(c.matrix_local) - np.array(b.matrix_local)).max() < 1e-5, b.name
        assert np.abs(np.array(c.tail_local) - np.array(b.tail_local)).max() < 1e-6, b.name
    assert copy["posesynth_height"] == pytest.approx(fresh["posesynth_height"], abs=1e-6)
    assert json.loads(copy["posesynth_shape"]) == shape.to_dict() == json.loads(fresh["posesynth_shape"])
    assert json.loads(base["posesynth_shape"]) is None
    print(f"reshape per sample: {min(times) * 1000:.1f} ms (best of 3)")
    assert min(times) < 0.3
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.bpy
@needs_targets
def test_dataset_samples_wear_their_shapes(tmp_path: Path) -> None:
    """SampleStage reshapes the MakeHuman copy per plan; a tiny dataset records body.shape and passes
    the independent checker."""
    pytest.importorskip("bpy")
    from datagen.cli.generate import main

    config = small_config(tmp_path, "external_pinhole")  # the preset has no [body] table
    config.write_text(config.read_text() + '\n[body]\nkinds = ["makehuman"]\n')
    out = tmp_path / "out"
    assert main(["--config", str(config), "--out", str(out), "--num", "2", "--seed", "4"]) == 0
    proc = run_checker(out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    labs = labels(out)
    for lab in labs.values():
        body = lab["body"]
        assert body["kind"] == "makehuman"
        s = MacroShape.from_dict(body["shape"])
        assert s.to_dict() == body["shape"] and 18 <= s.age_years <= 70
    assert len(labs) == 2 and labs[sorted(labs)[0]]["body"]["shape"] != labs[sorted(labs)[1]]["body"]["shape"]


@pytest.mark.bpy
@needs_targets
@pytest.mark.parametrize("shape", list(EXTREMES), ids=list(EXTREMES))
@pytest.mark.parametrize(("rel", "start", "count"), [SHORT_CLIPS[1], SHORT_CLIPS[4]],
                         ids=[Path(SHORT_CLIPS[1][0]).stem, Path(SHORT_CLIPS[4][0]).stem])
def test_retarget_onto_extreme_shapes_meets_thresholds(shape: str, rel: str, start: int, count: int) -> None:
    """Mean < 3 deg, p99 < 10 deg, skating <= 1.2x (check_quality) on shaped MakeHuman bodies."""
    pytest.importorskip("bpy")
    from tests.retarget_checks import assert_report, retarget_and_measure

    report = retarget_and_measure("makehuman", rel, start, count, shape=EXTREMES[shape])
    report["body"] = f"makehuman ({shape})"
    assert_report(report)
