"""MakeHuman clothes: the .mhclo reader and its errors, the proxy fitting against the garments' own .obj
files (the oracle), the weight transfer, and (bpy) the clothes in Blender and in dataset samples.

Oracle: a garment's .obj holds its vertices on the body it was authored on, so fitting the .mhclo to
that body must give the .obj back. The shipped garments were not authored on the raw ``base.obj``
(their ``x/y/z_scale`` distances do not match it): ``male_worksuit01`` was authored on MakeHuman's
default human (every macro 0.5; its scale factors are exactly 1 there) with its feet on the ground,
and it comes back to 10 µm after one constant shift; the other suits match MakeHuman's default male
(gender 1) or female (gender 0) to about half a centimetre, the shoes the default male to 2.6 mm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datagen.bodies import makehuman as ba
from datagen.bodies.assets import BodyAssetError, asset_path
from datagen.bodies.clothes import (
    BASE_VERTICES,
    clothes_weights,
    fit_clothes,
    hidden_body_vertices,
    list_clothes,
    load_clothes,
    read_mhclo,
    scale_matrix,
)
from datagen.bodies.mh_shape import MacroShape, base_vertices, shaped_vertices
from datagen.bodies.obj import read_obj

#: The items the tests read (a fixed list: the tests do not grow with the data folder).
ITEMS = ("female_casualsuit01", "female_elegantsuit01", "female_sportsuit01", "male_casualsuit04",
         "male_casualsuit06", "male_elegantsuit01", "male_worksuit01", "shoes01", "shoes02")


def base() -> np.ndarray:
    return base_vertices()


def default_human(gender: float) -> np.ndarray:
    """MakeHuman's default human of ``gender`` (age 25, average muscle and weight, ethnic shares 1/3), base.obj
    frame (decimetres)."""
    return shaped_vertices(MacroShape(gender=gender))


def residual(name: str, vertices: np.ndarray, shift: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex distance (dm) between the item fitted to ``vertices`` and its .obj; with ``shift`` after the
    median translation (returned too)."""
    item = load_clothes(name)
    diff = fit_clothes(item, vertices) - read_obj(item.obj_file).vertices
    t = np.median(diff, axis=0) if shift else np.zeros(3)
    return np.linalg.norm(diff - t, axis=1), t


# =========================================================================== reader


def test_list_and_read_the_shared_clothes() -> None:
    infos = {c.name: c for c in list_clothes()}
    assert set(ITEMS) <= set(infos) and list(infos) == sorted(infos)
    assert {n for n in ITEMS if infos[n].is_shoes} == {"shoes01", "shoes02"}
    assert infos["male_worksuit01"].kind == "outfit" and infos["shoes02"].kind == "shoes"
    suit = read_mhclo(infos["male_casualsuit04"].path)
    assert suit.tags == ("male", "casual") and suit.z_depth == 50 and not suit.is_shoes
    assert suit.obj_file.name == "male_casualsuit04.obj" and suit.material_file.name == "male_casualsuit04.mhmat"
    assert suit.refs.shape == suit.weights.shape == suit.offsets.shape == (1696, 3)
    assert suit.refs[0].tolist() == [17374, 17384, 17461]
    np.testing.assert_allclose(suit.weights[0], [0.40838, 0.34589, 0.24573])
    np.testing.assert_allclose(suit.offsets[0], [0.07926, 0.06755, -0.13968])
    assert [(s.axis, s.v1, s.v2, s.distance) for s in suit.scales] == [(0, 5399, 11998, 1.434), (1, 791, 881, 2.4098),
                                                                        (2, 962, 5320, 2.0001)]
    assert len(suit.delete_verts) == 5026 and np.all(np.diff(suit.delete_verts) > 0)
    shoes = read_mhclo(infos["shoes01"].path)
    assert shoes.is_shoes and shoes.z_depth == 5 and shoes.weights_file.name == "shoes01.mhw"
    for name in ITEMS:  # every garment vertex has its reference line, in the .obj's order
        item = load_clothes(name)
        assert len(item.refs) == len(read_obj(item.obj_file).vertices)
        np.testing.assert_allclose(item.weights.sum(axis=1), 1.0, atol=2e-5)


