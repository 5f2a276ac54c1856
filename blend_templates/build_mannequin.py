"""Build the procedural mannequin template and save it as a .blend file.

Runs in Blender or with a bpy wheel::

    blender -b --python blend_templates/build_mannequin.py -- --out FILE.blend [--height H] [--seed S]
    .venv/bin/python blend_templates/build_mannequin.py --out FILE.blend [--height H] [--seed S]

The scene is emptied first (factory settings, no objects), then
:func:`datagen.blender.mannequin.build_mannequin` adds the armature
``--name`` (default ``Mannequin``) and its skinned mesh. ``--seed`` varies the
proportions and also draws the appearance (skin tone, clothing colours); without
it the average body with the default colours is built. No .blend is committed:
templates are built with this script.

Debian's Blender runs the system Python, which has no numpy; the script then
uses the project's ``.venv`` site-packages (same Python minor version), and any
failure exits non-zero (:mod:`datagen.blender.bootstrap`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the script's arguments (those after ``--`` when run by Blender)."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser(prog="build_mannequin.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="the .blend file to write")
    parser.add_argument("--height", type=float, default=1.75, help="standing height in metres (1.4 to 2.1)")
    parser.add_argument("--seed", type=int, default=None, help="vary proportions and appearance from this seed")
    parser.add_argument("--name", default="Mannequin", help="name of the armature object")
    parser.add_argument("--detail", type=float, default=1.0, help="mesh resolution multiplier")
    return parser.parse_args(list(argv))


def main(argv: Sequence[str] | None = None) -> Path:
    """Build the mannequin in an empty scene and save it to ``--out``; returns the written path."""
    args = parse_args(argv)
    import bpy

    from datagen.blender.mannequin import apply_appearance, build_mannequin
    from datagen.bodies.bone_map import BONE_MAP_PROP

    out = args.out.expanduser().resolve()
    if out.suffix != ".blend":
        raise SystemExit(f"--out must name a .blend file, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = build_mannequin(args.name, height=args.height, rng=args.seed, detail=args.detail)
    arm[BONE_MAP_PROP] = "mannequin"  # as datagen.blender.bodies.build_body marks it: retargeting finds its map
    if args.seed is not None:
        apply_appearance(arm, args.seed)
    bpy.ops.wm.save_as_mainfile(filepath=str(out), check_existing=False)
    print(f"build_mannequin: wrote {out} ({args.name}, height {args.height} m, seed {args.seed})")
    return out


if __name__ == "__main__":
    sys.path.insert(0, str(REPO_ROOT))
    from datagen.blender.bootstrap import run_entry  # finds the project's .venv; failures exit non-zero

    run_entry(main)
