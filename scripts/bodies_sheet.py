#!/usr/bin/env python3
"""Contact sheets of random dataset bodies: the same N bodies in T-pose and in motion.

Usage::

    .venv/bin/python scripts/bodies_sheet.py [--n 16] [--seed 7] [--kinds makehuman]
        [--out-tpose docs/bodies_tpose_sheet.png] [--out-motion docs/bodies_motion_sheet.png]
    blender -b --python scripts/bodies_sheet.py -- [same options]

Each body is what a dataset sample of the ``external_pinhole`` preset would draw with ``--seed``
(``datagen.dataset.sampling.plan_sample``: kind, MakeHuman macro shape, skin, clothes, height, take
and frame), built on one :class:`datagen.blender.scene.SampleStage` like the dataset worker does.
The T-pose tile shows it from the front (the bone map's ``rest_pose``; 3.3 m away, camera at
1.0 m height, 0 degrees elevation); the motion tile shows the planned frame of the planned take
from the plan's azimuth, 3.6 m from the pelvis. Tiles are pinhole renders (f = 1.1 x the tile
height in pixels), 32 spp with OIDN, under a fixed grey world and two lights so that the bodies
compare; captions name kind, gender / age / weight, skin and clothes (tile 1) and the take (tile 2).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

#: Fixed lighting of every tile: world strength, and the two point lights (azimuth deg, elevation deg, W).
WORLD_STRENGTH = 0.35
LIGHTS = ((-35.0, 40.0, 900.0), (140.0, 30.0, 500.0))


def _shape_text(body: dict[str, Any]) -> str:
    from datagen.bodies.mh_shape import MacroShape

    if not body.get("shape"):
        return body["kind"]
    s = MacroShape.from_dict(body["shape"])
    sex = "male" if s.gender >= 0.5 else "female"
    return f"{sex} {s.age_years:.0f}y w{s.weight:.2f} m{s.muscle:.2f}"


def _plans(n: int, seed: int, kinds: list[str]) -> list[dict[str, Any]]:
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config("external_pinhole_plain")  # the external_pinhole draws, with the procedural world
    cfg["body"]["kinds"] = kinds
    clips = resolve_clips(cfg)
    return [plan_sample(cfg, clips, seed, i) for i in range(n)]


def _tile(stage: Any, sample: Any, T: np.ndarray, width: int, height: int, lines: list[str]) -> np.ndarray:
    """Render the stage's current scene from world-to-camera ``T``; BGR uint8 with the caption lines."""
    import cv2

    from datagen.blender.render import render_camera
    from datagen.core.cameras import Pinhole

    f = 1.1 * height
    cam = Pinhole(fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2, width=width, height=height)
    out = render_camera(sample.scene, T, cam, camera=stage.camera("pinhole"), persons=sample.meshes,
                        passes=("rgb",))
    img = np.ascontiguousarray(out["rgb"][:, :, ::-1])
    for k, line in enumerate(lines):
        y = 11 + 11 * k
        cv2.putText(img, line, (3, y), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 0, 0), 2, cv2.LINE_AA)
        cv2.putText(img, line, (3, y), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _grid(tiles: list[np.ndarray], columns: int) -> np.ndarray:
    h, w = tiles[0].shape[:2]
    rows = math.ceil(len(tiles) / columns)
    sheet = np.full((rows * h, columns * w, 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = t
    return sheet


def render_sheets(n: int, seed: int, kinds: list[str], width: int = 160,
                  height: int = 240) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """The T-pose and motion sheets (BGR uint8) of ``n`` planned bodies, and what each tile shows."""
    import bpy

    from datagen.blender import bodies
    from datagen.blender.render_setup import setup_cycles
    from datagen.blender.scene import SampleStage
    from datagen.dataset.rigs import external_camera

    plans = _plans(n, seed, kinds)
    stage = SampleStage()
    background = {"ambient": WORLD_STRENGTH, "floor": True, "hue": 0.58, "saturation": 0.08, "value": 0.75,
                  "noise_scale": 4.0}
    lights = [{"power_w": w, "distance_m": 4.0, "azimuth": math.radians(az - 90.0), "elevation": math.radians(el),
               "colour_temperature_k": 5500.0} for az, el, w in LIGHTS]
    front = np.array([0.0, -1.0, 0.0])
    tpose, motion, shown = [], [], []
    for plan in plans:
        plan = {**plan, "background": background, "lights": lights}
        sample = stage.build(plan)
        setup_cycles(sample.scene, samples=32, denoise=True, seed=0, denoise_prefilter="FAST")
        body = plan["body"]
        app = sample.appearance
        info = [_shape_text(body), f"skin {app.get('skin') or '-'}",
                ", ".join(c.replace("suit0", "suit ") for c in body.get("clothes") or []) or "no clothes"]
        pelvis = sample.joints_world[sample.joint_names.index("pelvis")]
        T = external_camera(pelvis, front, float(plan["pose"]["azimuth"]), math.radians(8.0), 3.6, 0.0)
        motion.append(_tile(stage, sample, T, width, height, [Path(plan["clip"]).stem, f"frame {plan['frame']}"]))
        bodies.apply_tpose(sample.armature)
        arm = sample.armature
        arm.pose.bones[str(bodies.bone_map_of(arm).root)].location = (0.0, 0.0, 0.0)
        bpy.context.view_layer.update()
        T = external_camera(np.array([0.0, 0.0, 0.95]), front, 0.0, 0.0, 3.3, 0.0)
        tpose.append(_tile(stage, sample, T, width, height, info))
        shown.append({"clip": plan["clip"], "frame": plan["frame"], **{k: body.get(k) for k in ("kind", "shape",
                                                                                              "clothes")},
                      "skin": app.get("skin")})
    columns = min(n, 8)
    return _grid(tpose, columns), _grid(motion, columns), shown


def main(argv: list[str] | None = None) -> int:
    """Render both sheets and write them."""
    import cv2

    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--kinds", nargs="+", default=["makehuman"], help="body.kinds to draw from")
    ap.add_argument("--out-tpose", type=Path, default=Path("docs/bodies_tpose_sheet.png"))
    ap.add_argument("--out-motion", type=Path, default=Path("docs/bodies_motion_sheet.png"))
    args = ap.parse_args(argv)
    tpose, motion, shown = render_sheets(args.n, args.seed, args.kinds)
    for path, img in ((args.out_tpose, tpose), (args.out_motion, motion)):
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"wrote {path}")
    for i, s in enumerate(shown):
        print(i, s["kind"], Path(s["clip"]).stem, s["frame"], s["skin"], s["clothes"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
