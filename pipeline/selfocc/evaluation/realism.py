"""The sim-to-real measurement: one part-detector recipe trained on renders of each randomisation arm,
scored on real photos (docs/realism_report.md).

    python -m pipeline.selfocc.realism --out out/realism --report docs/realism_report.md

Arms (``pipeline/selfocc/datasets/realism/ARM.toml``, every one the same camera, motion split, render
size and sample count): ``a_plain`` (the plain look of before the Motions-and-bodies and
Scenes-and-sensors issues), ``b_full`` (the new randomisation, as the ``external_pinhole`` preset) and
three ablations of (b) with one factor turned off: ``b_no_backgrounds`` (procedural world instead of
HDRIs and backplates), ``b_no_bodies`` (unshaped, unclothed base meshes) and ``b_no_sensor`` (a
perfect sensor, no motion blur). Backplates are perspective crops of Blender's bundled HDRIs
(:func:`datagen.render.backplate.hdri_backplates`), never the evaluation photos.

Per arm, each step resumable (a killed run picks up where it stopped): render ``renders`` samples
(``python -m datagen``, in a child process), train the part detector with one fixed recipe
(``python -m pipeline.selfocc.part_detector train``, a child process with one torch thread), then
score its ``parts`` front end on the real photos (LSP-extended, COCO, MPII: :mod:`.photos`). MediaPipe
is scored on the same persons for reference. Up to ``jobs`` arms run at once.

Layout of ``out``: ``ARM.toml`` (copies of the arm configs), ``backplates/``, ``ARM/`` (datasets),
``models/ARM/part_detector.pt`` (+ ``pictorial.npz``), ``results/ARM.json``, ``logs/``.
"""

from __future__ import annotations

import importlib.util
import math
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import atomic_write_json, read_json
from pipeline.selfocc.evaluation.photos import (
    PhotoPerson,
    _front_end,
    evaluate_photos,
    load_coco,
    load_lspet,
    load_mpii,
    pck_rows,
)

#: The arm configs shipped with the code.
ARM_DIR = Path(__file__).resolve().parents[1] / "datasets" / "realism"

#: Arms in report order, with what each one shows.
ARMS: dict[str, str] = {
    "a_plain": "(a) plain: base meshes, procedural world, no occluders, perfect sensor",
    "b_full": "(b) new randomisation: shapes, clothes, HDRIs, backplates, occluders, sensor",
    "b_no_backgrounds": "(b) without backgrounds (procedural world)",
    "b_no_bodies": "(b) without body variety (base meshes, no clothes)",
    "b_no_sensor": "(b) without sensor effects and motion blur",
}

#: Photo sets in report order: (source tag, title).
PHOTO_SETS = (("lspet", "LSP-extended"), ("coco", "COCO"), ("mpii", "MPII"))


@dataclass(frozen=True)
class Recipe:
    """The fixed recipe every arm gets (renders, optimisation); sizes as in the report."""

    renders: int = 1000
    render_seed: int = 1
    steps: int = 1500
    batch_size: int = 16
    lr: float = 2e-3
    train_seed: int = 0
    backplates: int = 64


def bundled_hdris() -> list[Path]:
    """The eight HDRIs Blender ships (``datafiles/studiolights/world/*.exr``), found without importing bpy:
    in the bpy wheel of this Python, else in the Debian Blender's ``/usr/share/blender``."""
    roots: list[Path] = []
    spec = importlib.util.find_spec("bpy")
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p) for p in spec.submodule_search_locations]
    roots.append(Path("/usr/share/blender"))
    for root in roots:
        found = sorted(root.glob("*/datafiles/studiolights/world/*.exr"))
        if found:
            return found
    raise FileNotFoundError("no Blender HDRIs found (datafiles/studiolights/world in the bpy wheel or "
                            "/usr/share/blender): run scripts/setup.sh")


def prepare(out: Path, recipe: Recipe, arms: Sequence[str]) -> None:
    """Write the backplates (once) and copy the arm configs into ``out`` (their ``images_dir`` is relative)."""
    from datagen.render.backplate import hdri_backplates

    unknown = [a for a in arms if a not in ARMS]
    if unknown:
        raise ValueError(f"unknown arm(s) {unknown}; arms: {', '.join(ARMS)}")
    out.mkdir(parents=True, exist_ok=True)
    plates = out / "backplates"
    if len(list(plates.glob("backplate_*.png"))) != recipe.backplates:
        hdri_backplates(bundled_hdris(), plates, recipe.backplates, seed=0)
    for arm in arms:
        shutil.copyfile(ARM_DIR / f"{arm}.toml", out / f"{arm}.toml")


def _run(cmd: list[str], log: Path) -> None:
    """Run ``cmd`` (an argument list, no shell), appending its output to ``log``; raise naming the log."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("a") as fh:
        fh.write(f"$ {' '.join(cmd)}\n")
        fh.flush()
        rc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL).returncode
    if rc != 0:
        raise RuntimeError(f"{cmd[2]} exited with {rc}; see {log}")


def render_arm(out: Path, arm: str, recipe: Recipe) -> Path:
    """Render (or finish rendering) the arm's dataset ``out/ARM``; return it."""
    data = out / arm
    _run([sys.executable, "-m", "datagen", "--config", str(out / f"{arm}.toml"), "--out", str(data),
          "--num", str(recipe.renders), "--seed", str(recipe.render_seed)], out / "logs" / f"{arm}.render.log")
    return data


