"""Receiver optics: geometric defocus and diffraction blur of the signal image
(``sensor.focus_distance_m``, ``sensor.diffraction``; docs/physics_added.md#filter-and-receiver-optics).

Defocus (geometric optics, thin lens)
    A lens of aperture D focused at ``R_f`` images a point at range R as a uniform disc
    (pillbox) of angular diameter ``b = D |1/R - 1/R_f|`` (``1/R_f = 0`` when focused at
    infinity): 1.96 mrad, 4.0 pixels of 0.49 mrad, for D = 100 mm at 51 m focused at
    infinity. Its per-axis variance is ``b^2 / 16``.
Diffraction
    The Airy pattern ``(2 J1(v) / v)^2``, ``v = pi D theta / lambda``, first zero at
    ``1.22 lambda / D`` (13 urad = 0.026 px for 100 mm at 1064 nm), truncated at
    :data:`AIRY_TRUNCATION` first-zero radii (97.9 % of its energy) and renormalised.
Pixel kernel
    The renderer gives each pixel its area-averaged signal. Taking the radiance uniform
    within a pixel, the fraction of pixel 0's light that lands in pixel d is
    ``K(d) = integral PSF(u) Lambda(d_x - u_x) Lambda(d_y - u_y) du`` with the triangle
    ``Lambda = box * box`` (a delta PSF gives ``K = delta``). K is computed on a
    ``supersample``-times finer grid and normalised to 1: the blur conserves photons,
    except what it carries past the array's edge, which is lost as in the instrument.

The blur depends on range, so each TDC bin of the signal cube is blurred with the kernel
of its own range ``r_k`` (the returns of bin k come from r_k). The haze backscatter
(:mod:`sim.backscatter`) is not blurred: blurring a field uniform over the array changes
nothing but its outermost pixel rows.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

AIRY_TRUNCATION = 8.0  # first-zero radii kept of the Airy pattern
AIRY_FIRST_ZERO_V = 3.831705970207512  # first zero of J1
SUPERSAMPLE = 16


def defocus_blur_rad(aperture_diameter_m: float, range_m, focus_distance_m: float):
    """Angular diameter of the defocus disc ``D |1/R - 1/R_f|`` [rad] (R_f may be inf)."""
    if not focus_distance_m > 0:
        raise ValueError(f"sensor.focus_distance_m: must be > 0, got {focus_distance_m!r}")
    inv_f = 0.0 if math.isinf(focus_distance_m) else 1.0 / focus_distance_m
    r = np.asarray(range_m, float)
    out = aperture_diameter_m * np.abs(1.0 / np.maximum(r, 1e-9) - inv_f)
    return float(out) if out.ndim == 0 else out


def airy_first_zero_rad(wavelength_nm: float, aperture_diameter_m: float) -> float:
    """Angular radius of the Airy disc's first dark ring ``1.22 lambda / D`` [rad]."""
    return AIRY_FIRST_ZERO_V / math.pi * wavelength_nm * 1e-9 / aperture_diameter_m


def airy_pattern(radius, first_zero):
    """Airy intensity ``(2 J1(v) / v)^2`` at ``radius`` (same unit as ``first_zero``), 1 at 0."""
    from scipy.special import j1

    v = AIRY_FIRST_ZERO_V * np.asarray(radius, float) / first_zero
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(v > 1e-8, (2.0 * j1(v) / np.where(v > 1e-8, v, 1.0)) ** 2, 1.0)
    return a


