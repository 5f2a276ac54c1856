"""Sensor and camera effects (datagen.render.sensor, the [sensor] config): bpy-free property tests
against independent oracles."""

from __future__ import annotations

import copy
import itertools
import math

import cv2
import numpy as np
import pytest

from datagen.core.cameras import KannalaBrandt, Pinhole
from datagen.dataset.config import DEFAULTS, ConfigError, load_config, validate
from datagen.dataset.sensor_config import draw_sensor
from datagen.render import sensor
from datagen.render.conversions import blackbody_rgb, linear_to_srgb8
from datagen.render.sensor import SensorParams

PINHOLE = Pinhole(fx=100.0, fy=100.0, cx=63.5, cy=47.5, width=128, height=96)
FISHEYE = KannalaBrandt(fx=40.0, fy=40.0, cx=63.5, cy=63.5, k=[0.0, 0.0], width=128, height=128, fov_deg=180.0)


def _image(seed: int = 0, h: int = 64, w: int = 80) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 0.8, (h, w, 3)).astype(np.float32)


def test_exposure_plus_one_ev_doubles_linear_values() -> None:
    x = _image()
    np.testing.assert_allclose(sensor.exposure(x, 1.0), 2.0 * x, rtol=1e-6)
    np.testing.assert_allclose(sensor.exposure(x, -2.0), 0.25 * x, rtol=1e-6)


@pytest.mark.parametrize("kelvin", [3500.0, 5000.0, 7500.0])
def test_white_balance_for_the_illuminant_makes_a_grey_card_grey(kelvin: float) -> None:
    # oracle: a grey card (albedo 0.18) lit by a black body of `kelvin`, relative to the render's D65-ish white
    card = 0.18 * np.asarray(blackbody_rgb(kelvin)) / np.asarray(blackbody_rgb(sensor.REFERENCE_K))
    out = card * sensor.white_balance_gains(kelvin)
    assert np.ptp(out) < 1e-9 * out.max() + 1e-12
    # and a grey card under the reference light takes the inverse cast, luminance preserved
    cast = sensor.white_balance(np.full((2, 2, 3), 0.5, np.float32), kelvin)[0, 0]
    assert float(sensor.LUMA @ cast) == pytest.approx(0.5, rel=1e-5)
    assert (cast[2] > cast[0]) == (kelvin < sensor.REFERENCE_K)  # a warm illuminant: the camera adds blue
    np.testing.assert_allclose(sensor.white_balance_gains(sensor.REFERENCE_K), 1.0, rtol=1e-9)


def test_noise_variance_follows_the_poisson_gaussian_model() -> None:
    gain, read = 1e-3, 4e-3
    levels = np.linspace(0.05, 0.8, 12)
    x = np.repeat(levels[:, None, None], 20000, axis=1)[:, :, None].repeat(3, axis=2)  # (12, 20000, 3)
    y = sensor.sensor_noise(x.astype(np.float32), gain, read, np.random.default_rng(1))
    var = y.reshape(12, -1).var(axis=1)
    slope, intercept = np.polyfit(levels, var, 1)
    assert slope == pytest.approx(gain, rel=0.05)
    assert intercept == pytest.approx(read ** 2, rel=0.25, abs=2e-6)
    np.testing.assert_allclose(y.reshape(12, -1).mean(axis=1), levels, atol=2e-3)


def test_vignetting_matches_its_formula_at_known_radii() -> None:
    rho = sensor.normalised_radius(PINHOLE)
    corner = math.hypot(63.5, 47.5)
    assert rho[47, 63] == pytest.approx(math.hypot(0.5, 0.5) / corner, abs=1e-9)
    assert rho[0, 0] == pytest.approx(1.0)
    assert rho[47, 0] == pytest.approx(math.hypot(63.5, 0.5) / corner)
    out = sensor.vignetting(np.ones((96, 128, 3), np.float32), rho, 0.4)
    for v, u in ((0, 0), (47, 0), (10, 100)):
        r = math.hypot(u - 63.5, v - 47.5) / corner
        np.testing.assert_allclose(out[v, u], 1 - 0.4 * r ** 2, rtol=1e-6)
    # fisheye: angle from the axis over fov/2 (equidistant f = 40: theta = r / 40)
    rho_f = sensor.normalised_radius(FISHEYE)
    assert rho_f[63, 63 + 32] == pytest.approx(math.hypot(31.5, 0.5) / 40 / (math.pi / 2), rel=1e-6)


def _dot_grid(h: int, w: int, centres: list[tuple[int, int]]) -> np.ndarray:
    img = np.zeros((h, w, 3), np.float32)
    for u, v in centres:
        cv2.circle(img, (u, v), 2, (1.0, 1.0, 1.0), -1)
    return img


