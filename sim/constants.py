"""Physical constants (SI, CODATA 2018 exact values) and small unit helpers."""
from __future__ import annotations

C_M_PER_S = 299_792_458.0  # speed of light in vacuum [m/s]
H_J_S = 6.626_070_15e-34  # Planck constant [J s]
LUMINOUS_EFFICACY_LM_PER_W = 110.0  # daylight, docs/physics.md#background-light (E = E_v / 110 lm/W)
FWHM_PER_SIGMA = 2.354_820_045  # 2 sqrt(2 ln 2)


def photon_energy_j(wavelength_nm: float) -> float:
    """Photon energy h c / lambda [J] (1.867e-19 J at 1064 nm)."""
    return H_J_S * C_M_PER_S / (wavelength_nm * 1e-9)


def range_to_opl(range_m: float) -> float:
    """Optical path length [m] of a round trip to ``range_m`` (co-located laser): 2 R."""
    return 2.0 * range_m


def tof_to_range(t_s):
    """Range [m] from time of flight [s]: R = c t / 2."""
    return C_M_PER_S * t_s / 2.0
