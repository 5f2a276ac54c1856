"""Render docs/sensor_effects_strip.png: one sample with each sensor effect alone (bpy 5.0 or 4.2).

    .venv/bin/python scripts/sensor_strip.py [--out docs/sensor_effects_strip.png] [--size 144]

One external_fisheye sample (seed 5, index 0) rendered once sharp and once with a 0.04 s shutter;
the tiles: ideal camera, +1 EV, white balance for 3500 K, vignetting 0.5, chromatic aberration
2 px (exaggerated to be visible at this size; presets use 0.2-1 px), noise (gain 2e-3, read 3e-3),
JPEG q 20 (presets 60-95), motion blur, and the preset's own draw for the sample.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv: list[str] | None = None) -> None:
    """Render and write the strip."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/sensor_effects_strip.png")
    parser.add_argument("--size", type=int, default=144)
    args = parser.parse_args(argv)
    import cv2
    import numpy as np

    from datagen.blender.motion_blur import render_with_motion_blur
    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import setup_cycles
    from datagen.blender.scene import SampleStage, camera_pose
    from datagen.core import cameras
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips
    from datagen.render.sensor import SensorParams, apply_sensor

    cfg = load_config("external_fisheye")
    cfg["render"].update(width=args.size, height=args.size, samples=32)
    cfg["motion"]["clips"] = ["mocap/cmu_bvh_mb/02_03.bvh"]  # run/jog
    plan = plan_sample(cfg, resolve_clips(cfg), 5, 0)
    stage = SampleStage()
    sample = stage.build(plan)
    setup_cycles(sample.scene, samples=32, denoise=True, seed=1)
    model = cameras.from_dict(plan["camera"])
    w2c = camera_pose(plan, sample)
    kw = {"camera": stage.camera("fisheye"), "persons": sample.meshes, "keep_linear": True,
          "supersample": float(cfg["render"]["supersample"])}
    sharp = render_camera(sample.scene, w2c, model, **kw)
    blur = render_with_motion_blur(sample.scene, w2c, model, armature=sample.armature, meshes=sample.meshes,
                                   result=sample.result, frame=sample.result_frame, shutter_s=0.04, **kw)
    drawn = SensorParams.from_dict(plan["sensor"]["params"])
    tiles = [
        ("ideal", sharp, SensorParams()),
        ("+1 EV", sharp, SensorParams(exposure_ev=1.0)),
        ("WB 3500 K", sharp, SensorParams(white_balance_k=3500.0)),
        ("vignetting", sharp, SensorParams(vignetting=0.5)),
        ("CA 2 px", sharp, SensorParams(chromatic_aberration_px=2.0)),
        ("noise", sharp, SensorParams(noise_gain=2e-3, read_noise=3e-3, seed=1)),
        ("JPEG q20", sharp, SensorParams(jpeg_quality=20)),
        ("blur 0.04 s", blur, SensorParams()),
        ("preset draw", blur if plan["sensor"]["shutter_s"] else sharp, drawn),
    ]
    images = []
    for name, out, params in tiles:
        img = apply_sensor(out["rgb_linear"], params, model, out["valid"])[..., ::-1].copy()
        cv2.putText(img, name, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
        images.append(img)
    ys, xs = np.nonzero(sharp["mask"])  # the last tile: the sharp and the blurred body, zoomed
    h = max(ys.ptp(), xs.ptp()) // 2 + 4
    cy, cx = int(ys.mean()), int(xs.mean())
    crops = [im[max(cy - h, 0):cy + h, max(cx - h, 0):cx + h] for im in (images[0], images[7])]
    zoom = np.hstack([cv2.resize(c, (args.size // 2, args.size), interpolation=cv2.INTER_NEAREST) for c in crops])
    cv2.putText(zoom, "sharp | blur", (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    strip = np.vstack([np.hstack(images[:5]), np.hstack([*images[5:], zoom])])
    cv2.imwrite(args.out, strip, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(args.out, strip.shape, Path(args.out).stat().st_size, "bytes; preset draw:", drawn, plan["sensor"])


if __name__ == "__main__":
    main()
