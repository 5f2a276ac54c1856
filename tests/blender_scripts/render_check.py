"""Marker checks of datagen.blender.render that run inside any Blender (bpy wheel or the binary).

Small emission spheres (no other light, no world) at known 3D points over the whole
field of view are rendered through a pinhole camera (fx != fy, off-centre principal
point) or a random paper-B Kannala-Brandt fisheye (``FisheyeSampler``, 210 degrees,
markers up to 100 degrees off-axis); the intensity-weighted centroids of their images
must match ``model.project(centres)``, depth at the marker centres must be the camera z
(and ray distance) of the sphere surface, and the mask / part / material passes must be
non-zero exactly on the markers.

``run_marker_check()`` returns measured values; ``assert_marker_check()`` holds every
Blender version to the same expectations. The pytest bpy tests call both in-process;
the Blender-binary test runs this file::

    blender -b --python tests/blender_scripts/render_check.py -- --out FILE.json [--kinds pinhole fisheye] [--depth]
    blender -b --python tests/blender_scripts/render_check.py -- --out FILE.json --timing [--size 256 --spp 16]

The second form measures render and overhead times with the mannequin in view.
"""

from __future__ import annotations

import math
import time
from typing import Any

#: Acceptance: marker centroid error (pixels), mean and max.
MEAN_PX, MAX_PX = 0.5, 1.0
#: Markers' images must be at least this far apart (pixels) and this far inside the image.
SEPARATION_PX, BORDER_PX = 11.0, 4.0
#: Angular radius of a marker, in target pixels at its position (smallest local scale).
MARKER_RADIUS_PX = 1.6


def _local_scales(model: Any, theta: float) -> tuple[float, float]:
    """(radial, tangential) pixels per radian of sphere angle at theta (f = max(fx, fy))."""
    from datagen.core.cameras import Pinhole

    f = max(model.fx, model.fy)
    if isinstance(model, Pinhole):
        return f / math.cos(theta) ** 2, f / math.cos(theta)
    t = max(theta, 1e-6)
    k1, k2, k3, k4 = model.k
    dr = 1 + 3 * k1 * t**2 + 5 * k2 * t**4 + 7 * k3 * t**6 + 9 * k4 * t**8
    return f * dr, f * float(model.theta_d(t)) / math.sin(t)


def marker_layout(model: Any, rng: Any, max_theta_deg: float = 100.0, max_markers: int = 24) -> dict[str, Any]:
    """Marker centres (OpenCV camera frame) and radii spread over the image, widest angles first.

    Candidates on a (theta, phi) grid up to ``max_theta_deg`` (and fov/2 minus the marker) are
    kept when their image lies ``BORDER_PX`` inside the image; a greedy pass takes them from the
    largest theta down, keeping ``SEPARATION_PX`` between images.
    """
    import numpy as np

    from datagen.core.cameras import KannalaBrandt

    W, H = model.width, model.height
    theta_cap = math.radians(max_theta_deg)
    if isinstance(model, KannalaBrandt):
        theta_cap = min(theta_cap, model.max_theta - math.radians(2.5))
    cands = []
    for theta in np.linspace(theta_cap, 0.0, 41):
        for phi in np.linspace(0.0, 2 * math.pi, 48, endpoint=False) + rng.uniform(0, 0.1):
            d = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
            uv = np.asarray(model.project(d[None]))[0]
            radial, tangential = _local_scales(model, theta)
            alpha = MARKER_RADIUS_PX / min(radial, tangential)
            reach = alpha * max(radial, tangential) + BORDER_PX
            if reach <= uv[0] <= W - 1 - reach and reach <= uv[1] <= H - 1 - reach:
                cands.append((theta, d, uv, alpha, alpha * max(radial, tangential)))
    chosen: list[tuple[float, Any, Any, float, float]] = []
    for c in cands:
        if all(np.linalg.norm(c[2] - o[2]) >= SEPARATION_PX + c[4] + o[4] for o in chosen):
            chosen.append(c)
        if len(chosen) >= max_markers:
            break
    dist = rng.uniform(1.5, 4.0, len(chosen))
    return {
        "centres": np.array([c[1] * r for c, r in zip(chosen, dist, strict=True)]),
        "radii": np.array([r * math.sin(c[3]) for c, r in zip(chosen, dist, strict=True)]),
        "theta_deg": np.degrees([c[0] for c in chosen]),
        "reach_px": np.array([c[4] for c in chosen]),
    }


