"""MakeHuman shape variation from the macro targets (bpy-free, numpy).

A MakeHuman body's shape is set by a handful of *macro* values, each in 0..1
(:class:`MacroShape`). Each macro value is turned into weights of its named
poles (e.g. weight 0.25 -> ``minweight`` 0.5, ``averageweight`` 0.5), and every
target file of the macro family (``bodies/makehuman/targets/macrodetails/``,
CC0, from MPFB2) gets the product of the weights of the poles in its name.
The weighted sum of the targets' vertex offsets, added to ``base.obj``, is the
shaped mesh (:func:`shaped_vertices`). That is MakeHuman 1.x's macro system
(``human.py`` ``_set*Vals`` and the macro modifiers), written here afresh:

============ ================================ ==============================================
macro        poles                            weights (value v)
============ ================================ ==============================================
gender       female, male                     1 - v, v
age          baby, child, young, old          v < 0.1875: baby 1 - v/0.1875, child v/0.1875;
                                              v < 0.5: child 1 - y, young y = (v - 0.1875)/0.3125;
                                              else young 2 - 2v, old 2v - 1
muscle       minmuscle, averagemuscle,        min max(0, 1 - 2v), max max(0, 2v - 1),
             maxmuscle                        average 1 - min - max
weight       minweight, averageweight,        as muscle
             maxweight
height       minheight, maxheight             max(0, 1 - 2v), max(0, 2v - 1) (average: no target)
proportions  uncommonproportions,             max(0, 1 - 2v), max(0, 2v - 1) (regular: no target)
             idealproportions
ethnic       african, asian, caucasian        the shares, normalised to sum 1
============ ================================ ==============================================

Target families (file names relative to the macrodetails folder) and their weights:

* ``{ethnic}-{gender}-{age}.target.gz``: ethnic x gender x age (sums to 1);
* ``universal-{gender}-{age}-{muscle}-{weight}.target.gz``: gender x age x muscle x weight (sums to 1);
* ``height/{gender}-{age}-{muscle}-{weight}-{min|max}height.target.gz``: the same times the height pole;
* ``proportions/{gender}-{age}-{muscle}-{weight}-{uncommon|ideal}proportions.target.gz``: the same times
  the proportions pole (MakeHuman has no baby proportions targets: their weight is dropped).

Only targets with a non-zero weight are read, each file once per process (an LRU cache on the
path; :func:`read_target` returns a file's sparse indices and offsets).
A target file is gzip text, lines ``vertex_index dx dy dz`` in ``base.obj``'s frame (decimetres,
Y up, front +Z); lines starting with ``#`` are comments.

The joint cubes (vertex groups ``joint-*``) are part of the base mesh and the targets move them
with the body, so placing the bones at the cube centroids of the shaped mesh re-fits the
skeleton to the shape (:func:`datagen.bodies.makehuman.load_makehuman` with ``shape=``).
"""

from __future__ import annotations

import gzip
import itertools
import math
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from datagen.bodies.assets import BodyAssetError, asset_path
from datagen.bodies.obj import read_obj

#: The macro targets, relative to the data directory.
MACRO_DIR = "bodies/makehuman/targets/macrodetails"
#: ``base.obj`` (the mesh the targets apply to), relative to the data directory.
BASE_MESH = "bodies/makehuman/base.obj"
#: Vertices of the hm08 base mesh (body, helpers and joint cubes).
NUM_BASE_VERTICES = 19158

#: MakeHuman's age scale: age value 0 = 1 year, 0.1875 = 10 years, 0.5 = 25 years, 1 = 90 years
#: (piecewise linear in between, ``human.py`` getAgeYears).
MIN_AGE_YEARS, MID_AGE_YEARS, MAX_AGE_YEARS = 1.0, 25.0, 90.0
_CHILD_AGE, _YOUNG_AGE = 0.1875, 0.5

ETHNIC = ("african", "asian", "caucasian")
#: The 0..1 macro values of :class:`MacroShape` (the ethnic shares are separate).
MACROS = ("gender", "age", "muscle", "weight", "height", "proportions")