def _centroid(channel: np.ndarray, u: int, v: int, half: int = 7) -> np.ndarray:
    patch = channel[v - half:v + half + 1, u - half:u + half + 1].astype(np.float64)
    m = cv2.moments(patch)
    return np.array([u - half + m["m10"] / m["m00"], v - half + m["m01"] / m["m00"]])


def test_chromatic_aberration_shifts_channel_centroids_radially_by_the_configured_amount() -> None:
    centre, radius, shift = (63.5, 63.5), 60.0, 1.0
    dots = [(u, v) for u in (20, 44, 64, 84, 108) for v in (20, 44, 64, 84, 108)]
    out = sensor.chromatic_aberration(_dot_grid(128, 128, dots), centre, radius, shift)
    for u, v in dots:
        g = _centroid(out[..., 1], u, v)
        radial = g - np.array(centre)
        r = np.linalg.norm(radial)
        expect = shift * r / radius
        for ch, sign in ((0, 1.0), (2, -1.0)):
            d = _centroid(out[..., ch], u, v) - g
            if r > 1:
                assert float(d @ radial / r) == pytest.approx(sign * expect, abs=0.05)
                assert abs(float(d[0] * radial[1] - d[1] * radial[0]) / r) < 0.05  # no tangential shift
    np.testing.assert_array_equal(out[..., 1], _dot_grid(128, 128, dots)[..., 1])


@pytest.mark.parametrize("quality", [95])
def test_jpeg_quality_lowers_psnr_monotonically_and_decodes(quality: int) -> None:
    srgb = linear_to_srgb8(cv2.GaussianBlur(_image(3, 96, 128), (0, 0), 1.5))
    psnr = [cv2.PSNR(srgb, sensor.jpeg(srgb, q)) for q in (95, 80, 60, 30, 10)]
    assert all(a > b for a, b in itertools.pairwise(psnr)), psnr
    ok, buf = cv2.imencode(".jpg", srgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    np.testing.assert_array_equal(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1], sensor.jpeg(srgb, quality))


def test_pipeline_is_deterministic_neutral_and_keeps_the_fisheye_outside_black() -> None:
    x = _image(5, 128, 128)
    assert SensorParams(seed=9).is_neutral
    np.testing.assert_array_equal(sensor.apply_sensor(x, SensorParams(seed=9), FISHEYE), linear_to_srgb8(x))
    p = SensorParams(exposure_ev=0.5, white_balance_k=4000.0, tint=0.02, vignetting=0.3,
                     chromatic_aberration_px=0.8, noise_gain=1e-3, read_noise=2e-3, jpeg_quality=70, seed=4)
    assert SensorParams.from_dict(p.to_dict()) == p
    valid = sensor.normalised_radius(FISHEYE) < 0.999
    a, b = sensor.apply_sensor(x, p, FISHEYE, valid), sensor.apply_sensor(x, p, FISHEYE, valid)
    np.testing.assert_array_equal(a, b)
    other_seed = SensorParams.from_dict({**p.to_dict(), "seed": 5})
    assert not np.array_equal(a, sensor.apply_sensor(x, other_seed, FISHEYE, valid))
    assert (a[~valid] == 0).all()
    with pytest.raises(ValueError, match="jpeg_quality"):
        SensorParams(jpeg_quality=101)


def test_sensor_config_defaults_off_presets_on_and_clear_errors() -> None:
    cfg = validate(copy.deepcopy(DEFAULTS), "defaults")
    plan = draw_sensor(cfg["sensor"], 7, fisheye=True)
    assert SensorParams.from_dict(plan["params"]).is_neutral and plan["shutter_s"] == 0.0
    for preset in ("external_pinhole", "external_fisheye", "egocentric_fisheye"):
        spec = load_config(preset)["sensor"]
        assert spec["jpeg_p"] > 0.5 and 0 < spec["motion_blur_p"] < 0.5
        draws = [draw_sensor(spec, s, preset != "external_pinhole") for s in range(200)]
        assert any(d["shutter_s"] > 0 for d in draws) and any(d["shutter_s"] == 0 for d in draws)
        ca = [d["params"]["chromatic_aberration_px"] for d in draws]
        assert (max(ca) > 0) == (preset != "external_pinhole")
        assert draw_sensor(spec, 3, True) == draw_sensor(spec, 3, True)
    bad = {"sensor": {"jpeg_p": 1.5}}, {"sensor": {"jpeg_quality": [90, 60]}}, {"sensor": {"blur": 1}}
    msgs = ("sensor.jpeg_p must be a probability", "low > high", "unknown key sensor.blur")
    for over, msg in zip(bad, msgs, strict=True):
        c = copy.deepcopy(DEFAULTS)
        c["sensor"].update(over["sensor"])
        with pytest.raises(ConfigError, match=msg):
            validate(c, "test")
