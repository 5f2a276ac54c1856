"""Build the asset bodies (MakeHuman, Quaternius) from the data directory and save each as a .blend file.

Runs in Blender or with a bpy wheel::

    blender -b --python blend_templates/build_bodies.py -- --out DIR [--kinds makehuman quaternius] [--data-dir D]
    .venv/bin/python blend_templates/build_bodies.py --out DIR [--kinds ...] [--data-dir D]

Writes ``DIR/<kind>.blend`` for each kind: an empty scene (factory settings, no
objects) holding what :func:`datagen.blender.bodies.build_body` makes (the
armature and its skinned meshes, frames as documented in ``docs/bodies.md``).
The asset files are read from ``--data-dir`` (default
:func:`datagen.core.paths.data_dir`: ``$POSESYNTH_DATA_DIR`` or ``../shared/data``)
and are never copied; no .blend is committed: bodies are built with this script
at set-up time or when needed.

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

#: Kinds built by default (the asset bodies; the mannequin has its own build_mannequin.py).
DEFAULT_KINDS = ("makehuman", "quaternius")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the script's arguments (those after ``--`` when run by Blender)."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser(prog="build_bodies.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="folder for the <kind>.blend files")
    parser.add_argument("--kinds", nargs="+", default=list(DEFAULT_KINDS),
                        help=f"body kinds to build (default: {' '.join(DEFAULT_KINDS)})")
    parser.add_argument("--data-dir", type=Path, default=None, help="data directory with the asset files")
    return parser.parse_args(list(argv))


def main(argv: Sequence[str] | None = None) -> list[Path]:
    """Build each kind in an empty scene and save ``OUT/<kind>.blend``; returns the written paths."""
    args = parse_args(argv)
    import bpy

    from datagen.blender.bodies import body_kinds, build_body

    unknown = [k for k in args.kinds if k not in body_kinds()]
    if unknown:
        raise SystemExit(f"unknown body kinds {unknown}; known: {body_kinds()}")
    out_dir = args.out.expanduser().resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for kind in args.kinds:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        arm = build_body(kind, data_dir=args.data_dir)
        path = out_dir / f"{kind}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
        print(f"build_bodies.py: {kind}: {arm.name} ({arm.get('posesynth_height', 0.0):.3f} m) -> {path}")
        written.append(path)
    return written


if __name__ == "__main__":
    sys.path.insert(0, str(REPO_ROOT))
    from datagen.blender.bootstrap import run_entry  # finds the project's .venv; failures exit non-zero

    run_entry(main)