def build_marker_scene(centres_world: Any, radii: Any, material_pass_index: int = 7) -> list[Any]:
    """Empty Cycles scene with one emission icosphere per marker; returns the marker objects.

    Marker i carries the point attribute ``part_id`` = i + 1; its material has
    ``pass_index`` = ``material_pass_index``.
    """
    import bmesh
    import bpy

    from datagen.blender import compat

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.world = None
    mat = bpy.data.materials.new("marker_emission")
    compat.ensure_material_nodes(mat)
    nt = mat.node_tree
    nt.nodes.clear()
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    emit.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    mat.pass_index = material_pass_index
    objs = []
    for i, (c, r) in enumerate(zip(centres_world, radii, strict=True)):
        me = bpy.data.meshes.new(f"marker{i}")
        bm = bmesh.new()
        bmesh.ops.create_icosphere(bm, subdivisions=3, radius=float(r))
        bm.to_mesh(me)
        bm.free()
        attr = me.attributes.new("part_id", "INT", "POINT")
        attr.data.foreach_set("value", [i + 1] * len(me.vertices))
        me.materials.append(mat)
        obj = bpy.data.objects.new(f"marker{i}", me)
        obj.location = tuple(float(v) for v in c)
        scene.collection.objects.link(obj)
        objs.append(obj)
    return objs


def _centroids(intensity: Any) -> tuple[Any, Any]:
    """Intensity-weighted centroids (N, 2) and pixel counts of the 8-connected non-zero blobs."""
    import cv2
    import numpy as np

    n, labels = cv2.connectedComponents((intensity > 0).astype(np.uint8), connectivity=8)
    v, u = np.indices(intensity.shape)
    cents, sizes = [], []
    for k in range(1, n):
        sel = labels == k
        w = intensity[sel].astype(np.float64)
        cents.append([float((u[sel] * w).sum() / w.sum()), float((v[sel] * w).sum() / w.sum())])
        sizes.append(int(sel.sum()))
    return np.array(cents).reshape(-1, 2), np.array(sizes)


def _sphere_hit(ray: Any, centre: Any, radius: float) -> float:
    """Distance along unit ``ray`` from the origin to the sphere's near surface (nan: miss)."""
    b = float(ray @ centre)
    disc = b * b - float(centre @ centre) + radius * radius
    return b - math.sqrt(disc) if disc >= 0 else float("nan")


