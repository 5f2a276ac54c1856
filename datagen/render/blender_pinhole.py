"""Blender pinhole camera settings (sensor width, lens, shift, pixel aspect) for an OpenCV pinhole (bpy-free)."""

from __future__ import annotations

from dataclasses import dataclass

from datagen.core.cameras import (
    Pinhole,
)

#: Blender's limits on camera settings (hard limits of the RNA properties).
BLENDER_MIN_LENS_MM = 1.0
BLENDER_MAX_SHIFT = 10.0
BLENDER_MAX_PIXEL_ASPECT = 200.0


# =========================================================================== Blender pinhole camera


@dataclass(frozen=True)
class BlenderPinhole:
    """Blender camera and render settings that reproduce a pinhole model exactly.

    Derived from Cycles' view plane (``sensor_fit = 'HORIZONTAL'``; sensor width s, lens L
    in mm, image W x H, pixel aspect ax, ay, shifts sx, sy):

        fx = L W / s,   fy = fx ax / ay,
        cx = (W - 1)/2 - sx W,   cy = (H - 1)/2 + sy W ax / ay

    i.e. a shift moves the principal point by shift * s / L in tangent units. Blender
    clamps pixel aspects to [1, 200], so the smaller focal length takes aspect 1.

    Attributes:
        width, height: render resolution (pixels, 100 %).
        lens_mm, sensor_width_mm: ``Camera.lens`` and ``Camera.sensor_width``.
        shift_x, shift_y: ``Camera.shift_x`` / ``shift_y`` (fractions of the sensor width).
        pixel_aspect_x, pixel_aspect_y: ``RenderSettings.pixel_aspect_x`` / ``_y``.
        sensor_fit: always ``"HORIZONTAL"``.
    """

    width: int
    height: int
    lens_mm: float
    sensor_width_mm: float
    shift_x: float
    shift_y: float
    pixel_aspect_x: float
    pixel_aspect_y: float
    sensor_fit: str = "HORIZONTAL"

    def to_pinhole(self) -> Pinhole:
        """The pinhole model these settings render (inverse of :func:`blender_pinhole_params`)."""
        W, H = self.width, self.height
        fx = self.lens_mm * W / self.sensor_width_mm
        ratio = self.pixel_aspect_x / self.pixel_aspect_y
        return Pinhole(fx=fx, fy=fx * ratio, cx=(W - 1) / 2 - self.shift_x * W,
                       cy=(H - 1) / 2 + self.shift_y * W * ratio, width=W, height=H)


def blender_pinhole_params(model: Pinhole, sensor_width_mm: float = 36.0) -> BlenderPinhole:
    """Blender settings that render exactly the pinhole ``model`` (see :class:`BlenderPinhole`).

    Raises ValueError when Blender's limits (lens >= 1 mm, |shift| <= 10, pixel aspect <= 200)
    cannot represent the model.
    """
    if not isinstance(model, Pinhole) or model.width is None or model.height is None:
        raise ValueError("blender_pinhole_params: needs a Pinhole model with width and height")
    W, H = int(model.width), int(model.height)
    sensor = float(sensor_width_mm)
    lens = model.fx * sensor / W
    if lens < BLENDER_MIN_LENS_MM:  # very wide lens: widen the sensor instead
        lens = BLENDER_MIN_LENS_MM
        sensor = lens * W / model.fx
    ratio = model.fy / model.fx
    ax, ay = (ratio, 1.0) if ratio >= 1.0 else (1.0, 1.0 / ratio)
    shift_x = ((W - 1) / 2 - model.cx) / W
    shift_y = (model.cy - (H - 1) / 2) / (W * ratio)
    if max(ax, ay) > BLENDER_MAX_PIXEL_ASPECT:
        raise ValueError(f"pinhole: fx={model.fx:g}, fy={model.fy:g} need a pixel aspect above "
                         f"{BLENDER_MAX_PIXEL_ASPECT:g}")
    if max(abs(shift_x), abs(shift_y)) > BLENDER_MAX_SHIFT:
        raise ValueError(f"pinhole: cx={model.cx:g}, cy={model.cy:g} need a lens shift beyond {BLENDER_MAX_SHIFT:g}")
    return BlenderPinhole(width=W, height=H, lens_mm=lens, sensor_width_mm=sensor, shift_x=shift_x,
                          shift_y=shift_y, pixel_aspect_x=ax, pixel_aspect_y=ay)
