"""Atmospheric extinction: Kim model (docs/physics.md#atmosphere).

Kim, McArthur, Korevaar, "Comparison of laser beam propagation at 785 nm and 1550 nm in
fog and haze for optical wireless communications", Proc. SPIE 4214 (2001):

    sigma = (3.912 / V) * (lambda / 550 nm)^(-q)        [1/km, V in km]

with the size-distribution exponent q = 1.6 (V > 50 km), 1.3 (6 < V <= 50),
0.16 V + 0.34 (1 < V <= 6), V - 0.5 (0.5 < V <= 1) and 0 (V <= 0.5). At 1064 nm:
V = 3 km gives 0.759/km, 4 km 0.512/km, 10 km 0.166/km. ``V = inf`` means no extinction.
One-way transmission over a path of length R is ``T = exp(-sigma R)``; a lidar return
carries ``T^2``.
"""
from __future__ import annotations

import math

import numpy as np

KOSCHMIEDER_CONTRAST = 3.912  # -ln(0.02): 2 % contrast threshold that defines visibility


def kim_exponent(visibility_km: float) -> float:
    """Kim's size-distribution exponent q for visibility ``V`` [km] (dimensionless)."""
    v = float(visibility_km)
    if not v > 0:
        raise ValueError(f"atmosphere.visibility_km: must be > 0, got {visibility_km!r}")
    if v > 50:
        return 1.6
    if v > 6:
        return 1.3
    if v > 1:
        return 0.16 * v + 0.34
    if v > 0.5:
        return v - 0.5
    return 0.0


def extinction_per_m(visibility_km: float, wavelength_nm: float = 1064.0) -> float:
    """Kim-model extinction coefficient sigma [1/m] for visibility ``V`` [km] at
    ``wavelength_nm``; 0 for ``V = inf``."""
    v = float(visibility_km)
    if math.isinf(v) and v > 0:
        return 0.0
    if not wavelength_nm > 0:
        raise ValueError(f"laser.wavelength_nm: must be > 0, got {wavelength_nm!r}")
    q = kim_exponent(v)
    sigma_per_km = (KOSCHMIEDER_CONTRAST / v) * (wavelength_nm / 550.0) ** (-q)
    return sigma_per_km / 1000.0


def transmission(range_m, visibility_km: float, wavelength_nm: float = 1064.0):
    """One-way transmission ``T = exp(-sigma R)`` over ``range_m`` [m] (scalar or array)."""
    sigma = extinction_per_m(visibility_km, wavelength_nm)
    if np.isscalar(range_m):
        return math.exp(-sigma * float(range_m))
    return np.exp(-sigma * np.asarray(range_m, dtype=float))