def run_marker_check(kind: str = "fisheye", seed: int = 0, size: int = 128, supersample: float = 2.0,
                     spp: int = 8) -> dict[str, Any]:
    """Render markers through a camera of ``kind`` and measure.

    ``kind``: "fisheye" (random paper-B Kannala-Brandt, 210 degrees, remapped from an equidistant
    render at ``supersample``), "pinhole" (random fx != fy, off-centre principal point, native) or
    "equidistant" (Cycles' own 200 degree equidistant fisheye, native).
    """
    import numpy as np

    from datagen.blender import compat
    from datagen.blender.render import render_camera, render_passes
    from datagen.blender.render_setup import new_camera, setup_cycles
    from datagen.core.camera_samplers import FisheyeSampler
    from datagen.core.cameras import Pinhole
    from datagen.core.geometry import invert_rigid, look_at_world_to_camera, transform_points
    from datagen.render.warp import EquidistantRender

    rng = np.random.default_rng(seed)
    if kind == "fisheye":
        model = FisheyeSampler(width=size, height=size, fov_deg=210.0).sample(rng)
    elif kind == "equidistant":  # what Cycles renders natively (no warp)
        model = EquidistantRender(size, 200.0).camera()
    elif kind == "pinhole":
        W, H = size, size - size // 8
        model = Pinhole(fx=0.85 * W * rng.uniform(0.95, 1.05), fy=0.70 * W * rng.uniform(0.95, 1.05),
                        cx=(W - 1) / 2 + rng.uniform(-0.08, 0.08) * W, cy=(H - 1) / 2 + rng.uniform(-0.08, 0.08) * H,
                        width=W, height=H)
    else:
        raise ValueError(kind)
    w2c = look_at_world_to_camera(rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3) + np.array([0.0, 5.0, 0.0]),
                                  roll=rng.uniform(-0.5, 0.5))
    lay = marker_layout(model, rng)
    centres = lay["centres"]
    objs = build_marker_scene(transform_points(invert_rigid(w2c), centres), lay["radii"])
    scene = __import__("bpy").context.scene
    setup_cycles(scene, samples=spp, denoise=False, seed=seed)
    cam = new_camera(scene)
    t0 = time.perf_counter()
    kw = {"passes": ("rgb", "depth", "mask", "parts", "material"), "ray_distance": True, "persons": objs,
          "keep_linear": True}
    if kind == "equidistant":
        res = render_passes(scene, cam, model, w2c, **kw)
    else:
        res = render_camera(scene, w2c, model, camera=cam, supersample=supersample, **kw)
    wall = time.perf_counter() - t0

    expected = np.asarray(model.project(centres))
    intensity = res["rgb_linear"].mean(axis=-1)
    cents, sizes = _centroids(intensity)
    # match blobs to markers (nearest, one to one)
    d = np.linalg.norm(cents[:, None, :] - expected[None, :, :], axis=-1) if len(cents) else np.zeros((0, 0))
    errors = np.full(len(centres), np.inf)
    matched_blobs = set()
    for j in range(len(centres)):
        if d.shape[0]:
            i = int(np.argmin(d[:, j]))
            errors[j] = d[i, j]
            matched_blobs.add(i)
    # depth, ray distance, indices at the pixel nearest to each marker's projection
    H, W = intensity.shape
    px = np.clip(np.rint(expected).astype(int), 0, [W - 1, H - 1])
    rays = np.asarray(model.unproject(px.astype(float)))
    hit = np.array([_sphere_hit(r / np.linalg.norm(r), c, rad) for r, c, rad in zip(rays, centres, lay["radii"],
                                                                                     strict=True)])
    z_hit = hit * rays[:, 2] / np.linalg.norm(rays, axis=1)
    depth_at = res["depth"][px[:, 1], px[:, 0]].astype(np.float64)
    dist_at = res["ray_distance"][px[:, 1], px[:, 0]].astype(np.float64)
    ids = np.arange(1, len(centres) + 1)
    # mask must be zero beyond each marker's reach
    v, u = np.indices((H, W))
    near = np.zeros((H, W), bool)
    for e, reach in zip(expected, lay["reach_px"], strict=True):
        near |= np.hypot(u - e[0], v - e[1]) <= reach + 1.5
    return {
        "version": list(compat.BLENDER_VERSION),
        "kind": kind,
        "seed": seed,
        "model": model.to_dict(),
        "render_camera": res["info"]["render_camera"],
        "n_markers": len(centres),
        "n_blobs": len(cents),
        "blob_sizes": sizes.tolist(),
        "matched_blobs": len(matched_blobs),
        "theta_deg": lay["theta_deg"].tolist(),
        "max_theta_deg": float(lay["theta_deg"].max()),
        "err_px": errors.tolist(),
        "err_mean_px": float(errors.mean()),
        "err_max_px": float(errors.max()),
        "radii": lay["radii"].tolist(),
        "z_centre": centres[:, 2].tolist(),
        "depth_at": depth_at.tolist(),
        "depth_vs_centre_z": (np.abs(depth_at - centres[:, 2]) / lay["radii"]).tolist(),  # in radii
        "depth_vs_hit_z": (np.abs(depth_at - z_hit) / lay["radii"]).tolist(),  # in radii
        "dist_vs_hit": (np.abs(dist_at - hit) / lay["radii"]).tolist(),
        "mask_at_markers": bool(res["mask"][px[:, 1], px[:, 0]].all()),
        "mask_outside": int((res["mask"] & ~near).sum()),
        "mask_pixels": int(res["mask"].sum()),
        "object_index_ok": bool((res["object_index"][px[:, 1], px[:, 0]] == ids).all()),
        "part_index_ok": bool((res["part_index"][px[:, 1], px[:, 0]] == ids).all()),
        "part_outside": int(((res["part_index"] > 0) & ~near).sum()),
        "material_index_ok": bool((res["material_index"][px[:, 1], px[:, 0]] == 7).all()),
        "rgb_dtype": str(res["rgb"].dtype),
        "rgb_at_markers_min": int(res["rgb"][px[:, 1], px[:, 0]].min()),
        "depth_background_inf": bool(np.isinf(res["depth"][~res["mask"]]).all()),
        "valid_fraction": float(res["valid"].mean()),
        "invalid_clean": bool((res["rgb"][~res["valid"]] == 0).all() and np.isinf(res["depth"][~res["valid"]]).all()),
        "shapes": {k: list(v.shape) for k, v in res.items() if hasattr(v, "shape")},
        "timings": res["timings"],
        "wall_s": wall,
    }


