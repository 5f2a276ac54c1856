"""Build the built-in environment scenes (a room, an outdoor ground) and save each as a .blend file.

Runs in Blender or with a bpy wheel::

    blender -b --python blend_templates/build_environments.py -- --out DIR [--names room outdoor]
    .venv/bin/python blend_templates/build_environments.py --out DIR [--names room]

Writes ``DIR/<name>.blend`` for each name: a scene (factory settings, no camera) holding what
:func:`datagen.blender.environment_builders.build_environment` makes, linked in a collection
``PoseSynthEnv_<name>``: the floor, walls or ground, furniture and lights as separate objects, and
the mesh ``PoseSynthPlacementArea`` (faces on the floor where a body may stand, hidden in renders);
metres, Z up, floor at z = 0 (docs/environments.md). The same every run. The generator builds and
caches these itself when a config says ``scene.blend = "room"``; a file built here is for opening in
Blender, or for editing and naming in ``scene.blend`` as your own. No .blend is committed.

Debian's Blender runs the system Python, which has no numpy; the script then uses the project's
``.venv`` site-packages (same Python minor version), and any failure exits non-zero
(:mod:`datagen.blender.bootstrap`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the script's arguments (those after ``--`` when run by Blender)."""
    from datagen.dataset.environments import BUILTIN_ENVIRONMENTS

    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser(prog="build_environments.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="folder for the <name>.blend files")
    parser.add_argument("--names", nargs="+", default=list(BUILTIN_ENVIRONMENTS), choices=BUILTIN_ENVIRONMENTS,
                        help=f"environments to build (default: {' '.join(BUILTIN_ENVIRONMENTS)})")
    return parser.parse_args(list(argv))


def main(argv: Sequence[str] | None = None) -> list[Path]:
    """Build each environment in an empty scene and save ``OUT/<name>.blend``; returns the written paths."""
    args = parse_args(argv)
    import bpy

    from datagen.blender.environment_builders import build_environment

    out_dir = args.out.expanduser().resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name in args.names:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        coll = build_environment(name)
        bpy.context.scene.collection.children.link(coll)
        path = out_dir / f"{name}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
        print(f"build_environments.py: {name}: {len(coll.all_objects)} objects -> {path}")
        written.append(path)
    return written


if __name__ == "__main__":
    sys.path.insert(0, str(REPO_ROOT))
    from datagen.blender.bootstrap import run_entry  # finds the project's .venv; failures exit non-zero

    run_entry(main)