class ShapeError(ValueError):
    """A macro value is out of range or not a number (the message names the field)."""


@dataclass(frozen=True)
class MacroShape:
    """The macro values of a MakeHuman body (MakeHuman 1.x / MPFB2 meaning; all dimensionless).

    Attributes:
        gender: 0 = female, 1 = male, 0.5 = halfway (MPFB's default).
        age: 0 = 1 year, 0.1875 = 10 years, 0.5 = 25 years, 1 = 90 years (piecewise linear;
            :meth:`age_years`, :meth:`age_value`).
        muscle: 0 = least muscular, 0.5 = average, 1 = most.
        weight: 0 = thinnest, 0.5 = average, 1 = heaviest.
        height: 0 = shortest, 0.5 = average (no height target), 1 = tallest. MakeHuman's height
            targets change the mesh's standing height; see docs/bodies.md for what PoseSynth's
            global scaling to ``body.height_m`` then leaves of it.
        proportions: 0 = uncommon, 0.5 = regular (no target), 1 = ideal proportions.
        african, asian, caucasian: ethnic shares; normalised on construction to sum to 1
            (all zero: 1/3 each, as MakeHuman does).

    Construction raises :class:`ShapeError` naming the field for a value outside 0..1 (ethnic
    shares: negative) or not a finite number.
    """

    gender: float = 0.5
    age: float = 0.5
    muscle: float = 0.5
    weight: float = 0.5
    height: float = 0.5
    proportions: float = 0.5
    african: float = 1.0 / 3.0
    asian: float = 1.0 / 3.0
    caucasian: float = 1.0 / 3.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ShapeError(f"shape.{f.name} must be a finite number, got {v!r}")
            if f.name in MACROS and not 0.0 <= v <= 1.0:
                raise ShapeError(f"shape.{f.name} = {v!r} must lie within [0, 1]")
            if f.name in ETHNIC and v < 0.0:
                raise ShapeError(f"shape.{f.name} = {v!r} must be >= 0 (an ethnic share)")
            object.__setattr__(self, f.name, float(v))
        total = sum(getattr(self, e) for e in ETHNIC)
        for e in ETHNIC:
            object.__setattr__(self, e, getattr(self, e) / total if total > 0 else 1.0 / 3.0)

    @property
    def age_years(self) -> float:
        """The age in years on MakeHuman's scale (see the class docstring)."""
        if self.age < 0.5:
            return MIN_AGE_YEARS + (MID_AGE_YEARS - MIN_AGE_YEARS) * 2.0 * self.age
        return MID_AGE_YEARS + (MAX_AGE_YEARS - MID_AGE_YEARS) * 2.0 * (self.age - 0.5)

    @staticmethod
    def age_value(years: float) -> float:
        """The age macro value of ``years`` (1..90 years; the inverse of :attr:`age_years`)."""
        if not MIN_AGE_YEARS <= years <= MAX_AGE_YEARS:
            raise ShapeError(f"age {years!r} years must lie within [{MIN_AGE_YEARS:g}, {MAX_AGE_YEARS:g}]")
        if years < MID_AGE_YEARS:
            return (years - MIN_AGE_YEARS) / (2.0 * (MID_AGE_YEARS - MIN_AGE_YEARS))
        return 0.5 + (years - MID_AGE_YEARS) / (2.0 * (MAX_AGE_YEARS - MID_AGE_YEARS))

    def to_dict(self) -> dict[str, float]:
        """The macro values as a JSON-able dict (what the label's ``body.shape`` records)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> MacroShape:
        """A shape from a dict of some of the fields (the others default); unknown keys are refused."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ShapeError(f"unknown shape fields {unknown}; valid: {', '.join(sorted(known))}")
        return cls(**values)


# --------------------------------------------------------------------------- weights


