"""The exact equidistant -> Kannala-Brandt remap and the Blender pinhole mapping (bpy-free)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.cameras import Equidistant, KannalaBrandt, Pinhole, equidistant_focal
from datagen.render.blender_pinhole import blender_pinhole_params
from datagen.render.conversions import camera_z_from_ray_distance, linear_to_srgb8, ray_distance_from_camera_z
from datagen.render.warp import (
    INVALID_MAP,
    EquidistantRender,
    fisheye_remap_maps,
    is_native_equidistant,
    make_warp,
    max_view_angle,
    pixel_grid,
    plan_equidistant,
    warp_image,
)


def _fisheyes(n: int = 4, size: int = 128) -> list[KannalaBrandt]:
    rng = np.random.default_rng(11)
    models = []
    for fov in (190.0, 210.0, 220.0):
        sampler = FisheyeSampler(width=size, height=size, fov_deg=fov)
        models += [sampler.sample(rng) for _ in range(n)]
    # the sampler's extreme corners and a non-square, fx != fy lens
    models.append(KannalaBrandt(fx=34.0, fy=34.0, cx=60.0, cy=66.0, k=(-0.06, -0.01), width=size, height=size,
                                fov_deg=190.0))
    models.append(KannalaBrandt(fx=38.0, fy=35.0, cx=62.0, cy=47.0, k=(0.06, 0.01), width=size, height=96,
                                fov_deg=200.0))
    return models


def _render_image_of_directions(render: EquidistantRender) -> np.ndarray:
    """(S, S, 3) float32: every render pixel holds its own unit ray (zero outside the image circle)."""
    pix = pixel_grid(render.size, render.size).reshape(-1, 2)
    rays = render.unproject(pix)
    theta = np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2])
    rays[theta > render.max_theta] = 0.0
    return rays.reshape(render.size, render.size, 3).astype(np.float32)


# =========================================================================== plan


@pytest.mark.parametrize("supersample", [1.0, 2.0])
def test_plan_covers_every_pixel_in_the_field_of_view(supersample: float) -> None:
    for model in _fisheyes():
        plan = plan_equidistant(model, supersample)
        warp = make_warp(model, plan)
        # valid = exactly the pixels whose distorted radius is inside theta_d(fov/2)
        pix = pixel_grid(model.width, model.height)
        rho = np.hypot((pix[..., 0] - model.cx) / model.fx, (pix[..., 1] - model.cy) / model.fy)
        assert np.array_equal(warp.valid, rho <= model.theta_d(model.max_theta)), model
        # ... and each of them reads rendered pixels (inside the image circle, >= 1.5 px from its rim)
        mx, my = warp.map_x[warp.valid].astype(float), warp.map_y[warp.valid].astype(float)
        r = np.hypot(mx - plan.centre, my - plan.centre)
        assert r.max() <= plan.size / 2 - 1.5, (model, plan, r.max())
        assert mx.min() >= 1.0 and my.min() >= 1.0 and mx.max() <= plan.size - 2 and my.max() <= plan.size - 2
        # the render does not exceed what is needed by more than the margin
        assert plan.max_theta <= max_view_angle(model) + 2.5 / plan.focal + 1e-9


def test_plan_samples_at_least_supersample_times_finer() -> None:
    for supersample in (1.0, 2.0):
        for model in _fisheyes(2):
            warp = make_warp(model, plan_equidistant(model, supersample))
            mx, my = warp.map_x.astype(float), warp.map_y.astype(float)
            ok = warp.valid[1:-1, 1:-1] & warp.valid[2:, 1:-1] & warp.valid[1:-1, 2:]
            ju = np.stack([mx[1:-1, 2:] - mx[1:-1, 1:-1], my[1:-1, 2:] - my[1:-1, 1:-1]], -1)[ok]
            jv = np.stack([mx[2:, 1:-1] - mx[1:-1, 1:-1], my[2:, 1:-1] - my[1:-1, 1:-1]], -1)[ok]
            J = np.stack([ju, jv], -1)  # render px per target px
            smallest = np.linalg.svd(J, compute_uv=False)[:, -1]
            # finite differences over one pixel: allow 3 % for the curvature of the map
            assert smallest.min() >= 0.97 * supersample, (model, smallest.min())


def test_plan_for_a_pinhole_target_and_errors() -> None:
    pin = Pinhole(fx=120.0, fy=100.0, cx=70.0, cy=50.0, width=128, height=96)
    plan = plan_equidistant(pin, 1.5)
    warp = make_warp(pin, plan)
    assert warp.valid.all()
    assert plan.fov_deg < 180.0
    with pytest.raises(ValueError, match="supersample"):
        plan_equidistant(pin, 0.0)
    with pytest.raises(ValueError, match="width and height"):
        plan_equidistant(KannalaBrandt(fx=30.0, fy=30.0, cx=60.0, cy=60.0, fov_deg=190.0))
    with pytest.raises(ValueError, match="max_size"):
        plan_equidistant(_fisheyes(1)[0], 50.0, max_size=1024)
    with pytest.raises(ValueError, match="size"):
        EquidistantRender(0, 180.0)
    with pytest.raises(ValueError, match="fov_deg"):
        EquidistantRender(64, 400.0)


def test_equidistant_render_matches_cycles_convention_and_goes_beyond_220_degrees() -> None:
    render = EquidistantRender(size=100, fov_deg=230.0)
    assert render.focal == pytest.approx(50.0 / math.radians(115.0))
    assert render.centre == 49.5
    # theta = r_px / (W/2) * fov/2 about ((W-1)/2, (W-1)/2)
    theta = math.radians(100.0)
    ray = np.array([[math.sin(theta), 0.0, math.cos(theta)]])
    u, v = render.project(ray)[0]
    assert (u - 49.5) / 50.0 * math.radians(115.0) == pytest.approx(theta)
    assert v == pytest.approx(49.5)
    rays = render.unproject(np.array([[3.0, 10.0], [49.5, 49.5], [90.0, 20.0]]))
    assert np.allclose(render.project(rays), [[3.0, 10.0], [49.5, 49.5], [90.0, 20.0]], atol=1e-9)
    native = EquidistantRender(128, 200.0).camera()
    assert is_native_equidistant(native)
    assert native.fx == pytest.approx(equidistant_focal(128, 200.0))
    assert not is_native_equidistant(Equidistant(fx=native.fx, fy=native.fy, cx=64.0, cy=63.5, width=128,
                                                 height=128, fov_deg=200.0))
    assert not is_native_equidistant(_fisheyes(1)[0])


# =========================================================================== maps


def test_maps_follow_the_same_ray() -> None:
    rng = np.random.default_rng(3)
    for model in _fisheyes(2):
        plan = plan_equidistant(model, 2.0)
        map_x, map_y = fisheye_remap_maps(model, plan)
        assert map_x.dtype == np.float32 and map_x.shape == (model.height, model.width)
        warp = make_warp(model, plan)
        vs, us = np.nonzero(warp.valid)
        pick = rng.choice(len(us), 200, replace=False)
        pix = np.stack([us[pick], vs[pick]], -1).astype(float)
        target_rays = np.asarray(model.unproject(pix))
        render_rays = plan.unproject(np.stack([map_x[vs[pick], us[pick]], map_y[vs[pick], us[pick]]], -1)
                                     .astype(np.float64))
        angle = np.arccos(np.clip((target_rays * render_rays).sum(-1), -1, 1))
        assert angle.max() < 1e-6 / plan.focal * 1e3  # float32 maps: < 1e-3 render px
        assert np.all(map_x[~warp.valid] == INVALID_MAP)


def test_warp_of_a_direction_image_is_subpixel_exact() -> None:
    """An equidistant image whose pixels hold their own ray, warped to KB, gives each KB pixel its ray."""
    worst = 0.0
    for model in _fisheyes(2):
        plan = plan_equidistant(model, 2.0)
        warp = make_warp(model, plan)
        img = _render_image_of_directions(plan)
        out = warp_image(img, warp.maps, "linear")
        assert out.shape == (model.height, model.width, 3) and out.dtype == np.float32
        rays = out[warp.valid].astype(np.float64)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        uv = np.asarray(model.project(rays))
        vs, us = np.nonzero(warp.valid)
        err = np.hypot(uv[:, 0] - us, uv[:, 1] - vs)
        worst = max(worst, float(err.max()))
        assert err.mean() < 0.01 and err.max() < 0.05, (model, err.mean(), err.max())
        # outside the field of view: the fill value
        assert np.all(out[~warp.valid] == 0.0)
        assert np.all(warp.warp(img, "linear", fill=-1.0)[~warp.valid] == -1.0)
    assert worst > 0.0


def test_nearest_warp_of_a_theta_phi_checkerboard() -> None:
    for model in _fisheyes(2):
        plan = plan_equidistant(model, 2.0)
        warp = make_warp(model, plan)

        def cells(rays: np.ndarray) -> np.ndarray:
            theta = np.arctan2(np.hypot(rays[..., 0], rays[..., 1]), rays[..., 2])
            phi = np.arctan2(rays[..., 1], rays[..., 0])
            return (np.floor(theta / math.radians(10)) + np.floor(phi / math.radians(15))).astype(np.int32) % 2 + 1

        src_rays = plan.unproject(pixel_grid(plan.size, plan.size).reshape(-1, 2)).reshape(plan.size, plan.size, 3)
        src = cells(src_rays)
        out = warp_image(src, warp, "nearest")
        assert out.dtype == np.int32
        truth = cells(np.where(warp.valid[..., None], warp.rays, 0.0))
        agree = (out == truth)[warp.valid].mean()
        assert agree > 0.95, (model, agree)
        assert np.all(out[~warp.valid] == 0)
        # every disagreement is within half a render pixel (diagonal) of a cell boundary
        dis = (out != truth) & warp.valid
        rays = warp.rays[dis]
        theta = np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2])
        phi = np.arctan2(rays[:, 1], rays[:, 0])

        def to_edge(a: np.ndarray, step: float) -> np.ndarray:
            frac = np.mod(a, step)
            return np.minimum(frac, step - frac)

        px = np.minimum(plan.focal * to_edge(theta, math.radians(10)),
                        plan.focal * theta * to_edge(phi, math.radians(15)))
        assert px.size == 0 or px.max() <= 0.75, (model, px.max())


def test_depth_warp_is_exact_on_smooth_surfaces_and_never_blends_edges() -> None:
    model = _fisheyes(1)[1]
    plan = plan_equidistant(model, 2.0)
    warp = make_warp(model, plan)
    src_rays = plan.unproject(pixel_grid(plan.size, plan.size).reshape(-1, 2)).reshape(plan.size, plan.size, 3)
    # a sphere of radius 3 m around a point 0.5 m off the camera: every ray hits it once
    c = np.array([0.3, -0.2, 0.35])

    def dist(rays: np.ndarray) -> np.ndarray:
        b = rays @ c
        return b + np.sqrt(b * b - c @ c + 9.0)

    src = dist(src_rays).astype(np.float32)
    out = warp_image(src, warp, "depth", fill=np.inf)
    truth = dist(np.where(warp.valid[..., None], warp.rays, 0.0))
    rel = np.abs(out - truth)[warp.valid] / truth[warp.valid]
    assert rel.max() < 2e-5, rel.max()
    assert np.all(np.isinf(out[~warp.valid]))
    # background (inf) on one half: values are either inf or a real surface value, never in between
    half = src.copy()
    half[:, : plan.size // 2] = np.inf
    out = warp_image(half, warp.maps, "depth", fill=np.inf)
    finite = np.isfinite(out) & warp.valid
    assert np.abs(out[finite] - truth[finite]).max() / truth[finite].min() < 0.01
    # a step between two surfaces: warped values come from one of them (no value halfway)
    step = src.copy()
    step[:, plan.size // 2:] *= 2.0
    out = warp_image(step, warp.maps, "depth", fill=np.inf)[warp.valid]
    t = truth[warp.valid]
    near_one = np.minimum(np.abs(out - t), np.abs(out - 2 * t)) / t
    assert near_one.max() < 0.02, near_one.max()


def test_depth_edges_thin_objects_and_grazing_ramps() -> None:
    from datagen.render.warp import smooth_depth_cells

    wall = np.full((8, 12), 4.0)
    finger = wall.copy()
    finger[:, 5] = 2.0  # one pixel wide, in front of the wall
    sm = smooth_depth_cells(finger)
    assert not sm[:, 4].any() and not sm[:, 5].any() and sm[:, :4].all() and sm[:, 6:].all()
    step = wall.copy()
    step[:, 6:] = 2.0
    sm = smooth_depth_cells(step)
    assert not sm[:, 5].any() and sm[:, :5].all() and sm[:, 6:].all()
    ramp = np.tile(1.0 + 0.3 * np.arange(12.0) ** 1.5, (8, 1))  # steps grow to 30 % of the depth: grazing floor
    assert smooth_depth_cells(ramp).all()
    hole = wall.copy()
    hole[3, 3] = np.inf
    sm = smooth_depth_cells(hole)
    assert not sm[2:4, 2:4].any() and sm.sum() == sm.size - 4
    # a target pixel half-way across the finger's edge takes the nearest tap, inside the wall bilinear
    maps = (np.array([[4.4, 1.5]], np.float32), np.array([[2.0, 2.0]], np.float32))
    out = warp_image(finger, maps, "depth")
    assert out.tolist() == [[4.0, 4.0]]
    maps = (np.array([[4.6]], np.float32), np.array([[2.0]], np.float32))
    assert warp_image(finger, maps, "depth").tolist() == [[2.0]]


def test_warp_image_errors_and_pinhole_to_pinhole() -> None:
    src_cam = Pinhole(fx=100.0, fy=100.0, cx=63.5, cy=63.5, width=128, height=128)
    dst_cam = Pinhole(fx=80.0, fy=60.0, cx=40.0, cy=30.0, width=80, height=64)
    warp = make_warp(dst_cam, src_cam)
    u, v = np.meshgrid(np.arange(128.0), np.arange(128.0))
    img = np.stack([u, v], -1).astype(np.float32)  # each source pixel holds its own coordinates
    out = warp.warp(img, "linear")
    expect = np.asarray(src_cam.project(warp.rays.reshape(-1, 3))).reshape(64, 80, 2)
    assert np.abs(out - expect).max() < 0.05
    with pytest.raises(ValueError, match="interpolation"):
        warp_image(img, warp.maps, "cubic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="depth"):
        warp_image(img, warp.maps, "depth")
    many = np.zeros((128, 128, 6), np.float32)
    assert warp_image(many, warp.maps, "linear").shape == (64, 80, 6)


# =========================================================================== depth conversions, colour


def test_depth_conversions_round_trip() -> None:
    model = _fisheyes(1)[0]
    warp = make_warp(model, plan_equidistant(model))
    rays = np.where(warp.valid[..., None], warp.rays, 0.0)
    d = np.full(warp.valid.shape, 2.5)
    d[0, 0] = np.inf
    z = camera_z_from_ray_distance(d, rays)
    assert z.dtype == np.float32 and np.isinf(z[0, 0])
    assert np.allclose(z[warp.valid], 2.5 * rays[warp.valid][:, 2], atol=1e-6)
    assert (z[warp.valid] < 0).any()  # a 190+ degree lens sees behind its image plane
    pin_rays = Pinhole(fx=50.0, fy=40.0, cx=31.5, cy=23.5).unproject(pixel_grid(64, 48).reshape(-1, 2))
    zz = np.full(64 * 48, 3.0)
    dd = ray_distance_from_camera_z(zz, pin_rays)
    assert np.allclose(camera_z_from_ray_distance(dd, pin_rays), 3.0, atol=1e-6)
    assert (dd >= 3.0 - 1e-6).all()


def test_linear_to_srgb8() -> None:
    x = np.array([0.0, 0.0031308, 0.18, 0.5, 1.0, 2.0, -1.0])
    out = linear_to_srgb8(x)
    assert out.dtype == np.uint8
    assert out.tolist() == [0, 10, 118, 188, 255, 255, 0]


# =========================================================================== Blender pinhole settings


@pytest.mark.parametrize(("fx", "fy", "cx", "cy", "W", "H"), [
    (60.0, 60.0, 31.5, 23.5, 64, 48),
    (52.0, 71.0, 27.2, 26.9, 64, 48),
    (75.0, 50.0, 35.2, 20.9, 64, 48),
    (45.0, 50.0, 22.2, 30.9, 40, 64),
    (5.0, 6.0, 100.0, -20.0, 64, 48),  # very wide lens, principal point outside the image
])
def test_blender_pinhole_params_round_trip(fx: float, fy: float, cx: float, cy: float, W: int, H: int) -> None:
    model = Pinhole(fx=fx, fy=fy, cx=cx, cy=cy, width=W, height=H)
    p = blender_pinhole_params(model)
    assert p.sensor_fit == "HORIZONTAL"
    assert min(p.pixel_aspect_x, p.pixel_aspect_y) == 1.0 and max(p.pixel_aspect_x, p.pixel_aspect_y) >= 1.0
    assert p.lens_mm >= 1.0
    back = p.to_pinhole()
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(back, name) == pytest.approx(getattr(model, name), abs=1e-9)
    assert (back.width, back.height) == (W, H)
    # float32 storage in Blender changes the model by far less than a pixel
    f32 = type(p)(**{k: (float(np.float32(v)) if isinstance(v, float) else v) for k, v in vars(p).items()})
    q = f32.to_pinhole()
    assert max(abs(q.fx - fx), abs(q.fy - fy), abs(q.cx - cx), abs(q.cy - cy)) < 1e-4


def test_blender_pinhole_params_refuses_what_blender_cannot_do() -> None:
    with pytest.raises(ValueError, match="pixel aspect"):
        blender_pinhole_params(Pinhole(fx=1.0, fy=500.0, cx=10.0, cy=10.0, width=20, height=20))
    with pytest.raises(ValueError, match="width and height"):
        blender_pinhole_params(Pinhole(fx=10.0, fy=10.0, cx=10.0, cy=10.0))
