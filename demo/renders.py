"""Demo step 2, renders: two small Cycles datasets (``external_pinhole``, ``egocentric_fisheye``), checked, drawn;
and a short rendered video (``egocentric_fisheye_sequences``: one sequence, its mp4 preview)."""

from __future__ import annotations

from pathlib import Path


def _small_preset(out: Path, preset: str, size: int) -> Path:
    """The preset's TOML with its image size set to ``size`` px, written to ``out/PRESET.toml``."""
    from datagen.dataset.config import PRESET_DIR, load_config

    cfg = load_config(preset)
    text = (PRESET_DIR / f"{preset}.toml").read_text()
    small = out / f"{preset}.toml"
    small.parent.mkdir(parents=True, exist_ok=True)
    small.write_text(text.replace(f"width = {cfg['render']['width']}", f"width = {size}")
                     .replace(f"height = {cfg['render']['height']}", f"height = {size}"))
    return small


def render_datasets(out: Path, num: int, seed: int, size: int = 160) -> dict[str, Path]:
    """Render ``num`` samples of two presets at ``size`` px; check them; draw their labels."""
    from datagen.dataset.contact_sheet import contact_sheet
    from datagen.dataset.generate import generate
    from datagen.dataset.reader import verify_dataset

    sheets = {}
    for preset in ("external_pinhole", "egocentric_fisheye"):
        small = _small_preset(out, preset, size)
        dataset = out / preset
        summary = generate(small, dataset, num, seed)
        problems = verify_dataset(dataset)
        sheets[preset] = contact_sheet(dataset, out / f"{preset}_sheet.png", n=num, cols=num)
        print(f"rendered {summary['samples']} {preset} samples in {summary['seconds']:.0f} s -> {dataset} "
              f"({'consistent' if not problems else '; '.join(problems)}); labels drawn: {sheets[preset]}")
    return sheets


#: The demo's video preset (docs/dataset.md, "Sequences").
VIDEO_PRESET = "egocentric_fisheye_sequences"


def render_video(out: Path, frames: int, seed: int, size: int = 160) -> Path:
    """Render one sequence of ``frames`` frames of :data:`VIDEO_PRESET` at ``size`` px into
    ``out/VIDEO_PRESET``; returns its mp4 preview (``sequences/seq000000.mp4``, written by the same
    writer as ``python -m datagen.cli.video``)."""
    from datagen.dataset.generate import generate
    from datagen.dataset.sequences import video_path

    dataset = out / VIDEO_PRESET
    summary = generate(_small_preset(out, VIDEO_PRESET, size), dataset, frames, seed,
                       overrides={"sequence": {"length": frames}})
    video = video_path(dataset, 0)
    print(f"rendered a {summary['samples']}-frame sequence in {summary['seconds']:.0f} s -> {video}")
    return video
