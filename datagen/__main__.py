"""``python -m datagen`` and ``blender -b --python datagen/__main__.py -- ...``: dataset generation.

The command line is :mod:`datagen.cli.generate` (its docstring lists the arguments and exit
statuses). This file stays a plain script so that a Blender binary can run it: the standard
library only until :mod:`datagen.blender.bootstrap` has found the project's environment.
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
