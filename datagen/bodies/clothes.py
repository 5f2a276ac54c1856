"""MakeHuman clothes (``.mhclo`` proxies) fitted to the hm08 base mesh and skinned with its weights (bpy-free).

A clothing item is a folder ``bodies/makehuman/clothes/NAME/`` holding ``NAME.mhclo`` (the proxy
file), the ``.obj`` it names (the garment mesh with its UVs, authored on the unmodified base mesh),
its ``.mhmat`` material (read by :func:`datagen.bodies.skins.read_mhmat`: ``diffuseTexture``) and,
for some, a ``.mhw`` weights file.

The ``.mhclo`` format (MakeHuman 1.x ``apps/proxy.py``), one ``key value...`` per line, ``#``
comments, blank lines ignored:

* header keys: ``name``, ``uuid``, ``basemesh`` (``hm08``), ``tag`` (repeated), ``obj_file``,
  ``material``, ``vertexboneweights_file``, ``z_depth`` (draw order: shoes 5, suits 50),
  ``max_pole``, ``x_scale``/``y_scale``/``z_scale`` ``v1 v2 d``;
* ``verts N`` starts the reference block: line ``i`` is garment vertex ``i``, either
  ``r1 r2 r3 w1 w2 w3 d1 d2 d3`` (three base-mesh vertices, barycentric-like weights, an offset)
  or a single base-mesh vertex index (the garment vertex sits on it);
* ``delete_verts`` starts a block of base-mesh vertex indices and ``a - b`` inclusive ranges: the
  body vertices the garment covers (MakeHuman hides every body face that uses one of them).

**Fitting** (:func:`fit_clothes`), in the base mesh's frame (decimetres, Y up, front +Z, the
frame of ``base.obj`` and of the offsets):
``p_i = sum_k w_ik B[r_ik] + S d_i``, with ``B`` the (shaped) base-mesh vertices and ``S`` the
diagonal scale ``S_aa = |B[v1, a] - B[v2, a]| / d`` of the ``x/y/z_scale`` lines (``a`` = x, y, z of
the base mesh; 1 when a line is missing). Because the garment follows ``B``, the same call fits any
shape of the body (:func:`datagen.bodies.mh_shape.shaped_vertices`). World coordinates follow as for the
body: ``p @ OBJ_TO_BLENDER.T + MakeHumanBody.translation`` (metres, Z up, front -Y).

Measured (``tests/test_clothes.py``): the garments were **not** authored on the raw ``base.obj``
(their scale distances do not match it; fitted to it they land 0.3-0.7 dm from their ``.obj`` on
average, the worksuit 8.2 dm lower). ``male_worksuit01`` was authored on MakeHuman's default human
(every macro 0.5; S = 1 there) standing on y = 0: fitted to it, it is its ``.obj`` shifted by
-8.183 dm in y to 1e-4 dm (10 µm). The other suits fit MakeHuman's default male or female to
0.04-0.06 dm on average (after a shift of at most 0.2 dm), the shoes the default male to
0.026 dm.

**Weights** (:func:`clothes_weights`): garment vertex ``i`` gets, for each bone, ``sum_k w_ik
W[r_ik, bone]`` from the body's weights ``W`` (MakeHuman's ``getVertexWeights``: negative and tiny
(< 1e-4) products dropped), renormalised per vertex to sum 1. A ``.mhw`` file is used instead only
when it names the body's bones: the shipped ones (shoes) weight MakeHuman's default skeleton
(``foot.L``, ``toe1-1.L``, ...), which the cmu_mb rig does not have, so they are transferred too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from datagen.bodies.assets import BodyAssetError
from datagen.core.files import read_json
from datagen.core.paths import data_dir as default_data_dir

#: Clothes folder, relative to the data directory.
CLOTHES_DIR = "bodies/makehuman/clothes"
#: Vertices of the hm08 base mesh (``base.obj``) the references index.
BASE_VERTICES = 19158
#: MakeHuman's threshold below which a transferred bone weight is dropped.
WEIGHT_THRESHOLD = 1e-4
#: Tag that marks shoes (anything else is an outfit: a full suit here).
SHOES_TAG = "shoes"

_AXES = {"x_scale": 0, "y_scale": 1, "z_scale": 2}
_IGNORED = {"uuid", "basemesh", "description", "author", "license", "homepage", "version", "max_pole",
            "uvLayer", "backface_culling", "transparent"}


@dataclass(frozen=True)
class ScaleRef:
    """One ``x/y/z_scale v1 v2 distance`` line: axis ``axis`` (0 x, 1 y, 2 z of the base mesh) scales
    by ``|B[v1, axis] - B[v2, axis]| / distance`` (decimetres over decimetres)."""

    axis: int
    v1: int
    v2: int
    distance: float


@dataclass(frozen=True)
class Clothes:
    """A parsed ``.mhclo`` clothing item.

    Attributes:
        name: the item's name (its folder's; the ``name`` line when the folder has another name).
        path: the ``.mhclo`` file.
        obj_file: the garment mesh (``.obj``, base-mesh frame: decimetres, Y up, front +Z).
        material_file: its ``.mhmat`` (None when the file names none).
        weights_file: its ``.mhw`` bone weights (None when absent).
        refs: (N, 3) int64 base-mesh vertex indices per garment vertex (single-vertex lines: (v, v, v)).
        weights: (N, 3) float64 weights of the references (single-vertex lines: (1, 0, 0)).
        offsets: (N, 3) float64 offsets, decimetres, base-mesh axes, before the scale.
        scales: the ``x/y/z_scale`` lines (any axis may be missing: scale 1).
        delete_verts: sorted unique base-mesh vertex indices the garment hides.
        z_depth: MakeHuman's draw order (larger = further out); 50 when the file has none.
        tags: lower-case tags (``makehuman™`` dropped), e.g. ``("male", "casual")``, ``("shoes",)``.
    """

    name: str
    path: Path
    obj_file: Path
    material_file: Path | None
    weights_file: Path | None
    refs: np.ndarray
    weights: np.ndarray
    offsets: np.ndarray
    scales: tuple[ScaleRef, ...]
    delete_verts: np.ndarray
    z_depth: int
    tags: tuple[str, ...]

    @property
    def is_shoes(self) -> bool:
        """Whether the item is a pair of shoes (tag ``shoes``)."""
        return SHOES_TAG in self.tags


@dataclass(frozen=True)
class ClothesInfo:
    """What :func:`list_clothes` tells about an item without reading its vertex block."""

    name: str
    path: Path
    tags: tuple[str, ...]

    @property
    def is_shoes(self) -> bool:
        """Whether the item is a pair of shoes (tag ``shoes`` or a folder name starting with ``shoes``)."""
        return SHOES_TAG in self.tags or self.name.lower().startswith(SHOES_TAG)

    @property
    def kind(self) -> str:
        """``"shoes"`` or ``"outfit"`` (every other item: the shipped ones are full suits)."""
        return "shoes" if self.is_shoes else "outfit"


def _int(path: Path, lineno: int, word: str, what: str) -> int:
    try:
        return int(word)
    except ValueError:
        raise BodyAssetError(f"{path}, line {lineno}: {what} {word!r} is not an integer") from None


def _float(path: Path, lineno: int, word: str, what: str) -> float:
    try:
        return float(word)
    except ValueError:
        raise BodyAssetError(f"{path}, line {lineno}: {what} {word!r} is not a number") from None


def _file(path: Path, lineno: int, key: str, words: list[str]) -> Path:
    if len(words) < 2:
        raise BodyAssetError(f"{path}, line {lineno}: {key} without a file name")
    target = path.parent / " ".join(words[1:])
    if not target.is_file():
        raise BodyAssetError(f"{path}, line {lineno}: {key} {' '.join(words[1:])!r} not found ({target})")
    return target


def _delete_range(path: Path, lineno: int, words: list[str], out: list[np.ndarray]) -> None:
    """Parse one ``delete_verts`` line: indices and ``a - b`` inclusive ranges (a range may not span lines)."""
    k = 0
    while k < len(words):
        a = _int(path, lineno, words[k], "delete_verts index")
        if k + 2 < len(words) and words[k + 1] == "-":
            b = _int(path, lineno, words[k + 2], "delete_verts index")
            if b < a:
                raise BodyAssetError(f"{path}, line {lineno}: delete_verts range {a} - {b} runs backwards")
            out.append(np.arange(a, b + 1))
            k += 3
        elif k + 1 < len(words) and words[k + 1] == "-":
            raise BodyAssetError(f"{path}, line {lineno}: delete_verts range '{a} -' has no end")
        else:
            out.append(np.array([a]))
            k += 1


def _ref_line(path: Path, lineno: int, words: list[str]) -> tuple[tuple[int, ...], tuple[float, ...],
                                                                   tuple[float, ...]]:
    """One line of the ``verts`` block: (references, weights, offset); a single index is (v, v, v), (1, 0, 0)."""
    if len(words) == 1:
        v = _int(path, lineno, words[0], "reference vertex")
        return (v, v, v), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    if len(words) not in (6, 9):
        raise BodyAssetError(f"{path}, line {lineno}: a reference line needs 'v1 v2 v3 w1 w2 w3 "
                             f"[d1 d2 d3]' (6 or 9 values), got {len(words)}")
    r = tuple(_int(path, lineno, w, "reference vertex") for w in words[:3])
    w = tuple(_float(path, lineno, x, "reference weight") for x in words[3:6])
    d = tuple(_float(path, lineno, x, "offset") for x in words[6:9]) if len(words) == 9 else (0.0, 0.0, 0.0)
    return r, w, d


def read_mhclo(path: str | Path) -> Clothes:
    """Read a ``.mhclo`` file (see the module docstring for the format).

    Raises :class:`BodyAssetError` naming the file and the line (or the field) for a malformed
    line, a missing referenced file, a reference outside the base mesh, or no ``verts`` block.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise BodyAssetError(f"{path}: cannot read the clothes file ({exc.strerror or exc})") from None
    fields: dict[str, str] = {}
    tags: list[str] = []
    files: dict[str, Path] = {}
    scales: dict[int, ScaleRef] = {}
    refs: list[tuple[int, ...]] = []
    weights: list[tuple[float, ...]] = []
    offsets: list[tuple[float, ...]] = []
    deleted: list[np.ndarray] = []
    block = ""
    for lineno, line in enumerate(lines, 1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        key = words[0]
        if key in ("name", "tag"):
            value = " ".join(words[1:])
            if key == "tag":
                tags.append(value.lower())
            else:
                fields["name"] = value
        elif key in ("obj_file", "material", "vertexboneweights_file"):
            files[key] = _file(path, lineno, key, words)
        elif key == "z_depth":
            fields["z_depth"] = str(_int(path, lineno, words[1] if len(words) > 1 else "", "z_depth"))
        elif key in _AXES:
            if len(words) != 4:
                raise BodyAssetError(f"{path}, line {lineno}: {key} needs 'v1 v2 distance', got {line.strip()!r}")
            v1, v2 = (_int(path, lineno, w, f"{key} vertex") for w in words[1:3])
            d = _float(path, lineno, words[3], f"{key} distance")
            if d <= 0:
                raise BodyAssetError(f"{path}, line {lineno}: {key} distance must be positive, got {d}")
            scales[_AXES[key]] = ScaleRef(_AXES[key], v1, v2, d)
        elif key == "verts":
            block = "verts"
        elif key == "delete_verts":
            block = "delete"
        elif key in _IGNORED:
            continue
        elif block == "verts":
            r, w, d = _ref_line(path, lineno, words)
            refs.append(r)
            weights.append(w)
            offsets.append(d)
        elif block == "delete":
            _delete_range(path, lineno, words, deleted)
        else:
            raise BodyAssetError(f"{path}, line {lineno}: unknown key {key!r}")
    if "obj_file" not in files:
        raise BodyAssetError(f"{path}: no 'obj_file' line (a clothing item needs its mesh)")
    if not refs:
        raise BodyAssetError(f"{path}: no 'verts' block (the reference vertices of the fitting)")
    R = np.asarray(refs, dtype=np.int64)
    D = np.unique(np.concatenate(deleted)) if deleted else np.zeros(0, dtype=np.int64)
    used = [R, D, *(np.array([s.v1, s.v2]) for s in scales.values())]
    bad = [int(x) for a in used for x in a[(a < 0) | (a >= BASE_VERTICES)][:1]]
    if bad:
        raise BodyAssetError(f"{path}: base-mesh vertex {bad[0]} is outside 0..{BASE_VERTICES - 1} (hm08)")
    return Clothes(
        name=path.parent.name or fields.get("name", path.stem), path=path, obj_file=files["obj_file"],
        material_file=files.get("material"), weights_file=files.get("vertexboneweights_file"),
        refs=R, weights=np.asarray(weights, dtype=np.float64), offsets=np.asarray(offsets, dtype=np.float64),
        scales=tuple(scales[a] for a in sorted(scales)), delete_verts=D.astype(np.int64),
        z_depth=int(fields.get("z_depth", 50)), tags=tuple(t for t in tags if t != "makehuman™"),
    )


def _peek_tags(path: Path) -> tuple[str, ...]:
    """The tags of a ``.mhclo`` (its lines before the ``verts`` block), lower case, ``makehuman™`` dropped."""
    tags: list[str] = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            words = line.split()
            if words and words[0] == "verts":
                break
            if len(words) > 1 and words[0] == "tag":
                tags.append(" ".join(words[1:]).lower())
    return tuple(t for t in tags if t != "makehuman™")


def list_clothes(data_dir: str | Path | None = None) -> list[ClothesInfo]:
    """Every item under ``bodies/makehuman/clothes/*/*.mhclo`` (sorted by folder; [] when there are none)."""
    root = Path(data_dir).expanduser().resolve() if data_dir is not None else default_data_dir()
    return [ClothesInfo(p.parent.name, p, _peek_tags(p)) for p in sorted((root / CLOTHES_DIR).glob("*/*.mhclo"))]


@lru_cache(maxsize=32)
def load_clothes(name: str, data_dir: str | None = None) -> Clothes:
    """The item called ``name`` (its folder) parsed, cached per process; BodyAssetError listing the known ones."""
    items = {c.name: c for c in list_clothes(data_dir)}
    if name not in items:
        raise BodyAssetError(f"no clothing item {name!r} in {CLOTHES_DIR} (known: {', '.join(items) or 'none'})")
    return read_mhclo(items[name].path)


def scale_matrix(item: Clothes, base_vertices: np.ndarray) -> np.ndarray:
    """(3, 3) diagonal scale of the offsets for ``base_vertices`` (base-mesh frame; 1 on a missing axis)."""
    S = np.eye(3)
    for s in item.scales:
        S[s.axis, s.axis] = abs(base_vertices[s.v1, s.axis] - base_vertices[s.v2, s.axis]) / s.distance
    return S


def fit_clothes(item: Clothes, base_vertices: np.ndarray) -> np.ndarray:
    """(N, 3) garment vertices fitted to ``base_vertices``, the (19158, 3) hm08 base mesh (any shape) in
    ``base.obj``'s frame (decimetres, Y up, front +Z); the result is in the same frame and units."""
    B = np.asarray(base_vertices, dtype=np.float64)
    if B.shape != (BASE_VERTICES, 3):
        raise ValueError(f"{item.name}: base_vertices must be ({BASE_VERTICES}, 3) (the hm08 base mesh), "
                         f"got {B.shape}")
    fitted = np.einsum("nk,nkc->nc", item.weights, B[item.refs])
    return fitted + item.offsets @ scale_matrix(item, B).T


def _dense(weights: Mapping[str, tuple[np.ndarray, np.ndarray]], bones: Sequence[str], n: int) -> np.ndarray:
    W = np.zeros((n, len(bones)))
    for j, bone in enumerate(bones):
        idx, w = weights[bone]
        np.add.at(W[:, j], np.asarray(idx, dtype=np.int64), np.asarray(w, dtype=np.float64))
    return W


def _sparse(W: np.ndarray, bones: Sequence[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for j, bone in enumerate(bones):
        idx = np.flatnonzero(W[:, j] > 0.0)
        out[bone] = (idx.astype(np.int64), W[idx, j])
    return out


def _read_mhw(item: Clothes, bones: Sequence[str]) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """The item's ``.mhw`` weights when every bone it weights is one of ``bones``, else None."""
    if item.weights_file is None:
        return None
    data = read_json(item.weights_file, BodyAssetError)
    raw = data.get("weights") if isinstance(data, dict) else None
    if not isinstance(raw, dict):
        raise BodyAssetError(f"{item.weights_file}: expected {{'weights': {{bone: [[vertex, weight], ...]}}}}")
    used = {b: np.asarray(p, dtype=np.float64).reshape(-1, 2) for b, p in raw.items() if p}
    if not used or not set(used) <= set(bones):
        return None
    return {b: (used[b][:, 0].astype(np.int64), used[b][:, 1]) if b in used else
            (np.zeros(0, dtype=np.int64), np.zeros(0)) for b in bones}


def clothes_weights(item: Clothes, body_weights: Mapping[str, tuple[np.ndarray, np.ndarray]],
                    n_base: int = BASE_VERTICES) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Bone weights of the garment's vertices: bone -> (garment vertex indices, weights), per vertex summing to 1.

    ``body_weights`` are the body's weights on **base-mesh** vertex indices (``0..n_base-1``, e.g.
    :func:`datagen.bodies.makehuman.read_weights` of ``weights.cmu_mb.json``); bones keep their
    order. Transferred through the references (module docstring) unless the item's ``.mhw`` weights
    exactly the body's bones. BodyAssetError when a garment vertex ends up with no weight.
    """
    bones = list(body_weights)
    mhw = _read_mhw(item, bones)
    n = len(item.refs)
    if mhw is not None:
        W = _dense(mhw, bones, n)
    else:
        Wb = _dense(body_weights, bones, n_base)
        per_ref = item.weights[:, :, None] * Wb[item.refs]  # (N, 3, bones)
        W = np.where(per_ref > WEIGHT_THRESHOLD, per_ref, 0.0).sum(axis=1)
    total = W.sum(axis=1)
    empty = np.flatnonzero(total <= 0.0)
    if len(empty):
        raise BodyAssetError(f"{item.path}: {len(empty)} garment vertices get no bone weight "
                             f"(first: {empty[:5].tolist()}; their references carry none)")
    return _sparse(W / total[:, None], bones)


def hidden_body_vertices(items: Sequence[Clothes], source_index: np.ndarray) -> np.ndarray:
    """Indices into the built body's vertices (``MakeHumanBody.source_index`` maps them to ``base.obj``)
    of the vertices the ``items`` hide (their ``delete_verts``; helper-geometry vertices dropped)."""
    if not items:
        return np.zeros(0, dtype=np.int64)
    deleted = np.unique(np.concatenate([c.delete_verts for c in items]))
    return np.flatnonzero(np.isin(np.asarray(source_index), deleted)).astype(np.int64)


__all__ = [
    "BASE_VERTICES",
    "CLOTHES_DIR",
    "Clothes",
    "ClothesInfo",
    "ScaleRef",
    "clothes_weights",
    "fit_clothes",
    "hidden_body_vertices",
    "list_clothes",
    "load_clothes",
    "read_mhclo",
    "scale_matrix",
]
