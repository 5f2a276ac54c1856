"""Joint heatmaps, shared by both estimators: soft-argmax, cells -> pixels, Gaussian targets and their loss."""

from __future__ import annotations

import torch


def soft_argmax(heatmaps: torch.Tensor, beta: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Differentiable peak location of heatmaps.

    Args:
        heatmaps: (B, J, h, w).
        beta: inverse temperature: weights are softmax(beta * heatmap) over the h x w cells.

    Returns:
        ``(coords, confidence)``: (B, J, 2) expected (x, y) in heatmap cells (0 = centre of the
        first cell) and (B, J) the heatmap maxima clamped to [0, 1].
    """
    B, J, h, w = heatmaps.shape
    flat = heatmaps.reshape(B, J, h * w)
    weights = torch.softmax(beta * flat, dim=-1).reshape(B, J, h, w)
    xs = torch.arange(w, dtype=heatmaps.dtype, device=heatmaps.device)
    ys = torch.arange(h, dtype=heatmaps.dtype, device=heatmaps.device)
    x = (weights.sum(dim=2) * xs).sum(dim=-1)
    y = (weights.sum(dim=3) * ys).sum(dim=-1)
    conf = flat.amax(dim=-1).clamp(0.0, 1.0)
    return torch.stack([x, y], dim=-1), conf


def heatmap_to_pixels(coords: torch.Tensor, heatmap_size: tuple[int, int],
                      image_size: tuple[int, int]) -> torch.Tensor:
    """Heatmap cells (..., 2) -> pixels of the input image (cell i covers pixels [s i - 0.5, s (i+1) - 0.5))."""
    sx = image_size[0] / heatmap_size[0]
    sy = image_size[1] / heatmap_size[1]
    return (coords + 0.5) * coords.new_tensor([sx, sy]) - 0.5


# --------------------------------------------------------------------------- heatmaps


def heatmap_targets(joints_2d: torch.Tensor, visibility: torch.Tensor, image_size: tuple[int, int],
                    heatmap_size: tuple[int, int], sigma: float = 2.0,
                    window: int = 13) -> tuple[torch.Tensor, torch.Tensor]:
    """Gaussian target heatmaps for 2D joints.

    Each joint's Gaussian is centred at its exact (sub-cell) position on the heatmap grid and cut
    to the ``window`` x ``window`` cells around the nearest cell (13 x 13 = +-3 sigma for sigma 2);
    its value is 1 where the joint falls on a cell centre.

    Args:
        joints_2d: (B, J, 2) pixels of an image of ``image_size`` (W, H), OpenCV convention.
        visibility: (B, J) label visibility (0 outside the image, 1 occluded, 2 visible).
        image_size, heatmap_size: (W, H) and (w, h); heatmap cell i covers image pixels
            [s i - 0.5, s (i + 1) - 0.5) with s = W / w.

    Returns:
        ``(targets, weights)``: (B, J, h, w) float targets and (B, J) weights, 1 for joints with
        visibility > 0 whose nearest cell lies on the grid, else 0 (their target is all zero).
    """
    W, H = image_size
    w, h = heatmap_size
    radius = window // 2
    mu = (joints_2d + 0.5) * joints_2d.new_tensor([w / W, h / H]) - 0.5  # (B, J, 2) in cells
    centre = torch.floor(mu + 0.5)
    xs = torch.arange(w, dtype=joints_2d.dtype, device=joints_2d.device)
    ys = torch.arange(h, dtype=joints_2d.dtype, device=joints_2d.device)
    dx = xs - mu[..., 0:1]
    dy = ys - mu[..., 1:2]
    gx = torch.exp(-dx * dx / (2 * sigma * sigma)) * ((xs - centre[..., 0:1]).abs() <= radius)
    gy = torch.exp(-dy * dy / (2 * sigma * sigma)) * ((ys - centre[..., 1:2]).abs() <= radius)
    on_grid = (centre[..., 0] >= 0) & (centre[..., 0] <= w - 1) & (centre[..., 1] >= 0) & (centre[..., 1] <= h - 1)
    weights = ((visibility > 0) & on_grid & torch.isfinite(mu).all(dim=-1)).to(joints_2d.dtype)
    targets = gy[..., :, None] * gx[..., None, :] * weights[..., None, None]
    return torch.nan_to_num(targets), weights


def heatmap_loss(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Mean over (B, J, h, w) of weights * (pred - target)^2 (Simple-Baselines style MSE)."""
    return ((pred - target) ** 2 * weights[..., None, None]).mean()


__all__ = [
    "heatmap_loss",
    "heatmap_targets",
    "heatmap_to_pixels",
    "soft_argmax"
]
