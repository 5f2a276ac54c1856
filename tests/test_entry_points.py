"""Every public entry point answers ``-h`` as a user types it (subprocess, clean environment).

The ``python -m`` names are the documented ones (README, docs); several of them are kept as
aliases after their module moved (``datagen.ENTRY_ALIASES``), so this pins that the old names
still run and still print their own ``prog`` name.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: ``python -m`` arguments -> text the help starts with (the usage line, naming the public ``prog``).
ENTRY_POINTS = {
    "datagen": "usage: python -m datagen ",
    "datagen.mocap": "usage: python -m datagen.mocap ",
    "datagen.mocap info": "usage: python -m datagen.mocap info ",
    "datagen.retarget": "usage: python -m datagen.retarget ",
    "datagen.retarget report": "usage: python -m datagen.retarget report ",
    "datagen.retarget sheet": "usage: python -m datagen.retarget sheet ",
    "datagen.contact_sheet": "usage: python -m datagen.contact_sheet ",
    "datagen.coco": "usage: python -m datagen.coco ",
    "datagen.demo": "usage: python -m datagen.demo ",
    "demo": "usage: python -m datagen.demo ",
    "datagen.data": "usage: python -m datagen.data ",
    "datagen.data fetch": "usage: python -m datagen.data fetch ",
    "datagen.data where": "usage: python -m datagen.data where ",
    "datagen.data verify": "usage: python -m datagen.data verify ",
    "pipeline": "``python -m pipeline {train,evaluate,estimate}",
    "pipeline.fisheye.experiment": "usage: python -m pipeline.fisheye.experiment ",
    "pipeline.selfocc.photos": "usage: python -m pipeline.selfocc.photos ",
    "pipeline.selfocc.pck_report": "usage: python -m pipeline.selfocc.pck_report ",
    "pipeline.selfocc.part_detector": "usage: python -m pipeline.selfocc.part_detector ",
}


def clean_env() -> dict[str, str]:
    """The environment of a user's shell: no PYTHONPATH, no virtualenv activated."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}


@pytest.mark.parametrize("entry", sorted(ENTRY_POINTS))
def test_entry_point_help(entry: str) -> None:
    proc = subprocess.run([sys.executable, "-m", *entry.split(), "-h"], cwd=ROOT, env=clean_env(),
                          capture_output=True, text=True, timeout=180, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith(ENTRY_POINTS[entry]), proc.stdout[:300]
