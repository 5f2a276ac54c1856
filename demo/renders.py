"""Demo step 2, renders: two small Cycles datasets (``external_pinhole``, ``egocentric_fisheye``), checked, drawn."""

from __future__ import annotations

from pathlib import Path


def render_datasets(out: Path, num: int, seed: int, size: int = 160) -> dict[str, Path]:
    """Render ``num`` samples of two presets at ``size`` px; check them; draw their labels."""
    from datagen.dataset.config import PRESET_DIR, load_config
    from datagen.dataset.contact_sheet import contact_sheet
    from datagen.dataset.generate import generate
    from datagen.dataset.reader import verify_dataset

    sheets = {}
    for preset in ("external_pinhole", "egocentric_fisheye"):
        cfg = load_config(preset)
        text = (PRESET_DIR / f"{preset}.toml").read_text()
        small = out / f"{preset}.toml"
        small.parent.mkdir(parents=True, exist_ok=True)
        small.write_text(text.replace(f"width = {cfg['render']['width']}", f"width = {size}")
                         .replace(f"height = {cfg['render']['height']}", f"height = {size}"))
        dataset = out / preset
        summary = generate(small, dataset, num, seed)
        problems = verify_dataset(dataset)
        sheets[preset] = contact_sheet(dataset, out / f"{preset}_sheet.png", n=num, cols=num)
        print(f"rendered {summary['samples']} {preset} samples in {summary['seconds']:.0f} s -> {dataset} "
              f"({'consistent' if not problems else '; '.join(problems)}); labels drawn: {sheets[preset]}")
    return sheets
