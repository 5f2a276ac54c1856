"""Build the installable PoseSynth add-on zip (Blender 4.2+ extension and legacy add-on in one).

    python addon/build.py --out dist/

writes ``dist/posesynth-VERSION.zip`` holding one folder ``posesynth/``: the add-on's files
(``__init__.py``, its modules, ``blender_manifest.toml``, ``README.md``) and a copy of the
``datagen`` package (every ``.py``, and the skeleton / bone-map JSON, skeleton README and preset
TOML files it reads). No data files (mocap, bodies: the data directory), no tests, no caches,
not this script. Blender accepts a manifest in a single top-level folder of the zip, and the
legacy installer wants exactly that folder, so the same zip installs both ways.

bpy-free (any Python 3.11): the version in the manifest must equal ``datagen.__version__``.
"""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
import zipfile
from collections.abc import Iterator
from pathlib import Path

ADDON_DIR = Path(__file__).resolve().parent
REPO_ROOT = ADDON_DIR.parent
#: Name of the folder inside the zip (= the legacy add-on module name and the extension id).
PACKAGE = "posesynth"
#: Add-on files shipped (this script and caches are not).
ADDON_FILES = ("__init__.py", "preferences.py", "properties.py", "operators.py", "panels.py",
               "blender_manifest.toml", "README.md")
#: Non-Python data files of datagen (globs relative to datagen/), as in pyproject's package-data.
DATAGEN_DATA = ("mocap/*.json", "mocap/skeletons/*.json", "mocap/skeletons/*.md", "bodies/bone_maps/*.json",
                "dataset/*.json", "dataset/presets/*.toml")


def manifest_version() -> str:
    """The ``version`` of ``addon/blender_manifest.toml``."""
    return str(tomllib.loads((ADDON_DIR / "blender_manifest.toml").read_text(encoding="utf-8"))["version"])


def datagen_version() -> str:
    """``datagen.__version__`` read from its source (not imported: datagen's imports need numpy)."""
    text = (REPO_ROOT / "datagen" / "__init__.py").read_text(encoding="utf-8")
    match = re.search(r'^__version__\s*=\s*"([^"]+)"', text, re.M)
    if match is None:
        raise SystemExit("datagen/__init__.py has no __version__")
    return match.group(1)


def package_files() -> Iterator[tuple[Path, str]]:
    """(source file, name in the zip) of everything shipped, in a stable order."""
    for name in ADDON_FILES:
        yield ADDON_DIR / name, f"{PACKAGE}/{name}"
    src = REPO_ROOT / "datagen"
    files = {p for p in src.rglob("*.py") if "__pycache__" not in p.parts}
    for pattern in DATAGEN_DATA:
        files.update(src.glob(pattern))
    for path in sorted(files):
        yield path, f"{PACKAGE}/datagen/{path.relative_to(src).as_posix()}"


def build(out_dir: str | Path) -> Path:
    """Write ``OUT/posesynth-VERSION.zip``; return its path."""
    version = manifest_version()
    if version != datagen_version():
        raise SystemExit(f"addon/blender_manifest.toml version {version} != datagen.__version__ "
                         f"{datagen_version()}; bump both")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{PACKAGE}-{version}.zip"
    tmp = target.with_name(f".{target.name}.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for src, name in package_files():
            info = zipfile.ZipInfo(name, date_time=(2024, 1, 1, 0, 0, 0))  # reproducible archives
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, src.read_bytes())
    tmp.replace(target)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python addon/build.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "dist", help="output folder (default: dist/)")
    args = parser.parse_args(argv)
    path = build(args.out)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
