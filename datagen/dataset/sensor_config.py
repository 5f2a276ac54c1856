"""The ``[sensor]`` config section (bpy-free): defaults, validation and the per-sample draw.

Each effect of :mod:`datagen.render.sensor` (and the motion blur, rendered by Cycles) is on for a
sample with its probability ``*_p`` and then draws its value uniformly from its ``[low, high]``
range. Every probability is 0 by default (a config without ``[sensor]`` renders the ideal camera);
the presets turn mild effects on. Draws come from the sample's own stream ``default_rng([seed, 6])``,
so the plan's other draws are the same with or without them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from datagen.render.sensor import REFERENCE_K, SensorParams

#: Every key of ``[sensor]`` with its default (all effects off).
SENSOR_DEFAULTS: dict[str, Any] = {
    "exposure_p": 0.0,                      # probability of an exposure shift
    "exposure_ev": [-1.0, 1.0],             # stops
    "white_balance_p": 0.0,
    "white_balance_k": [3500.0, 7500.0],    # kelvin the camera white-balances for (6500 = neutral)
    "tint": [-0.05, 0.05],                  # green-magenta tint of the white balance
    "vignetting_p": 0.0,
    "vignetting": [0.1, 0.4],               # light lost at the image corner / the fisheye's fov edge
    "chromatic_aberration_p": 0.0,          # fisheye models only (pinhole samples never get it)
    "chromatic_aberration_px": [0.2, 1.0],  # red/blue radial shift at the image-circle edge, pixels
    "noise_p": 0.0,
    "noise_gain": [2e-4, 2e-3],             # linear value of one photo-electron (1 / electrons at white)
    "read_noise": [5e-4, 3e-3],             # read-noise standard deviation, linear units
    "jpeg_p": 0.0,
    "jpeg_quality": [60, 95],               # integers 1..100
    "motion_blur_p": 0.0,                   # Cycles motion blur over the neighbouring mocap frames
    "motion_blur_shutter_s": [0.01, 0.04],  # shutter time, seconds (centred on the labelled frame)
}

_BOUNDS: dict[str, tuple[float, float]] = {
    "exposure_ev": (-6.0, 6.0), "white_balance_k": (1000.0, 40000.0), "tint": (-0.5, 0.5),
    "vignetting": (0.0, 0.95), "chromatic_aberration_px": (0.0, 5.0), "noise_gain": (0.0, 0.1),
    "read_noise": (0.0, 0.1), "jpeg_quality": (1, 100), "motion_blur_shutter_s": (0.0, 0.5),
}


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_sensor(spec: Any, path: str, error: type[Exception]) -> dict[str, Any]:
    """The ``[sensor]`` table merged with :data:`SENSOR_DEFAULTS`, checked; raises ``error`` naming the key."""
    if not isinstance(spec, dict):
        raise error(f"{path}: [sensor] must be a table")
    unknown = sorted(set(spec) - set(SENSOR_DEFAULTS))
    if unknown:
        raise error(f"{path}: unknown key sensor.{unknown[0]}; valid keys in [sensor]: {', '.join(SENSOR_DEFAULTS)}")
    out = {**SENSOR_DEFAULTS, **spec}
    for key, value in out.items():
        if key.endswith("_p"):
            if not _number(value) or not 0.0 <= value <= 1.0:
                raise error(f"{path}: sensor.{key} must be a probability in [0, 1], got {value!r}")
            continue
        low, high = _BOUNDS[key]
        if not isinstance(value, list) or len(value) != 2 or not all(_number(v) for v in value):
            raise error(f"{path}: sensor.{key} must be a [low, high] pair of numbers, got {value!r}")
        if value[0] > value[1]:
            raise error(f"{path}: sensor.{key} = {value!r} has low > high")
        if value[0] < low or value[1] > high:
            raise error(f"{path}: sensor.{key} = {value!r} must lie within [{low}, {high}]")
    if not all(isinstance(v, int) for v in out["jpeg_quality"]):
        raise error(f"{path}: sensor.jpeg_quality must be integers in [1, 100], got {out['jpeg_quality']!r}")
    return out


def draw_sensor(spec: dict[str, Any], seed: int, fisheye: bool) -> dict[str, Any]:
    """The sensor effects of the sample of seed ``seed`` (``spec``: a checked ``[sensor]``).

    Returns ``{"params": SensorParams.to_dict() without "order", "shutter_s": seconds (0: no motion blur)}``.
    Every probability and range is drawn whether used or not, so changing one effect's probability
    leaves the other effects' values as they were.
    """
    rng = np.random.default_rng([int(seed), 6])

    def draw(name: str, key: str) -> tuple[bool, float]:
        on = bool(rng.uniform() < float(spec[f"{name}_p"]))
        return on, float(rng.uniform(*spec[key]))

    ev_on, ev = draw("exposure", "exposure_ev")
    wb_on = bool(rng.uniform() < float(spec["white_balance_p"]))
    kelvin, tint = float(rng.uniform(*spec["white_balance_k"])), float(rng.uniform(*spec["tint"]))
    vig_on, vig = draw("vignetting", "vignetting")
    ca_on = bool(rng.uniform() < float(spec["chromatic_aberration_p"])) and fisheye
    ca = float(rng.uniform(*spec["chromatic_aberration_px"]))
    noise_on = bool(rng.uniform() < float(spec["noise_p"]))
    gain = float(math.exp(rng.uniform(*np.log(np.maximum(spec["noise_gain"], 1e-12)))))  # log-uniform (ISO)
    read = float(rng.uniform(*spec["read_noise"]))
    jpeg_on = bool(rng.uniform() < float(spec["jpeg_p"]))
    quality = int(rng.integers(spec["jpeg_quality"][0], spec["jpeg_quality"][1] + 1))
    blur_on = bool(rng.uniform() < float(spec["motion_blur_p"]))
    shutter = float(rng.uniform(*spec["motion_blur_shutter_s"]))
    params = SensorParams(
        exposure_ev=ev if ev_on else 0.0,
        white_balance_k=kelvin if wb_on else REFERENCE_K, tint=tint if wb_on else 0.0,
        vignetting=vig if vig_on else 0.0, chromatic_aberration_px=ca if ca_on else 0.0,
        noise_gain=gain if noise_on else 0.0, read_noise=read if noise_on else 0.0,
        jpeg_quality=quality if jpeg_on else 0, seed=int(rng.integers(1 << 62)))
    d = params.to_dict()
    d.pop("order")
    return {"params": d, "shutter_s": shutter if blur_on else 0.0}
