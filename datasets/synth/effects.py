"""Photometric effects of a camera profile: sensor resolution, defocus, motion blur, lighting, noise, JPEG.

Applied in the order light takes: the scene's lighting (global exposure gain, a brightness gradient
from a light on one side, a white-balance cast around the look's white balance, vignetting) and the
optics (a soft sensor, defocus, motion blur) act on the clean render, then sensor noise (read noise
plus shot noise that grows with brightness), then the JPEG encoder. None of them moves a pixel, so
the ground truth boxes from the ID buffer stay exact.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from .profiles import Profile

#: The mean luma auto-exposure brings a render to: the median over ward views in the default look
#: without metering (benchmarks/RESULTS.md), so that metering keeps the default look's brightness.
AE_TARGET = 116.0
AE_RANGE = (0.5, 2.0)  # a camera's metering range around its nominal gain


def metered_gain(image: np.ndarray) -> float:
    """The gain that brings ``image``'s mean luma (RGB ``uint8``) to AE_TARGET, clipped to AE_RANGE."""
    h, w = image.shape[:2]
    small = cv2.resize(image, (max(1, w // 8), max(1, h // 8)), interpolation=cv2.INTER_AREA)
    luma = float((small.reshape(-1, 3).astype(np.float32) @ np.float32([0.3, 0.59, 0.11])).mean())
    return float(np.clip(AE_TARGET / max(luma, 1.0), *AE_RANGE))


@lru_cache(maxsize=8)
def _grids(w: int, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = np.linspace(-1, 1, w, dtype=np.float32)
    ys = np.linspace(-1, 1, h, dtype=np.float32) * (h / w)
    r2 = (xs[None, :] ** 2 + ys[:, None] ** 2) / (1 + (h / w) ** 2)
    return xs, ys, r2.astype(np.float32)


def _motion_kernel(length: float, angle: float) -> np.ndarray:
    k = max(3, math.ceil(length) | 1)
    kernel = np.zeros((k, k), np.float32)
    c = (k - 1) / 2
    dx, dy = math.cos(angle) * (length - 1) / 2, math.sin(angle) * (length - 1) / 2
    cv2.line(
        kernel,
        (round((c - dx) * 16), round((c - dy) * 16)),
        (round((c + dx) * 16), round((c + dy) * 16)),
        1.0,
        1,
        cv2.LINE_AA,
        shift=4,
    )
    return kernel / kernel.sum()


def _uniform(rng: np.random.Generator, pair: tuple[float, float]) -> float:
    lo, hi = pair
    return float(lo) if lo == hi else float(rng.uniform(lo, hi))


def apply_effects(
    image: np.ndarray, rng: np.random.Generator, profile: Profile
) -> tuple[np.ndarray, dict[str, Any]]:
    """The profile's effects on an RGB ``uint8`` image; returns the new image and the sampled values."""
    h, w = image.shape[:2]
    params: dict[str, Any] = {}
    img = image
    if profile.downsample < 1:
        small = (max(8, round(w * profile.downsample)), max(8, round(h * profile.downsample)))
        img = cv2.resize(
            cv2.resize(img, small, interpolation=cv2.INTER_AREA), (w, h), interpolation=cv2.INTER_LINEAR
        )
    sigma = _uniform(rng, profile.defocus_sigma)
    if sigma > 0.3:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
        params["defocus_sigma"] = round(sigma, 3)
    if profile.motion_blur_prob > 0 and rng.random() < profile.motion_blur_prob:
        length = _uniform(rng, profile.motion_blur_px)
        angle = rng.uniform(0, math.pi) if profile.motion_blur_any_direction else rng.normal(0, 0.15)
        if length >= 1.5:
            img = cv2.filter2D(img, -1, _motion_kernel(length, angle), borderType=cv2.BORDER_REFLECT)
            params["motion_blur"] = [round(length, 2), round(math.degrees(angle), 1)]
    gain = _uniform(rng, profile.gain)
    if profile.auto_exposure:
        metered = metered_gain(img)
        gain *= metered
        params["auto_exposure"] = round(metered, 4)
    wb = np.asarray(profile.white_balance, dtype=np.float64)
    lit = (
        gain != 1.0
        or profile.gradient > 0
        or profile.vignette > 0
        or profile.color_cast > 0
        or profile.white_balance != (1.0, 1.0, 1.0)
    )
    noise_sigma = _uniform(rng, profile.noise_sigma)
    if not lit and noise_sigma <= 0 and profile.shot_noise <= 0:
        return np.ascontiguousarray(img), params
    xs, ys, r2 = _grids(w, h)
    img = np.ascontiguousarray(img)
    if lit:
        # a smooth gain field; 8-bit fixed point (1/128 steps) is far below the noise and keeps the
        # multiply in OpenCV's saturating uint8 path
        phi = rng.uniform(0, 2 * math.pi)
        g = rng.uniform(-1, 1) * profile.gradient
        cast = wb * (1 + rng.uniform(-1, 1, 3) * profile.color_cast)  # around the look's white balance
        field = (np.float32(g * math.cos(phi)) * xs)[None, :] + (np.float32(g * math.sin(phi)) * ys)[:, None]
        field = np.float32(128) * (1 + field) * (1 - np.float32(profile.vignette) * r2)
        field8 = cv2.cvtColor(np.clip(field, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2RGB)
        img = cv2.multiply(img, field8, scale=1 / 128)
        # exposure and white balance: one per-channel lookup table
        lut = np.clip(np.arange(256, dtype=np.float64)[:, None] * (gain * cast)[None, :] + 0.5, 0, 255)
        img = cv2.LUT(img, lut.astype(np.uint8).reshape(256, 1, 3))
        params.update(gain=round(gain, 4), gradient=round(g, 4), cast=[round(float(c), 4) for c in cast])
    if noise_sigma > 0 or profile.shot_noise > 0:
        # read noise plus shot noise, sd = read + shot * sqrt(I / 255), on the luma of each pixel;
        # a triangular variate (the sum of two uniform bytes, sd 104.5) stands in for the Gaussian
        a = np.frombuffer(rng.bytes(h * w), np.uint8).reshape(h, w)
        b = np.frombuffer(rng.bytes(h * w), np.uint8).reshape(h, w)
        tri = cv2.add(a, b, dtype=cv2.CV_32F)
        sd = cv2.sqrt(img[..., 1].astype(np.float32) * np.float32(1 / 255))
        sd = sd * np.float32(profile.shot_noise / 104.5) + np.float32(noise_sigma / 104.5)
        noise = (tri - np.float32(255)) * sd
        img = cv2.add(img, cv2.cvtColor(noise, cv2.COLOR_GRAY2RGB), dtype=cv2.CV_8U)
        params["noise_sigma"] = round(noise_sigma, 3)
    return img, params


def jpeg_quality(rng: np.random.Generator, profile: Profile) -> int:
    lo, hi = profile.jpeg_quality
    return int(lo) if lo == hi else int(rng.integers(lo, hi + 1))


def encode_jpeg(image_rgb: np.ndarray, quality: int) -> bytes:
    """Baseline JPEG bytes (libjpeg is deterministic for one image, quality and build)."""
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, int(quality), cv2.IMWRITE_JPEG_OPTIMIZE, 0],
    )
    if not ok:
        raise RuntimeError("OpenCV could not encode the image as JPEG")
    return buf.tobytes()
