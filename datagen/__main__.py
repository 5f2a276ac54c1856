"""PoseSynth dataset generation CLI.

    python -m datagen --config FILE|PRESET --out DIR --num N --seed S [--shard I/N] [--backend local|ray]
    blender -b --python datagen/__main__.py -- --config ... (the same arguments, after "--")

Presets: external_pinhole, external_fisheye, egocentric_fisheye (datagen/dataset/presets/*.toml).
Rerunning the same command after a kill completes the set; the same seed gives the same
samples however the work is sharded. Exit status 0 on success, 2 on bad input (or, inside
a Blender binary, when no project environment matches its Python), 1 when rendering or
anything else failed — also inside Blender without ``--python-exit-code``
(:mod:`datagen.blender.bootstrap`).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: `blender -b --python datagen/__main__.py -- ...`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from datagen.blender.bootstrap import run_entry


def main(argv: list[str] | None = None) -> int:
    """:func:`datagen.cli.generate.main`, imported only once the bootstrap has found the environment."""
    from datagen.cli.generate import main as generate_main

    return generate_main(argv)


if __name__ == "__main__":
    # Finds the project's environment inside a Blender binary; any failure exits non-zero
    # (SystemExit from --python becomes Blender's exit status).
    run_entry(main)