def _fine_psf(blur_diameter_px: float, airy_zero_px: float, ss: int) -> tuple[np.ndarray, np.ndarray]:
    """The PSF on a grid of step 1/ss px (cell centres ``u = j / ss``): (u, psf) with
    psf summing to 1."""
    radius = blur_diameter_px / 2.0
    airy_on = airy_zero_px * ss >= 1.0
    extent = radius + (AIRY_TRUNCATION * airy_zero_px if airy_on else 0.0)
    n = int(math.ceil(extent * ss)) + 1
    u = np.arange(-n, n + 1) / ss
    rr = np.hypot(u[None, :], u[:, None])
    if radius * ss >= 0.5:  # the disc, anti-aliased by a linear ramp over one cell
        p = np.clip((radius - rr) * ss + 0.5, 0.0, 1.0)
    else:
        p = np.zeros_like(rr)
        p[n, n] = 1.0
    if airy_on:
        from scipy.signal import fftconvolve

        a = airy_pattern(rr, airy_zero_px) * (rr <= AIRY_TRUNCATION * airy_zero_px)
        p = np.clip(fftconvolve(p, a, mode="same"), 0.0, None)
    return u, p / p.sum()


@lru_cache(maxsize=4096)
def psf_kernel(blur_diameter_px: float, airy_zero_px: float = 0.0, supersample: int = SUPERSAMPLE) -> np.ndarray:
    """Pixel kernel ``K(d)`` (2R+1, 2R+1) float64, sum 1, centred, of a defocus disc of
    diameter ``blur_diameter_px`` and an Airy pattern of first-zero radius ``airy_zero_px``
    (both in pixels; 0 for none). Read-only (cached)."""
    if not (blur_diameter_px >= 0 and airy_zero_px >= 0):
        raise ValueError(f"psf_kernel: blur and Airy radius must be >= 0, got {blur_diameter_px!r}, {airy_zero_px!r}")
    u, p = _fine_psf(float(blur_diameter_px), float(airy_zero_px), int(supersample))
    r = int(math.ceil(float(u[-1]))) + 1
    d = np.arange(-r, r + 1, dtype=float)
    t = np.maximum(0.0, 1.0 - np.abs(d[:, None] - u[None, :]))  # (offsets, fine)
    k = t @ p @ t.T
    k[k < 1e-15] = 0.0
    k /= k.sum()
    # trim all-zero borders
    nz = np.flatnonzero(k.sum(axis=0) + k.sum(axis=1))
    m = min(nz[0], len(d) - 1 - nz[-1])
    if m > 0:
        k = k[m:-m, m:-m]
    k.flags.writeable = False
    return k


def blur_cube(signal: np.ndarray, blur_diameter_px: np.ndarray, airy_zero_px: float = 0.0) -> np.ndarray:
    """Blur each TDC bin of ``signal`` (H, W, K) with :func:`psf_kernel` of its own
    ``blur_diameter_px[k]``; bins without signal are left alone. Returns (H, W, K) of the
    input's dtype; light carried past the edge of the array is lost."""
    from scipy.ndimage import convolve

    s = np.asarray(signal)
    out = np.zeros_like(s)
    bins = np.flatnonzero(s.reshape(-1, s.shape[-1]).any(axis=0))
    for k in bins:
        ker = psf_kernel(round(float(blur_diameter_px[k]), 6), round(float(airy_zero_px), 6))
        if ker.shape == (1, 1):
            out[:, :, k] = s[:, :, k]
        else:
            out[:, :, k] = convolve(s[:, :, k].astype(np.float64), ker, mode="constant", cval=0.0)
    return out


def scenario_blur_px(scn, range_m) -> tuple[np.ndarray, float]:
    """(defocus diameter per range [px], Airy first-zero radius [px]) of ``scn.sensor``;
    zeros where the scenario leaves the effect off."""
    sen = scn.sensor
    ifov = sen.ifov_rad
    r = np.asarray(range_m, float)
    blur = (np.zeros_like(r) if sen.focus_distance_m is None
            else defocus_blur_rad(sen.aperture_diameter_m, r, sen.focus_distance_m) / ifov)
    airy = airy_first_zero_rad(scn.laser.wavelength_nm, sen.aperture_diameter_m) / ifov if sen.diffraction else 0.0
    return blur, airy


def blur_enabled(scn) -> bool:
    """Whether ``scn`` asks for any receiver blur."""
    return scn.sensor.focus_distance_m is not None or scn.sensor.diffraction