def _write(tmp_path: Path, body: str) -> Path:
    folder = tmp_path / "item"
    folder.mkdir(exist_ok=True)
    (folder / "item.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    path = folder / "item.mhclo"
    path.write_text("name item\nobj_file item.obj\n" + body)
    return path


def test_single_vertex_references_and_delete_ranges(tmp_path: Path) -> None:
    item = read_mhclo(_write(tmp_path, "x_scale 0 1 2.0\nverts 0\n5\n1 2 3 0.5 0.25 0.25\n"
                                       "1 2 3 0.2 0.3 0.5 0.1 0.2 0.3\n\ndelete_verts\n4 - 6 9\n2\n"))
    assert item.refs.tolist() == [[5, 5, 5], [1, 2, 3], [1, 2, 3]]
    assert item.weights[0].tolist() == [1.0, 0.0, 0.0] and item.offsets[1].tolist() == [0.0, 0.0, 0.0]
    assert item.delete_verts.tolist() == [2, 4, 5, 6, 9] and item.z_depth == 50
    B = np.random.default_rng(0).normal(size=(BASE_VERTICES, 3))
    fitted = fit_clothes(item, B)
    np.testing.assert_allclose(fitted[0], B[5])
    sx = abs(B[0, 0] - B[1, 0]) / 2.0
    np.testing.assert_allclose(fitted[2], 0.2 * B[1] + 0.3 * B[2] + 0.5 * B[3] + [0.1 * sx, 0.2, 0.3])
    np.testing.assert_allclose(np.diag(scale_matrix(item, B)), [sx, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"base_vertices must be \(19158, 3\)"):
        fit_clothes(item, B[:100])


@pytest.mark.parametrize(("body", "expected"), [
    ("verts 0\n1 2 3 0.5 0.5\n", r"item\.mhclo, line 4: a reference line needs .*got 5"),
    ("verts 0\n1 2 x 0.5 0.5 0\n", r"line 4: reference vertex 'x' is not an integer"),
    ("verts 0\n1 2 3 0.5 a 0\n", r"line 4: reference weight 'a' is not a number"),
    ("y_scale 1 2\nverts 0\n1\n", r"line 3: y_scale needs 'v1 v2 distance'"),
    ("z_scale 1 2 0\nverts 0\n1\n", r"line 3: z_scale distance must be positive"),
    ("verts 0\n1\ndelete_verts\n5 - 3\n", r"line 6: delete_verts range 5 - 3 runs backwards"),
    ("verts 0\n1\ndelete_verts\n5 -\n", r"line 6: delete_verts range '5 -' has no end"),
    ("verts 0\n19158\n", r"base-mesh vertex 19158 is outside 0\.\.19157"),
    ("material nothing.mhmat\nverts 0\n1\n", r"line 3: material 'nothing\.mhmat' not found"),
    ("frobnicate 1\n", r"line 3: unknown key 'frobnicate'"),
    ("z_depth\n", r"line 3: z_depth '' is not an integer"),
    ("tag shoes\n", r"item\.mhclo: no 'verts' block"),
])
def test_bad_mhclo_names_the_file_and_line(tmp_path: Path, body: str, expected: str) -> None:
    with pytest.raises(BodyAssetError, match=expected):
        read_mhclo(_write(tmp_path, body))


def test_missing_obj_and_unknown_item(tmp_path: Path) -> None:
    path = tmp_path / "x" / "x.mhclo"
    path.parent.mkdir()
    path.write_text("name x\nverts 0\n1\n")
    with pytest.raises(BodyAssetError, match=r"x\.mhclo: no 'obj_file' line"):
        read_mhclo(path)
    path.write_text("obj_file x.obj\nverts 0\n1\n")
    with pytest.raises(BodyAssetError, match=r"x\.mhclo, line 1: obj_file 'x\.obj' not found"):
        read_mhclo(path)
    with pytest.raises(BodyAssetError, match=r"no clothing item 'nothing'.*known: .*shoes01"):
        load_clothes("nothing")
    assert list_clothes(tmp_path) == []


# =========================================================================== the oracle


def test_the_worksuit_fits_the_default_human_exactly() -> None:
    """Fitted to MakeHuman's default human, male_worksuit01 is its .obj moved down by the 8.18 dm from the
    ground to the base mesh's origin: 10 µm after that shift. Its offset scale is 1 there (the authoring body)."""
    item = load_clothes("male_worksuit01")
    human = default_human(0.5)
    np.testing.assert_allclose(np.diag(scale_matrix(item, human)), 1.0, atol=2e-4)
    r, t = residual("male_worksuit01", human, shift=True)
    np.testing.assert_allclose(t, [0.0, -8.183, 0.0], atol=2e-3)  # dm: the .obj stands on y = 0
    assert r.max() < 1e-3, r.max()  # dm (measured 1.0e-4 dm = 10 µm)


@pytest.mark.parametrize(("name", "gender", "mean_dm", "max_dm"), [
    ("female_casualsuit01", 0.0, 0.05, 0.17), ("female_elegantsuit01", 0.0, 0.05, 0.28),
    ("female_sportsuit01", 0.0, 0.05, 0.17), ("male_casualsuit04", 1.0, 0.07, 0.17),
    ("male_casualsuit06", 1.0, 0.05, 0.19), ("male_elegantsuit01", 1.0, 0.06, 0.21),
    ("shoes01", 1.0, 0.03, 0.07), ("shoes02", 1.0, 0.03, 0.07),
])
def test_the_other_items_fit_their_default_human(name: str, gender: float, mean_dm: float, max_dm: float) -> None:
    """The others were authored on shapes close to MakeHuman's default male or female: fitted to it they
    come back to a few millimetres on average (after the small shift of the authoring frame)."""
    r, t = residual(name, default_human(gender), shift=True)
    assert np.abs(t).max() < 0.25 and r.mean() < mean_dm and r.max() < max_dm, (t, r.mean(), r.max())


def test_fitting_follows_the_body() -> None:
    """Fitted to the raw base mesh (the body PoseSynth builds) each garment lands within a few cm of its .obj,
    and moving the body moves the fit with it (a shift to the 1e-5 of the weight sums; a scale through S too)."""
    B = base()
    for name in ITEMS:
        r, _ = residual(name, B)
        assert r.mean() < (8.5 if name == "male_worksuit01" else 0.75), (name, r.mean())  # dm
    item = load_clothes("male_casualsuit04")
    fitted = fit_clothes(item, B)
    shift = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(fit_clothes(item, B + shift), fitted + shift, atol=1e-4)
    np.testing.assert_allclose(fit_clothes(item, 1.1 * B), 1.1 * fitted, atol=1e-12)  # offsets scale with S


# =========================================================================== weights and hidden skin


def test_weights_are_transferred_and_normalised() -> None:
    body = ba.read_weights(asset_path(ba.MAKEHUMAN_FILES["weights"]))
    rig = [b.name for b in ba.read_rig(asset_path(ba.MAKEHUMAN_FILES["rig"]))]
    for name in ("male_casualsuit04", "shoes01"):
        item = load_clothes(name)
        w = clothes_weights(item, {b: body[b] for b in rig})
        assert list(w) == rig
        total = np.zeros(len(item.refs))
        for idx, values in w.values():
            np.add.at(total, idx, values)
            assert np.all(values > 0)
        np.testing.assert_allclose(total, 1.0, atol=1e-12)
        fitted = fit_clothes(item, base())
        if name == "shoes01":  # the shoes' .mhw names MakeHuman's default skeleton: transferred instead
            feet = {b for b in rig if "Foot" in b or "Toe" in b or "Leg" in b}
            assert {b for b, (idx, _) in w.items() if len(idx)} <= feet
            idx, values = w["LeftFoot"]  # base mesh x = the body's left
            assert len(idx) > 300 and np.all(fitted[idx, 0] > 0)
        else:  # sleeves follow the arms: the left upper-arm bone weights only left-side vertices
            idx, values = w["LeftArm"]
            assert len(idx) > 200 and np.average(fitted[idx, 0], weights=values) > 1.5  # dm, left of the chest


def test_hidden_body_vertices_map_through_source_index() -> None:
    item = load_clothes("male_casualsuit04")
    source = np.arange(13380)  # the built body keeps base.obj's first 13380 vertices
    hidden = hidden_body_vertices([item], source)
    assert np.array_equal(hidden, item.delete_verts[item.delete_verts < 13380])
    both = hidden_body_vertices([item, load_clothes("shoes01")], source[::2])
    assert np.array_equal(source[::2][both], np.intersect1d(np.concatenate(
        [item.delete_verts, load_clothes("shoes01").delete_verts]), source[::2]))
    assert hidden_body_vertices([], source).size == 0


# =========================================================================== Blender (bpy)


def _evaluated(mesh_obj: object) -> np.ndarray:
    from tests.blender_scripts.bodies_check import _evaluated_coords

    return _evaluated_coords(mesh_obj)


def _nearest(points: np.ndarray, cloud: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index into ``cloud`` and distance of each point's nearest neighbour (chunked brute force)."""
    idx, dist = np.zeros(len(points), dtype=np.int64), np.zeros(len(points))
    c2 = (cloud ** 2).sum(axis=1)
    for s in range(0, len(points), 512):
        p = points[s:s + 512]
        d2 = (p ** 2).sum(axis=1)[:, None] + c2[None, :] - 2.0 * p @ cloud.T
        idx[s:s + 512] = d2.argmin(axis=1)
        dist[s:s + 512] = np.sqrt(np.maximum(d2[np.arange(len(p)), idx[s:s + 512]], 0.0))
    return idx, dist


@pytest.mark.bpy
def test_clothes_in_blender_follow_every_pose() -> None:
    """Built garments are the body's meshes (identity transforms, weights summing to 1, UVs, textured material),
    hide the skin they cover, and stay on the skin when the body is posed (T-pose, bent forearm and knee)."""
    bpy = pytest.importorskip("bpy")
    from datagen.blender import bodies
    from datagen.blender import clothes as bc
    from datagen.blender.images import SOURCE_KEY

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bodies.build_makehuman()
    (body,) = bodies.body_meshes(arm)
    garments = bc.build_clothes(arm, ["male_casualsuit06", "shoes01"])
    assert bodies.body_meshes(arm) == sorted([body, *garments], key=lambda o: o.name)
    rig = [b.name for b in arm.data.bones]
    for g in garments:
        assert g.parent == arm and np.allclose(np.array(g.matrix_world), np.eye(4))
        W = bodies.vertex_weights(g, rig)
        np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-5)
        assert "UVMap" in g.data.uv_layers and g.data.polygons[0].use_smooth
        (mat,) = g.data.materials
        (tex,) = [n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE"]
        assert Path(tex.image[SOURCE_KEY]).name == f"{g[bc.CLOTHES_PROP]}_diffuse.png"
    # the covered skin: the Mask modifier drops the delete_verts of both items from the render
    hidden = hidden_body_vertices(bc.items(["male_casualsuit06", "shoes01"]), bc.source_index())
    gi = body.vertex_groups[bc.HIDDEN_GROUP].index
    members = [v.index for v in body.data.vertices if any(g.group == gi for g in v.groups)]
    assert members == hidden.tolist() and len(hidden) > 4000
    mask = body.modifiers[bc.MASK_MODIFIER]
    assert mask.show_render and not mask.show_viewport  # renders only: evaluated meshes keep their vertex ids
    assert len(_evaluated(body)) == len(body.data.vertices)
    mask.show_viewport = True
    assert len(_evaluated(body)) == len(body.data.vertices) - len(hidden)
    mask.show_viewport = False  # measure the whole skin below
    rest_body = _evaluated(body)
    rest = [_evaluated(g) for g in garments]
    assert min(float(r[:, 2].min()) for r in rest) > -0.03  # the soles reach at most 3 cm under the floor
    bodies.apply_tpose(arm)
    arm.pose.bones["LeftForeArm"].rotation_euler = (0.0, 0.0, 1.0)
    arm.pose.bones["RightLeg"].rotation_mode = "XYZ"
    arm.pose.bones["RightLeg"].rotation_euler = (1.0, 0.0, 0.0)
    posed_body = _evaluated(body)
    for g, r in zip(garments, rest, strict=True):
        posed = _evaluated(g)
        j, d = _nearest(r, rest_body)  # each garment vertex's nearest skin vertex at rest
        d_posed = np.linalg.norm(posed - posed_body[j], axis=1)
        change = np.abs(d_posed - d)
        moved = np.linalg.norm(posed - r, axis=1)
        assert moved.max() > 0.2, g.name  # the pose moved the garment ...
        # ... with the skin: measured p99 5 mm; the few (19 of 3708) beyond 2 cm are the armpits of the T-pose
        # (up to 7 cm), where the garment's weights (from the tights helper) and the nearest skin's differ
        q = np.percentile(change, [99, 100])
        assert q[0] < 0.01 and (change > 0.02).mean() < 0.01 and q[1] < 0.08, (g.name, q)
    bodies.clear_pose(arm)  # a shape moves the garment with the base mesh (here: 1 dm forward = -0.1 m in y)
    before = np.array([v.co[:] for v in garments[0].data.vertices])
    bc.refit(garments[0], base() + np.array([0.0, 0.0, 1.0]), ba.load_makehuman().translation)
    after = np.array([v.co[:] for v in garments[0].data.vertices])
    np.testing.assert_allclose(after - before, np.tile([0.0, -0.1, 0.0], (len(after), 1)), atol=1e-5)
    bc.hide_covered_skin(body, [], bc.source_index())
    assert bc.MASK_MODIFIER not in body.modifiers and bc.HIDDEN_GROUP not in body.vertex_groups


# =========================================================================== config and plans


def test_config_and_plans_draw_clothes_for_makehuman_only(tmp_path: Path) -> None:
    from datagen.dataset.config import DEFAULTS, ConfigError, load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips
    from tests.generate_checks import small_config

    assert (DEFAULTS["body"]["clothes"], DEFAULTS["body"]["unclothed_p"]) == ("random", 0.1)
    cfg = load_config(small_config(tmp_path, "external_pinhole"))
    cfg["body"]["kinds"] = ["makehuman", "mannequin"]
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 5, i) for i in range(40)]
    outfits = {n for n in ITEMS if not n.startswith("shoes")}
    for p in plans:
        worn = p["body"]["clothes"]
        if p["body"]["kind"] != "makehuman":
            assert worn == []
        elif worn:
            assert len(worn) == 2 and worn[0] in outfits and worn[1] in ("shoes01", "shoes02")
    makehuman = [p["body"]["clothes"] for p in plans if p["body"]["kind"] == "makehuman"]
    assert len({tuple(w) for w in makehuman}) >= 4 and [] in makehuman  # combinations vary; some wear none
    # a shaped body wears an outfit of its dominant sex or a unisex one (the .mhclo tags)
    from datagen.bodies.clothes import list_clothes
    from datagen.dataset.sampling import dominant_sex

    tags = {c.name: set(c.tags) for c in list_clothes()}
    sexes = set()
    for p in plans:
        if p["body"]["kind"] == "makehuman" and p["body"]["clothes"]:
            sex = dominant_sex(p["body"]["shape"])
            sexes.add(sex)
            assert sex in tags[p["body"]["clothes"][0]] or not {"female", "male"} & tags[p["body"]["clothes"][0]]
    assert sexes == {"female", "male"}
    # the clothes draw is a stream of its own: every other draw of a plan is as without clothes
    bare = dict(cfg, body=dict(cfg["body"], clothes="none"))
    for p in plans:
        q = plan_sample(bare, clips, 5, p["index"])
        assert q["body"].pop("clothes") == [] and {**p, "body": {**p["body"], "clothes": None}} == {
            **q, "body": {**q["body"], "clothes": None}}
    fixed = dict(cfg, body=dict(cfg["body"], clothes=["male_worksuit01"]))
    assert {tuple(plan_sample(fixed, clips, 5, i)["body"]["clothes"]) for i in range(6)} <= {("male_worksuit01",), ()}
    for value, message in [("all", r"body\.clothes must be 'random', 'none' or a list"),
                           (["nothing"], r"body\.clothes names unknown items \['nothing'\]; known: .*shoes01"),
                           (["shoes01", "shoes01"], r"body\.clothes lists an item twice")]:
        path = tmp_path / "c.toml"
        path.write_text(f"[body]\nclothes = {value!r}\n".replace("'", '"'))
        with pytest.raises(ConfigError, match=message):
            load_config(path)
    path.write_text("[body]\nunclothed_p = 1.5\n")
    with pytest.raises(ConfigError, match=r"c\.toml: body\.unclothed_p must be a probability"):
        load_config(path)


# =========================================================================== dataset samples (bpy)


def _clothed_config(tmp_path: Path) -> Path:
    """The small external_pinhole config with MakeHuman bodies that always wear an outfit and shoes."""
    from tests.generate_checks import small_config

    path = small_config(tmp_path, "external_pinhole")
    path.write_text(path.read_text() + '\n[body]\nkinds = ["makehuman"]\nunclothed_p = 0.0\n')
    return path


@pytest.mark.bpy
def test_a_stage_dresses_samples_and_the_mask_and_parts_cover_the_clothes(tmp_path: Path) -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender.clothes import CLOTHES_PROP, MASK_MODIFIER
    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import setup_cycles
    from datagen.blender.scene import PERSON_PASS_INDEX, SampleStage, camera_pose
    from datagen.bodies.skins import list_skins
    from datagen.core import cameras
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import dominant_sex, plan_sample, resolve_clips

    cfg = load_config(_clothed_config(tmp_path))
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 3, i) for i in range(4)]
    assert len({tuple(p["body"]["clothes"]) for p in plans}) >= 3
    stage = SampleStage()
    counts = []
    for plan in plans * 3:
        sample = stage.build(plan)
        worn = sorted(m[CLOTHES_PROP] for m in sample.meshes if CLOTHES_PROP in m)
        assert worn == sorted(plan["body"]["clothes"])
        skin = [m for m in sample.meshes if CLOTHES_PROP not in m]
        assert len(skin) == 1 and MASK_MODIFIER in skin[0].modifiers
        assert all(m.pass_index == PERSON_PASS_INDEX and "part_id" in m.data.attributes for m in sample.meshes)
        # the skin matches the body's dominant sex; the shoes, not the bare feet, stand on the floor at rest
        assert dominant_sex(plan["body"]["shape"]) in next(k.tags for k in list_skins()
                                                           if k.name == sample.appearance["skin"])
        lowest = {m.get(CLOTHES_PROP, "skin"): min(v.co.z for v in m.data.vertices) + sample.armature.location.z
                  for m in sample.meshes}
        assert abs(min(lowest[n] for n in lowest if n.startswith("shoes")) - 0.0) < 1e-5, lowest
        assert lowest["skin"] == pytest.approx(sample.appearance["sole_lift_m"], abs=1e-5)
        assert sample.appearance["sole_lift_m"] > 0.002  # the shoes' soles are a few millimetres thick
        counts.append({name: len(getattr(bpy.data, name)) for name in
                       ("objects", "meshes", "materials", "images", "node_groups")})
    assert counts[4:8] == counts[8:], counts  # nothing piles up once every item's template exists
    # a shaped sample's garments are refitted to its shape: as fitted from scratch, then scaled with the body
    plan = next(p for p in plans if p["body"]["shape"] is not None)
    sample = stage.build(plan)
    shaped = ba.load_makehuman(shape=MacroShape.from_dict(plan["body"]["shape"]))
    base_shaped = shaped_vertices(MacroShape.from_dict(plan["body"]["shape"]))
    for m in (m for m in sample.meshes if CLOTHES_PROP in m):
        expected = fit_clothes(load_clothes(m[CLOTHES_PROP]), base_shaped) @ ba.OBJ_TO_BLENDER.T + shaped.translation
        co = np.array([v.co[:] for v in m.data.vertices])
        np.testing.assert_allclose(co, expected * plan["body"]["height_m"] / shaped.height, atol=2e-5)

    plan = plans[0]
    sample = stage.build(plan)
    setup_cycles(sample.scene, samples=4, denoise=False, seed=1)
    model = cameras.from_dict(dict(plan["camera"], width=96, height=96, fx=plan["camera"]["fx"] * 1.5,
                                   fy=plan["camera"]["fy"] * 1.5, cx=47.5, cy=47.5))
    out = render_camera(sample.scene, camera_pose(plan, sample), model, camera=stage.camera("pinhole"),
                        persons=sample.meshes, passes=("rgb", "mask", "parts"))
    garment_ids = [k + 1 for k, m in enumerate(sample.meshes) if CLOTHES_PROP in m]  # persons get 1, 2, ...
    on_clothes = np.isin(out["object_index"], garment_ids)
    assert on_clothes.sum() > 0.3 * out["mask"].sum() > 100  # the outfit covers much of the person
    assert out["mask"][on_clothes].all() and (out["part_index"][on_clothes] > 0).all()
    assert len(np.unique(out["part_index"][on_clothes])) >= 5  # sleeves, legs, torso ... keep their parts
    assert len(sample.keypoint_names) == 5 and np.isfinite(sample.keypoints_world).all()  # face keypoints too
    # the covered skin is gone from the render: without the garments the body shows holes, fewer pixels
    skin_pixels = []
    for masked in (True, False):
        for m in sample.meshes:
            m.hide_render = CLOTHES_PROP in m
            if MASK_MODIFIER in m.modifiers:
                m.modifiers[MASK_MODIFIER].show_render = masked
        bare = render_camera(sample.scene, camera_pose(plan, sample), model, camera=stage.camera("pinhole"),
                             persons=sample.meshes, passes=("mask",))
        skin_pixels.append(int(bare["mask"].sum()))
    assert skin_pixels[0] < 0.7 * skin_pixels[1], skin_pixels


@pytest.mark.bpy
def test_a_tiny_clothed_dataset_passes_the_checker(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    import json

    from datagen.cli.generate import main
    from tests.generate_checks import run_checker

    out = tmp_path / "out"
    assert main(["--config", str(_clothed_config(tmp_path)), "--out", str(out), "--num", "2", "--seed", "3"]) == 0
    proc = run_checker(out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for path in sorted((out / "labels").glob("*.json")):
        body = json.loads(path.read_text())["body"]
        assert body["kind"] == "makehuman" and len(body["clothes"]) == 2 and body["skin"]
