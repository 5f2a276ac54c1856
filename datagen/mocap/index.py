"""CMU take ids, descriptions and motion categories (bpy-free).

* A **take** is one CMU capture, ``SS_TT`` (subject, trial), whatever file holds it:
  ``02_01.bvh`` (cgspeed MB), ``07_05-walk.amc`` and ``06/06_12.amc`` (ASF/AMC) are takes
  ``02_01``, ``07_05``, ``06_12``; a file without such a prefix (``salsa_10.bvh``) is its own take.
* **Descriptions** come from the CMU index (``mocap/cmu-mocap-index.csv`` in the data directory,
  columns MOTION, DESCRIPTION, SUBJECT).
* **Categories** (``datagen/mocap/categories.json``): a take is in a category when a word of its
  description (or of its file name, for files the index does not list) starts with one of the
  category's keywords; a take in none is ``other``.
"""

from __future__ import annotations

import csv
import json
import re
from functools import lru_cache
from pathlib import Path

from datagen.core.paths import data_dir
from datagen.mocap.errors import MocapError

#: The CMU index, relative to the data directory.
INDEX_FILE = "mocap/cmu-mocap-index.csv"
#: Category keyword table.
CATEGORIES_FILE = Path(__file__).resolve().parent / "categories.json"
#: The category of a take that matches no keyword.
OTHER = "other"

_TAKE = re.compile(r"^(\d+_\d+)(?:$|[^0-9])")
_WORD = re.compile(r"[a-z]+")


def take_id(path: str | Path) -> str:
    """The take a motion file holds: ``SS_TT`` from the file name, else the file's stem."""
    stem = Path(path).stem
    m = _TAKE.match(stem)
    return m.group(1) if m else stem


@lru_cache(maxsize=4)
def read_index(path: str | Path | None = None) -> dict[str, str]:
    """Take id -> description from the CMU index CSV ({} when the file does not exist).

    Raises MocapError naming the file when it exists but has no ``MOTION,DESCRIPTION`` header.
    """
    path = Path(path) if path is not None else data_dir() / INDEX_FILE
    if not path.is_file():
        return {}
    out: dict[str, str] = {}
    header = False
    with open(path, newline="", encoding="utf-8", errors="replace") as f:
        for row in csv.reader(f):
            if not header:
                header = len(row) >= 2 and row[0].strip().upper() == "MOTION"
                continue
            if len(row) >= 2 and _TAKE.match(row[0].strip()):
                out[row[0].strip()] = row[1].strip()
    if not header:
        raise MocapError(f"{path}: no 'MOTION,DESCRIPTION' header row (not the CMU index?)")
    return out


@lru_cache(maxsize=1)
def category_keywords() -> dict[str, tuple[str, ...]]:
    """Category name -> keyword prefixes (``categories.json``), in file order."""
    table = json.loads(CATEGORIES_FILE.read_text(encoding="utf-8"))
    return {k: tuple(v) for k, v in table.items() if not k.startswith("_")}


def category_names() -> list[str]:
    """Every category, ``other`` last."""
    return [*category_keywords(), OTHER]


def categories_of(text: str) -> list[str]:
    """The categories a description (or file name) falls in; ``["other"]`` when none."""
    words = _WORD.findall(text.lower())
    found = [name for name, keys in category_keywords().items() if any(w.startswith(k) for w in words for k in keys)]
    return found or [OTHER]


def take_categories(path: str | Path, index: dict[str, str] | None = None) -> list[str]:
    """The categories of the take in motion file ``path``: its index description, else its file name."""
    index = read_index() if index is None else index
    tid = take_id(path)
    return categories_of(index.get(tid) or Path(path).stem.replace("_", " "))


__all__ = ["INDEX_FILE", "OTHER", "categories_of", "category_keywords", "category_names", "read_index",
           "take_categories", "take_id"]
