"""Helpers for the dataset-generation tests (small, fast configs)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from datagen.core.paths import REPO_ROOT
from datagen.dataset.config import PRESET_DIR

CHECKER = REPO_ROOT.parent / "shared" / "tools" / "check_dataset.py"
PRESETS = ("external_pinhole", "external_fisheye", "egocentric_fisheye", "external_pinhole_room",
           "external_pinhole_plain")

SMALL = """
[render]
width = 64
height = 64
samples = 4
denoise = false
supersample = 1.0

[motion]
clips = ["mocap/cmu_bvh_mb/02_01.bvh", "mocap/cmu_asfamc/35_01.amc", "mocap/cmu_bvh_daz/salsa_10.bvh"]
"""


def small_config(tmp: Path, preset: str, sensor: str = "off") -> Path:
    """The preset with a tiny render size and three clips (one per mocap format).

    ``sensor``: ``"off"`` drops the preset's [sensor] section (the ideal camera), ``"preset"`` keeps it,
    ``"all"`` keeps its ranges with every effect's probability 1 (motion blur included)."""
    text = (PRESET_DIR / f"{preset}.toml").read_text()
    # drop the preset's [render] section; SMALL supplies it
    lines, skip, section = [], False, ""
    for line in text.splitlines():
        if line.startswith("["):
            section = line.split("]")[0].strip("[ ")
            skip = section == "render" or (section == "sensor" and sensor == "off")
        if section == "sensor" and sensor == "all" and line.split("=")[0].strip().endswith("_p"):
            line = line.split("=")[0] + "= 1.0"
        if not skip:
            lines.append(line)
    path = tmp / f"{preset}_small.toml"
    path.write_text(SMALL + "\n" + "\n".join(lines) + "\n")
    return path


def run_checker(out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(CHECKER), str(out)], capture_output=True, text=True, timeout=300,
                          check=False)


def labels(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "labels").glob("*.json"))}