def model_dir(out: Path, arm: str) -> Path:
    """Where the arm's part detector is written."""
    return out / "models" / arm


def train_arm(out: Path, arm: str, recipe: Recipe) -> Path:
    """Train (or finish training) the arm's part detector on its renders; return its folder."""
    ckpt = model_dir(out, arm) / "part_detector.pt"
    meta = ckpt.with_suffix(".json")
    done = meta.is_file() and read_json(meta).get("step") == recipe.steps
    if not (done and (ckpt.parent / "pictorial.npz").is_file()):
        _run([sys.executable, "-m", "pipeline.selfocc.part_detector", "train", "--data", str(out / arm),
              "--out", str(ckpt), "--steps", str(recipe.steps), "--batch-size", str(recipe.batch_size),
              "--lr", str(recipe.lr), "--seed", str(recipe.train_seed), "--threads", "1", "--no-progress"],
             out / "logs" / f"{arm}.train.log")
    return ckpt.parent


def photo_persons(max_per_set: int | None = None) -> tuple[list[PhotoPerson], list[dict[str, Any]]]:
    """The evaluation persons of the three photo sets (the first ``max_per_set`` of each when given) and
    the skipped ones."""
    skipped: list[dict[str, Any]] = []
    persons: list[PhotoPerson] = []
    for load in (load_lspet, load_coco, load_mpii):
        persons += load(skipped=skipped)[:max_per_set]
    return persons, skipped


def score(front_end: str, model: Path | None, persons: Sequence[PhotoPerson]) -> dict[str, Any]:
    """PCK rows (:func:`~.photos.pck_rows`) of one front end on ``persons``, plus its seconds per person."""
    res = evaluate_photos(_front_end(front_end, model or Path(".")), persons)
    rows = pck_rows(res, "x")
    return {"rows": {k.split(" ", 1)[1]: v for k, v in rows.items()},
            "seconds_per_person": res["seconds"] / max(1, len(persons)),
            "low_confidence": sum(bool(r["low_confidence"]) for r in res["records"]), "persons": len(persons)}


def _json_ready(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def evaluate_arm(out: Path, name: str, front_end: str, model: Path | None, persons: Sequence[PhotoPerson],
                 extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Score ``front_end`` (with ``model``) and write ``out/results/NAME.json``; an existing result for
    the same persons is reused."""
    path = out / "results" / f"{name}.json"
    if path.is_file():
        old = read_json(path)
        if old.get("persons") == len(persons):
            return old
    result = _json_ready({**score(front_end, model, persons), "front_end": front_end, **(extra or {})})
    atomic_write_json(path, result)
    return result


def _arm_chain(out: Path, arm: str, recipe: Recipe, persons: Sequence[PhotoPerson],
               say: Callable[[str], None]) -> dict[str, Any]:
    t0 = time.time()
    say(f"{arm}: rendering {recipe.renders} samples")
    render_arm(out, arm, recipe)
    t1 = time.time()
    say(f"{arm}: training {recipe.steps} steps")
    model = train_arm(out, arm, recipe)
    t2 = time.time()
    say(f"{arm}: scoring on {len(persons)} photo persons")
    meta = read_json(model / "part_detector.json")
    result = evaluate_arm(out, arm, "parts", model, persons,
                          {"arm": arm, "train_seconds": meta.get("train_seconds"),
                           "training_samples": meta.get("data", {}).get("samples")})
    say(f"{arm}: done (render {t1 - t0:.0f} s, train {t2 - t1:.0f} s, score {time.time() - t2:.0f} s this run)")
    return result


def run(out: Path, recipe: Recipe = Recipe(), arms: Sequence[str] = tuple(ARMS), jobs: int = 2,
        max_photos: int | None = None, mediapipe: bool = True,
        say: Callable[[str], None] = lambda m: print(m, file=sys.stderr, flush=True)) -> dict[str, Any]:
    """Render, train and score every arm (``jobs`` at once) and MediaPipe; return
    ``{"recipe", "arms": {arm: result}, "mediapipe": result | None, "skipped": [...]}`` (also written to
    ``out/realism.json``)."""
    out = Path(out).resolve()
    prepare(out, recipe, arms)
    persons, skipped = photo_persons(max_photos)
    if not persons:
        raise ValueError("no evaluation photos found (images/lspet, images/coco, images/mpii of the data directory)")
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {arm: pool.submit(_arm_chain, out, arm, recipe, persons, say) for arm in arms}
        results = {arm: f.result() for arm, f in futures.items()}
    mp = evaluate_arm(out, "mediapipe", "mediapipe", None, persons) if mediapipe else None
    summary = {"recipe": asdict(recipe), "arms": results, "mediapipe": mp, "skipped": skipped,
               "render_size": _render_size(out, arms[0])}
    atomic_write_json(out / "realism.json", summary)
    return summary


def _render_size(out: Path, arm: str) -> dict[str, Any]:
    manifest = read_json(out / arm / "manifest.json")
    r = manifest["config"]["render"]
    return {"width": r["width"], "height": r["height"], "samples": r["samples"]}


__all__ = ["ARMS", "ARM_DIR", "PHOTO_SETS", "Recipe", "bundled_hdris", "evaluate_arm", "model_dir", "photo_persons",
           "prepare", "render_arm", "run", "score", "train_arm"]