def _tri(v: float, low: str, mid: str, high: str) -> dict[str, float]:
    lo, hi = max(0.0, 1.0 - 2.0 * v), max(0.0, 2.0 * v - 1.0)
    return {low: lo, mid: 1.0 - lo - hi, high: hi}


def pole_weights(shape: MacroShape) -> dict[str, dict[str, float]]:
    """macro -> {pole name: weight} (the table of the module docstring). Gender, age, muscle and
    weight poles sum to 1; height and proportions hold only their target poles."""
    a = shape.age
    if a < _CHILD_AGE:
        age = {"baby": 1.0 - a / _CHILD_AGE, "child": a / _CHILD_AGE, "young": 0.0, "old": 0.0}
    elif a < _YOUNG_AGE:
        young = (a - _CHILD_AGE) / (_YOUNG_AGE - _CHILD_AGE)
        age = {"baby": 0.0, "child": 1.0 - young, "young": young, "old": 0.0}
    else:
        age = {"baby": 0.0, "child": 0.0, "young": 2.0 - 2.0 * a, "old": 2.0 * a - 1.0}
    return {
        "ethnic": {e: getattr(shape, e) for e in ETHNIC},
        "gender": {"female": 1.0 - shape.gender, "male": shape.gender},
        "age": age,
        "muscle": _tri(shape.muscle, "minmuscle", "averagemuscle", "maxmuscle"),
        "weight": _tri(shape.weight, "minweight", "averageweight", "maxweight"),
        "height": {"minheight": max(0.0, 1.0 - 2.0 * shape.height), "maxheight": max(0.0, 2.0 * shape.height - 1.0)},
        "proportions": {"uncommonproportions": max(0.0, 1.0 - 2.0 * shape.proportions),
                        "idealproportions": max(0.0, 2.0 * shape.proportions - 1.0)},
    }


def _nonzero(poles: dict[str, float]) -> list[tuple[str, float]]:
    return [(k, w) for k, w in poles.items() if w > 0.0]


def macro_target_weights(shape: MacroShape) -> dict[str, float]:
    """``{target path relative to MACRO_DIR: weight}`` for every macro target of non-zero weight.

    Paths as in the data folder, e.g. ``universal-female-young-averagemuscle-averageweight.target.gz``,
    ``height/male-old-maxmuscle-minweight-maxheight.target.gz``. The ethnic and the universal families
    each sum to 1 (see the module docstring).
    """
    p = pole_weights(shape)
    out: dict[str, float] = {}
    for (e, we), (g, wg), (a, wa) in itertools.product(_nonzero(p["ethnic"]), _nonzero(p["gender"]),
                                                        _nonzero(p["age"])):
        out[f"{e}-{g}-{a}.target.gz"] = we * wg * wa
    for (g, wg), (a, wa), (m, wm), (w, ww) in itertools.product(
            _nonzero(p["gender"]), _nonzero(p["age"]), _nonzero(p["muscle"]), _nonzero(p["weight"])):
        base = wg * wa * wm * ww
        out[f"universal-{g}-{a}-{m}-{w}.target.gz"] = base
        for h, wh in _nonzero(p["height"]):
            out[f"height/{g}-{a}-{m}-{w}-{h}.target.gz"] = base * wh
        if a != "baby":  # MakeHuman has no baby proportions targets
            for q, wq in _nonzero(p["proportions"]):
                out[f"proportions/{g}-{a}-{m}-{w}-{q}.target.gz"] = base * wq
    return out


# --------------------------------------------------------------------------- target files


def _bad_line(path: Path, lines: list[str]) -> str:
    """Where a target file is malformed: 'line N: text' (the first bad data line)."""
    for lineno, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        try:
            ok = len(parts) == 4 and int(parts[0]) >= 0 and all(math.isfinite(float(x)) for x in parts[1:])
        except ValueError:
            ok = False
        if not ok:
            return f"{path}, line {lineno}: expected 'vertex_index dx dy dz', got {s[:60]!r}"
    return f"{path}: malformed"


