"""Random appearance of a body: skin tone (Monk scale) and clothing colours (bpy-free)."""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from datagen.render.conversions import hex_to_linear, srgb_to_linear

# =========================================================================== appearance

#: Monk Skin Tone scale (E. Monk, 2019; Google's MST release, CC BY 4.0), sRGB hex, lightest to darkest.
MONK_SKIN_TONES: tuple[str, ...] = (
    "f6ede4", "f3e7db", "f7ead0", "eadaba", "d7bd96", "a07e56", "825c43", "604134", "3a312a", "292420",
)

#: Mixed into an int seed given to :func:`sample_appearance`, so that the same int seed used for the body's
#: proportions and for its appearance gives independent draws.
APPEARANCE_STREAM = 0x5EED_A99E


def sample_skin_tone(rng: np.random.Generator) -> tuple[tuple[float, float, float], float]:
    """A skin colour (linear RGB) and its position ``t`` in [0, 1] along the Monk scale (0 = lightest).

    ``t`` is uniform; the colour interpolates the two neighbouring Monk swatches in linear RGB, with a small
    per-channel jitter (+-4 %) so that bodies do not share a swatch exactly. The Monk scale is used instead of
    Fitzpatrick's, which classifies sun reactivity rather than colour; it spans the same light-to-dark range.
    """
    t = float(rng.uniform(0.0, 1.0))
    swatches = np.array([hex_to_linear(h) for h in MONK_SKIN_TONES])
    x = t * (len(swatches) - 1)
    k = min(int(x), len(swatches) - 2)
    rgb = swatches[k] + (x - k) * (swatches[k + 1] - swatches[k])
    rgb = np.clip(rgb * rng.uniform(0.96, 1.04, size=3), 0.0, 1.0)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2])), t


def _random_colour(rng: np.random.Generator, sat: tuple[float, float],
                   val: tuple[float, float]) -> tuple[float, float, float]:
    h = rng.uniform(0.0, 1.0)
    s = rng.uniform(*sat)
    v = rng.uniform(*val)
    return srgb_to_linear(colorsys.hsv_to_rgb(h, s, v))


@dataclass(frozen=True)
class Appearance:
    """Material parameters per :data:`MATERIAL_GROUPS` group: linear-RGB base colour and roughness (0..1)."""

    colours: dict[str, tuple[float, float, float]]
    roughness: dict[str, float]
    skin_tone_t: float


def sample_appearance(rng: np.random.Generator | int) -> Appearance:
    """Draw an appearance: Monk-scale skin tone, random clothing and shoe colours (HSV in sRGB).

    Upper clothing: any hue, saturation 0.05-0.85, value 0.10-0.90; lower clothing: saturation 0.05-0.70,
    value 0.06-0.70; shoes: saturation 0-0.5, value 0.02-0.45. An int seed is mixed with
    :data:`APPEARANCE_STREAM`. Deterministic for a seed.
    """
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        rng = np.random.default_rng([int(rng), APPEARANCE_STREAM])
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator or an int seed, got {type(rng).__name__}")
    skin, t = sample_skin_tone(rng)
    colours = {
        "skin": skin,
        "upper_clothing": _random_colour(rng, (0.05, 0.85), (0.10, 0.90)),
        "lower_clothing": _random_colour(rng, (0.05, 0.70), (0.06, 0.70)),
        "shoes": _random_colour(rng, (0.0, 0.5), (0.02, 0.45)),
    }
    roughness = {
        "skin": float(rng.uniform(0.4, 0.6)),
        "upper_clothing": float(rng.uniform(0.55, 0.9)),
        "lower_clothing": float(rng.uniform(0.55, 0.9)),
        "shoes": float(rng.uniform(0.3, 0.8)),
    }
    return Appearance(colours=colours, roughness=roughness, skin_tone_t=t)