def assert_marker_check(out: dict[str, Any]) -> None:
    """The expectations every Blender version must meet."""
    import numpy as np

    tag = f"{out['kind']} seed {out['seed']} on {out['version']}"
    assert out["n_markers"] >= 10, (tag, out["n_markers"])
    if out["kind"] in ("fisheye", "equidistant"):
        assert out["max_theta_deg"] >= 95.0, (tag, out["max_theta_deg"])
    assert out["n_blobs"] == out["n_markers"] == out["matched_blobs"], (tag, out["n_blobs"], out["blob_sizes"])
    assert out["err_mean_px"] < MEAN_PX and out["err_max_px"] < MAX_PX, (tag, out["err_px"])
    assert max(out["depth_vs_centre_z"]) < 1.0, (tag, out["depth_vs_centre_z"])  # within the marker radius
    assert max(out["depth_vs_hit_z"]) < 0.05, (tag, out["depth_vs_hit_z"])  # the surface's z, to 5 % of r
    assert max(out["dist_vs_hit"]) < 0.05, (tag, out["dist_vs_hit"])
    assert out["mask_at_markers"] and out["mask_outside"] == 0, (tag, out["mask_outside"])
    assert out["object_index_ok"] and out["part_index_ok"] and out["part_outside"] == 0, tag
    assert out["material_index_ok"], tag
    assert out["rgb_dtype"] == "uint8" and out["rgb_at_markers_min"] > 200, (tag, out["rgb_at_markers_min"])
    assert out["depth_background_inf"] and out["invalid_clean"], tag
    W, H = out["model"]["width"], out["model"]["height"]
    for key in ("rgb", "depth", "ray_distance", "object_index", "mask", "part_index", "material_index", "valid"):
        assert out["shapes"][key][:2] == [H, W], (tag, key, out["shapes"][key])
    t = out["timings"]
    assert t["render_s"] > 0 and t["overhead_s"] >= 0 and abs(sum(t[k] for k in ("render_s", "label_render_s",
                                                                                  "overhead_s")) - t["total_s"]) < 1e-6
    assert np.isfinite(out["err_mean_px"])