def _parse_target(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    path = Path(path)
    try:
        raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
        text = raw.decode("utf-8")
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise BodyAssetError(f"{path}: cannot read the target file ({exc})") from None
    lines = text.splitlines()
    data_lines = [s for s in lines if s.strip() and not s.lstrip().startswith("#")]
    try:
        arr = np.array(" ".join(data_lines).split(), dtype=np.float64)
    except ValueError:
        raise BodyAssetError(_bad_line(path, lines)) from None
    if arr.size % 4 or any(len(s.split()) != 4 for s in data_lines) or not np.isfinite(arr).all():
        raise BodyAssetError(_bad_line(path, lines))
    arr = arr.reshape(-1, 4)
    idx = arr[:, 0]
    if np.any(idx != np.round(idx)) or np.any(idx < 0):
        raise BodyAssetError(_bad_line(path, lines))
    index = idx.astype(np.int32)
    if len(index) and index.max() >= NUM_BASE_VERTICES:
        i = int(np.argmax(index >= NUM_BASE_VERTICES))
        raise BodyAssetError(f"{path}, line {lines.index(data_lines[i]) + 1}: vertex {index[i]} is outside the "
                             f"{NUM_BASE_VERTICES} vertices of the base mesh")
    if len(np.unique(index)) != len(index):
        raise BodyAssetError(f"{path}: a vertex index appears twice")
    offsets = arr[:, 1:].astype(np.float32)
    index.setflags(write=False)
    offsets.setflags(write=False)
    return index, offsets


@lru_cache(maxsize=512)
def read_target(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A ``.target`` / ``.target.gz`` file: (vertex indices (N,) int32, offsets (N, 3) float32, decimetres,
    ``base.obj`` frame), read once per process (read-only arrays).

    Raises :class:`BodyAssetError` naming the file and the line for a malformed line, a vertex index
    outside the base mesh or given twice.
    """
    return _parse_target(path)


@lru_cache(maxsize=512)  # the whole family is 348 files: 80 MB (a target moves most vertices anyway)
def _dense_offsets(path: str) -> np.ndarray:
    """A target as (19158, 3) float32 offsets (zero where it moves nothing): weighted sums of dense
    arrays cost far less than scattered adds."""
    index, offsets = _parse_target(path)
    dense = np.zeros((NUM_BASE_VERTICES, 3), dtype=np.float32)
    dense[index] = offsets
    dense.setflags(write=False)
    return dense


@lru_cache(maxsize=4)
def _base_vertices(path: str) -> np.ndarray:
    v = read_obj(path).vertices
    if len(v) != NUM_BASE_VERTICES:
        raise BodyAssetError(f"{path}: {len(v)} vertices, the macro targets need the {NUM_BASE_VERTICES} of hm08")
    v.setflags(write=False)
    return v


def base_vertices(data_dir: str | Path | None = None) -> np.ndarray:
    """``base.obj``'s (19158, 3) vertices (decimetres, Y up, front +Z), read once per process (read-only)."""
    return _base_vertices(str(asset_path(BASE_MESH, data_dir)))


def shaped_vertices(shape: MacroShape | None = None, data_dir: str | Path | None = None) -> np.ndarray:
    """The whole hm08 base mesh shaped by ``shape``: (19158, 3) float64, ``base.obj``'s frame and units
    (decimetres, Y up, front +Z; body, helper geometry and joint cubes, in file order).

    ``shape=None`` (or the neutral :class:`MacroShape` targets aside) returns a copy of ``base.obj``'s
    vertices. Target files are read through the data directory (:class:`MissingAssetError` names a
    missing one) and cached.
    """
    out = np.array(base_vertices(data_dir), dtype=np.float64)
    if shape is None:
        return out
    folder = asset_path(f"{MACRO_DIR}/macro.json", data_dir).parent
    for rel, w in sorted(macro_target_weights(shape).items()):
        path = folder / rel
        if not path.is_file():
            asset_path(f"{MACRO_DIR}/{rel}", data_dir)  # raises MissingAssetError naming it
        out += w * _dense_offsets(str(path))
    return out
