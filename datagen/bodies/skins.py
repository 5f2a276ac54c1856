"""MakeHuman skin materials (``.mhmat``) for the hm08 base mesh (bpy-free).

A skin is a folder ``bodies/makehuman/skins/NAME/`` holding ``NAME.mhmat``: MakeHuman's
material text format, one ``key value...`` per line, ``#`` comments. What PoseSynth uses:
``name``, ``diffuseColor`` (linear RGB multiplier of the texture), ``diffuseTexture`` (a path
relative to the .mhmat file) and the ``tag`` lines (e.g. young, asian, male). The textures map
through the base mesh's UVs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from datagen.bodies.assets import BodyAssetError
from datagen.core.paths import data_dir as default_data_dir

#: Skins folder, relative to the data directory.
SKINS_DIR = "bodies/makehuman/skins"


@dataclass(frozen=True)
class Skin:
    """A MakeHuman skin: ``name`` (its folder's), ``diffuse_texture`` (an existing image file), ``diffuse_color``
    (RGB multiplier, linear) and its ``tags``."""

    name: str
    diffuse_texture: Path
    diffuse_color: tuple[float, float, float]
    tags: tuple[str, ...]


def read_mhmat(path: str | Path) -> Skin:
    """Read a skin ``.mhmat``; BodyAssetError naming the file and the field when it is unusable."""
    path = Path(path)
    fields: dict[str, str] = {}
    tags: list[str] = []
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise BodyAssetError(f"{path}: cannot read the skin material ({exc.strerror or exc})") from None
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, _, value = line.partition(" ")
        if key == "tag":
            tags.append(value.strip().lower())
        else:
            fields.setdefault(key, value.strip())
    if "diffuseTexture" not in fields:
        raise BodyAssetError(f"{path}: no 'diffuseTexture' line (a skin needs its texture)")
    texture = (path.parent / fields["diffuseTexture"]).resolve()
    if not texture.is_file():
        raise BodyAssetError(f"{path}: diffuseTexture {fields['diffuseTexture']!r} not found ({texture})")
    try:
        colour = tuple(float(v) for v in fields.get("diffuseColor", "1 1 1").split())
    except ValueError:
        raise BodyAssetError(f"{path}: diffuseColor {fields['diffuseColor']!r} is not three numbers") from None
    if len(colour) != 3:
        raise BodyAssetError(f"{path}: diffuseColor {fields['diffuseColor']!r} is not three numbers")
    return Skin(path.parent.name or fields.get("name", path.stem), texture, (colour[0], colour[1], colour[2]),
                tuple(t for t in tags if t != "makehuman™"))


def list_skins(data_dir: str | Path | None = None) -> list[Skin]:
    """Every skin under ``bodies/makehuman/skins/*/`` (sorted by folder; [] when there are none)."""
    root = Path(data_dir).expanduser().resolve() if data_dir is not None else default_data_dir()
    folder = root / SKINS_DIR
    return [read_mhmat(p) for p in sorted(folder.glob("*/*.mhmat"))]


__all__ = ["SKINS_DIR", "Skin", "list_skins", "read_mhmat"]