def run_depth_check(spp: int = 1) -> dict[str, Any]:
    """Camera inside a rotated box: depth and ray distance of every pixel against the analytic ray-box hit.

    Holds the label contract to what each camera's Depth pass really is (Cycles: camera z for a
    perspective camera, ray distance for a panoramic one) and to the camera mappings, at every pixel
    centre: pinholes with fx != fy / off-centre principal points, portrait and landscape, Cycles'
    native equidistant fisheye (180 and 220 degrees) and a Kannala-Brandt lens through the remap.
    """
    import bpy
    import numpy as np
    from mathutils import Matrix

    from datagen.blender import compat
    from datagen.blender.render import render_camera, render_passes
    from datagen.blender.render_setup import new_camera, setup_cycles
    from datagen.core.cameras import KannalaBrandt, Pinhole
    from datagen.core.geometry import look_at_world_to_camera
    from datagen.render.warp import EquidistantRender

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.world = None
    half = np.array([3.0, 2.0, 2.5])
    centre = np.array([0.4, -0.3, 0.2])
    a = 0.3
    Rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    me = bpy.data.meshes.new("box")
    me.from_pydata((corners @ Rz.T + centre).tolist(), [], faces)
    box = bpy.data.objects.new("box", me)
    box.matrix_world = Matrix.Identity(4)
    scene.collection.objects.link(box)
    setup_cycles(scene, samples=spp, denoise=False, seed=0)
    w2c = look_at_world_to_camera([0.1, 0.2, 0.05], [1.0, 3.0, 0.8], roll=0.2)
    R, t = w2c[:3, :3], w2c[:3, 3]
    eye = -R.T @ t

    def hit(rays_cam: Any) -> Any:
        d = (rays_cam @ R) @ Rz  # camera -> world -> box frame
        o = (eye - centre) @ Rz
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.min(np.where(d != 0, (np.sign(d) * half - o) / d, np.inf), axis=-1)

    cases = {
        "pinhole_square_px": Pinhole(fx=60.0, fy=60.0, cx=27.2, cy=26.9, width=64, height=48),
        "pinhole_fy_gt_fx": Pinhole(fx=52.0, fy=71.0, cx=27.2, cy=26.9, width=64, height=48),
        "pinhole_fx_gt_fy": Pinhole(fx=75.0, fy=50.0, cx=35.2, cy=20.9, width=64, height=48),
        "pinhole_portrait": Pinhole(fx=45.0, fy=50.0, cx=22.2, cy=30.9, width=40, height=64),
        "equidistant_180": EquidistantRender(64, 180.0),
        "equidistant_220": EquidistantRender(64, 220.0),
        "kannala_brandt": KannalaBrandt(fx=20.0, fy=20.0, cx=33.0, cy=30.0, k=(0.04, -0.006), width=64, height=64,
                                        fov_deg=200.0),
    }
    cam = new_camera(scene)
    out: dict[str, Any] = {"version": list(compat.BLENDER_VERSION), "cases": {}}
    for name, model in cases.items():
        if isinstance(model, KannalaBrandt):
            res = render_camera(scene, w2c, model, camera=cam, supersample=2.0, passes=("depth",),
                                ray_distance=True)
            grid_model: Any = model
        else:
            res = render_passes(scene, cam, model, w2c, passes=("depth",), ray_distance=True)
            grid_model = model
        H, W = res["depth"].shape
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        ok = res["valid"].copy()
        rays = np.zeros((H, W, 3))
        rays[ok] = np.asarray(grid_model.unproject(np.stack([u[ok], v[ok]], -1)))
        theta = np.arctan2(np.hypot(rays[..., 0], rays[..., 1]), rays[..., 2])
        ok &= theta < getattr(grid_model, "max_theta", 2.0) - 0.02  # the outermost ring is half-covered
        dist = hit(rays[ok] / np.linalg.norm(rays[ok], axis=-1, keepdims=True))
        z = dist * rays[ok][:, 2] / np.linalg.norm(rays[ok], axis=-1)
        dz = np.abs(res["depth"][ok] - z) / np.maximum(np.abs(z), 0.05 * dist)
        dd = np.abs(res["ray_distance"][ok] - dist) / dist
        out["cases"][name] = {"pixels": int(ok.sum()), "z_rel_med": float(np.median(dz)), "z_rel_max": float(dz.max()),
                              "z_rel_p99": float(np.percentile(dz, 99)), "frac_above_1e-3": float((dd > 1e-3).mean()),
                              "dist_rel_med": float(np.median(dd)), "dist_rel_max": float(dd.max()),
                              "behind_image_plane": int((z < 0).sum()), "mean_depth_of_valid": float(dist.mean())}
    return out


def assert_depth_check(out: dict[str, Any]) -> None:
    """Depth (camera z) and ray distance agree with the analytic hit at every pixel centre."""
    for name, c in out["cases"].items():
        # native cameras: float32 precision; the remapped 64 px lens: bilinear interpolation across the
        # box's creases (measured 1.1e-2 at most, 1e-4 median, at supersample 2)
        tol_med, tol_max = (3e-4, 2.5e-2) if name == "kannala_brandt" else (5e-5, 5e-4)
        assert c["pixels"] > 1000, (name, c)
        assert c["z_rel_med"] < tol_med and c["z_rel_max"] < tol_max, (out["version"], name, c)
        assert c["dist_rel_med"] < tol_med and c["dist_rel_max"] < tol_max, (out["version"], name, c)
        if name in ("equidistant_220", "kannala_brandt"):
            assert c["behind_image_plane"] > 0, (name, c)  # z < 0 beyond 90 degrees is part of the check


