"""Single-scatter return of the haze (``atmosphere.backscatter``; docs/physics_added.md).

The air between the sensor and the end of the range gate scatters part of every pulse
back. For the co-located (monostatic, co-axial) flood beam of :mod:`sim.render`, the
expected photons per pulse at a pixel from the range shell ``[r, r + dr]`` are
(docs/physics_added.md#atmospheric-backscatter;
Measures, Laser Remote Sensing, 1984, eq. 7.2)::

    dN = I_0 f(theta_pix) beta_pi O(pixel) Omega_pix A_rx eta_rx T(r)^2 / (h nu r^2) dr

with ``I_0 f(theta)`` the beam's radiant intensity towards the pixel [J/sr], the volume
backscatter coefficient ``beta_pi = sigma / S`` [1/(m sr)] from the Kim extinction sigma
and the lidar ratio S (``atmosphere.lidar_ratio_sr``), ``T(r) = exp(-sigma r)``. The
overlap O of beam and pixel is the beam profile averaged over the pixel's field of view
(the laser shares the receiver's axis and origin: O does not depend on r, and is 1 for
the default top-hat beam that covers the whole 1.8 deg FOV). The volume seen by a pixel
in the shell is ``r^2 Omega_pix dr``, which cancels one ``1/r^2``; the return carries the
other and ``T^2``. Per TDC bin the shell integral is exact:
``integral T^2 / r^2 dr = [-exp(-2 sigma r) / r + 2 sigma E1(2 sigma r)]``. The pulse
shape then spreads it in time like any other return (the renderer's fine grid and
Gaussian kernel), and only what falls in the gate counts. Shells nearer than
:data:`MIN_RANGE_M` are left out (a real co-axial receiver's central obscuration hides
them; 1 / r^2 diverges at r = 0).

A surface in a pixel hides the air behind it: a pixel covered to the fraction c by
surfaces at the (mean) distance d gets ``(1 - c)`` of the air beyond d (one surface per
pixel: exact; several: the mean distance stands for all).

Multiple scattering is neglected (optical depth to the gate end 2 sigma R ~ 0.1 at
V = 3 km and 70 m).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import exp1

MIN_RANGE_M = 1.0


def backscatter_coefficient(extinction_per_m: float, lidar_ratio_sr: float) -> float:
    """Volume backscatter coefficient ``beta_pi = sigma / S`` [1/(m sr)]."""
    if not lidar_ratio_sr > 0:
        raise ValueError(f"atmosphere.lidar_ratio_sr: must be > 0, got {lidar_ratio_sr!r}")
    if not extinction_per_m >= 0:
        raise ValueError(f"extinction_per_m: must be >= 0, got {extinction_per_m!r}")
    return extinction_per_m / lidar_ratio_sr


def shell_integral(r0, r1, extinction_per_m: float):
    """``integral_{r0}^{r1} exp(-2 sigma r) / r^2 dr`` [1/m], exact, element-wise; ranges
    below :data:`MIN_RANGE_M` are clipped to it."""
    r0 = np.maximum(np.asarray(r0, float), MIN_RANGE_M)
    r1 = np.maximum(np.asarray(r1, float), MIN_RANGE_M)
    a = 2.0 * float(extinction_per_m)
    if a == 0.0:
        return 1.0 / r0 - 1.0 / r1

    def prim(r):
        return -np.exp(-a * r) / r + a * exp1(a * r)

    return prim(r1) - prim(r0)


def photons_per_shell(r0, r1, *, intensity_j_per_sr, extinction_per_m: float, lidar_ratio_sr: float,
                      photons_per_exposure: float):
    """Closed form: expected backscatter photons per pulse at a pixel (before PDE and fill)
    from the shells ``[r0, r1]`` [m], for an intensity ``I_0 f O`` towards the pixel [J/sr]
    and ``photons_per_exposure = A_rx Omega_pix eta_rx / (h nu)``."""
    beta = backscatter_coefficient(extinction_per_m, lidar_ratio_sr)
    return intensity_j_per_sr * beta * photons_per_exposure * shell_integral(r0, r1, extinction_per_m)


@dataclass(frozen=True)
class BackscatterCube:
    """The backscatter photons per pulse per TDC bin of one frame, compactly:
    ``overlap[y, x] * profile[k]`` for unobstructed pixels, and explicit rows for the
    pixels a surface partly hides.

    Attributes
    ----------
    profile : (K,) float64
        Photons per pulse per bin at a pixel of overlap 1 with nothing in the way.
    overlap : (H, W) float64
        Beam-profile overlap of each pixel (1 for the top-hat beam over the FOV).
    rows : (n,) int64
        Flat pixel indices (y * W + x) of the partly hidden pixels.
    row_values : (n, K) float64
        Their photons per pulse per bin.
    """

    profile: np.ndarray
    overlap: np.ndarray
    rows: np.ndarray
    row_values: np.ndarray

    def dense(self) -> np.ndarray:
        """(H, W, K) float32 photons per pulse per bin (before PDE and fill)."""
        h, w = self.overlap.shape
        out = self.overlap.reshape(-1, 1) * self.profile[None, :]
        out[self.rows] = self.row_values
        return out.reshape(h, w, -1).astype(np.float32)

    def per_pulse(self) -> np.ndarray:
        """(H, W) float64 photons per pulse summed over the gate."""
        h, w = self.overlap.shape
        out = self.overlap.reshape(-1) * self.profile.sum()
        out[self.rows] = self.row_values.sum(axis=1)
        return out.reshape(h, w)


def fine_profile(fine_range_lo_m: np.ndarray, fine_width_m: float, *, intensity_j_per_sr: float,
                 extinction_per_m: float, lidar_ratio_sr: float, photons_per_exposure: float) -> np.ndarray:
    """Photons per pulse in each fine range bin ``[lo, lo + width]`` (before the pulse shape)."""
    lo = np.asarray(fine_range_lo_m, float)
    return photons_per_shell(lo, lo + fine_width_m, intensity_j_per_sr=intensity_j_per_sr,
                             extinction_per_m=extinction_per_m, lidar_ratio_sr=lidar_ratio_sr,
                             photons_per_exposure=photons_per_exposure)


def hidden_fraction(fine_range_lo_m: np.ndarray, fine_width_m: float, coverage, distance_m) -> np.ndarray:
    """(n, F) fraction of each fine bin hidden behind a surface covering ``coverage`` (n,)
    of a pixel at ``distance_m`` (n,): c times the part of the bin beyond d."""
    lo = np.asarray(fine_range_lo_m, float)[None, :]
    d = np.asarray(distance_m, float)[:, None]
    beyond = np.clip((lo + fine_width_m - d) / fine_width_m, 0.0, 1.0)
    return np.asarray(coverage, float)[:, None] * beyond