def run_timing(size: int = 256, spp: int = 16, denoise: bool = True, supersample: float = 1.0,
               repeats: int = 2, seed: int = 3, persistent_data: bool = False) -> dict[str, Any]:
    """Render the mannequin on a floor (sun + grey world) at ``size`` x ``size``, pinhole and fisheye; timings."""
    import bpy
    import numpy as np

    from datagen.blender import compat
    from datagen.blender.mannequin import apply_appearance, build_mannequin
    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import new_camera, setup_cycles
    from datagen.core.camera_samplers import FisheyeSampler, PinholeSampler
    from datagen.core.geometry import look_at_world_to_camera

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    arm = build_mannequin("Mannequin", rng=seed)
    apply_appearance(arm, seed)
    world = bpy.data.worlds.new("grey")
    world.color = (0.05, 0.05, 0.05)
    scene.world = world
    floor = bpy.data.meshes.new("floor")
    floor.from_pydata([(-6, -6, 0), (6, -6, 0), (6, 6, 0), (-6, 6, 0)], [], [(0, 1, 2, 3)])
    scene.collection.objects.link(bpy.data.objects.new("floor", floor))
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 0.5
    sun.rotation_euler = (0.6, 0.2, 0.4)
    scene.collection.objects.link(sun)
    settings = setup_cycles(scene, samples=spp, denoise=denoise, seed=seed, persistent_data=persistent_data)
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {"version": list(compat.BLENDER_VERSION), "size": size, "spp": spp,
                           "denoise": settings["denoise"], "supersample": supersample, "settings": settings,
                           "runs": []}
    cams = {
        "pinhole": (PinholeSampler(width=size, height=size).sample(rng),
                    look_at_world_to_camera([0.4, -3.2, 1.1], [0.0, 0.0, 0.9])),
        "fisheye": (FisheyeSampler(width=size, height=size).sample(rng),
                    look_at_world_to_camera([0.2, -0.9, 1.2], [0.0, 0.0, 0.8])),
    }
    for kind, (model, w2c) in cams.items():
        cam = new_camera(scene, kind)
        for rep in range(repeats):
            res = render_camera(scene, w2c, model, camera=cam, supersample=supersample, persons=[arm])
            out["runs"].append({"kind": kind, "repeat": rep, **res["timings"],
                                "render_camera": res["info"]["render_camera"],
                                "mask_fraction": float(res["mask"].mean()),
                                "parts": sorted(int(p) for p in np.unique(res["part_index"]))})
    return out


if __name__ == "__main__":
    import argparse
    import json
    import sys

    # Blender 3.4 segfaults at exit when torch was imported (addon_utils.disable_all mistakes torch._ops,
    # whose __getattr__ answers any name, for an enabled add-on); nothing here needs torch.
    sys.modules.setdefault("torch", None)  # type: ignore[arg-type]
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--kinds", nargs="+", default=["pinhole", "fisheye"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--timing", action="store_true", help="measure mannequin render timings instead")
    parser.add_argument("--depth", action="store_true", help="also run the box depth check (last list entry)")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--supersample", type=float, default=1.0)
    parser.add_argument("--no-denoise", action="store_true")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--persistent", action="store_true", help="render.use_persistent_data")
    args = parser.parse_args(argv)
    if args.timing:
        result: Any = run_timing(args.size, args.spp, not args.no_denoise, args.supersample, args.repeats,
                                 persistent_data=args.persistent)
    else:
        result = [run_marker_check(k, s) for k in args.kinds for s in args.seeds]
        if args.depth:
            result.append(run_depth_check())
    with open(args.out, "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=1)
    if not args.timing:
        for r in result:
            (assert_depth_check if "cases" in r else assert_marker_check)(r)
