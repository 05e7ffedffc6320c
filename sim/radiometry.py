"""Closed-form radiometry of the 1064 nm Gm-APD lidar (docs/physics.md#lidar-equation), shared by the
renderer and the tests.

Every photon count here is *at the pixel*, before the detector's photon detection
efficiency and fill factor (the detector applies ``pde * fill_factor``).

Laser (one pulse)
    ``h nu = h c / lambda``; ``N_tx = E_p eta_tx / (h nu)``; radiant intensity
    ``I(theta) = I_0 f(theta)`` with ``I_0 = E_p eta_tx / Omega_beam`` [J/sr] and the
    beam profile ``f``:

    * ``"tophat"`` (default): ``f = 1`` inside the cone of full angle ``divergence``,
      ``Omega_beam = 2 pi (1 - cos(divergence / 2))``;
    * ``"gaussian"``: ``f = exp(-2 theta^2 / theta_e^2)`` with the 1/e^2 half angle
      ``theta_e = divergence / 2``, truncated at ``2 theta_e`` (f = 3.4e-4 there), and
      ``Omega_beam = integral of f over the sphere`` (about ``pi theta_e^2 / 2``).

Return from an extended Lambertian surface that fills a pixel (docs/physics.md#lidar-equation)
    ``N_sig = (I / R^2) cos(theta_i) (rho / pi) A_rx Omega_pix eta_rx T^2 / (h nu)``,
    ``Omega_pix = ifov^2``. The renderer's mapping from a mitransient bin (radiant
    exposure per steradian, J m^-2 sr^-1, when the emitter intensity is in J/sr) is
    ``photons = L_bin A_rx Omega_pix eta_rx / (h nu)`` (:func:`photons_per_exposure`).

Background (docs/physics.md#background-light)
    ``E = E_v / 110 lm/W``; ``E_lambda = 0.632 E / 1000`` [W m^-2 nm^-1] (ASTM G173 global
    tilt at 1064 nm). Overcast: a uniform dome of radiance ``E_lambda / pi``. Clear:
    diffuse sky ``0.05 W m^-2 sr^-1 nm^-1`` (Xian et al., Opt. Express 28, 23829, 2020)
    plus a directional sun carrying the rest of the global irradiance (see
    :func:`sky_model`). Rate in a pixel:
    ``B = L_lambda d_lambda A_rx Omega_pix eta_rx / (h nu)`` [photons/s].

``eta_rx`` is ``sensor.optics_transmission`` (the band-pass filter only sets
``d_lambda``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constants import LUMINOUS_EFFICACY_LM_PER_W, photon_energy_j

__all__ = [
    "photon_energy_j", "photons_per_pulse", "beam_solid_angle_sr", "beam_profile",
    "beam_cutoff_rad", "radiant_intensity_j_per_sr",
    "lidar_signal_photons", "photons_per_exposure", "solar_spectral_irradiance",
    "SkyModel", "sky_model", "sun_direction", "background_rate_hz", "CLEAR_SKY_RADIANCE",
    "SOLAR_IRRADIANCE_1064_PER_KW", "scenario_intensity_j_per_sr", "scenario_photons_per_exposure",
    "scenario_sky", "scenario_background_rate_hz",
]

SOLAR_IRRADIANCE_1064_PER_KW = 0.632  # W m^-2 nm^-1 at 1064 nm per 1000 W m^-2 total (ASTM G173)
CLEAR_SKY_RADIANCE = 0.05  # W m^-2 sr^-1 nm^-1 at 1064 nm, clear sky (Xian et al. 2020)
SOLAR_TABLE_TOLERANCE_NM = 5.0  # the solar value is tabulated at 1063-1065 nm only
GAUSSIAN_TRUNCATION = 2.0  # gaussian beam truncated at this many 1/e^2 half angles


def photons_per_pulse(pulse_energy_j: float, transmission: float, wavelength_nm: float) -> float:
    """Transmitted photons per pulse ``N_tx = E_p eta_tx / (h nu)``."""
    return pulse_energy_j * transmission / photon_energy_j(wavelength_nm)


def _check_profile(profile: str) -> None:
    if profile not in ("tophat", "gaussian"):
        raise ValueError(f"laser.profile: must be 'tophat' or 'gaussian', got {profile!r}")


def beam_cutoff_rad(divergence_deg: float, profile: str = "tophat") -> float:
    """Half angle [rad] beyond which the beam carries no intensity."""
    _check_profile(profile)
    half = math.radians(divergence_deg) / 2
    return half if profile == "tophat" else GAUSSIAN_TRUNCATION * half


def beam_profile(theta_rad, divergence_deg: float, profile: str = "tophat"):
    """Relative radiant intensity ``f(theta)`` (1 on the axis) at angle ``theta_rad``
    [rad] from the beam axis (scalar or array)."""
    _check_profile(profile)
    theta = np.asarray(theta_rad, dtype=float)
    half = math.radians(divergence_deg) / 2
    if profile == "tophat":
        f = (theta <= half).astype(float)
    else:
        f = np.where(theta <= GAUSSIAN_TRUNCATION * half, np.exp(-2.0 * theta**2 / half**2), 0.0)
    return float(f) if f.ndim == 0 else f


def beam_solid_angle_sr(divergence_deg: float, profile: str = "tophat") -> float:
    """Effective solid angle ``Omega_beam = integral f dOmega`` [sr] of the beam.

    Top-hat: ``2 pi (1 - cos(divergence / 2))``. Gaussian: numerical integral of
    ``f(theta) 2 pi sin(theta) dtheta`` up to the truncation angle.
    """
    _check_profile(profile)
    half = math.radians(divergence_deg) / 2
    if profile == "tophat":
        return 2 * math.pi * (1 - math.cos(half))
    from scipy.integrate import quad

    cut = GAUSSIAN_TRUNCATION * half
    val, _ = quad(lambda t: math.exp(-2 * t * t / (half * half)) * 2 * math.pi * math.sin(t), 0.0, cut,
                  epsabs=0, epsrel=1e-10)
    return val


def radiant_intensity_j_per_sr(pulse_energy_j: float, transmission: float, divergence_deg: float,
                               profile: str = "tophat") -> float:
    """On-axis radiant intensity per pulse ``I_0 = E_p eta_tx / Omega_beam`` [J/sr]."""
    return pulse_energy_j * transmission / beam_solid_angle_sr(divergence_deg, profile)


def lidar_signal_photons(*, intensity_j_per_sr, range_m, incidence_rad, reflectance,
                         aperture_area_m2: float, pixel_solid_angle_sr: float,
                         optics_transmission: float, wavelength_nm: float,
                         transmission_one_way=1.0):
    """Signal photons per pulse at one pixel filled by a Lambertian surface (docs/physics.md#lidar-equation).

    ``N_sig = (I / R^2) cos(theta_i) (rho / pi) A_rx Omega_pix eta_rx T^2 / (h nu)``.

    Parameters are scalars or broadcastable arrays: ``intensity_j_per_sr`` the intensity
    towards the surface [J/sr], ``range_m`` [m], ``incidence_rad`` the angle between the
    surface normal and the direction to the (co-located) laser [rad], ``reflectance``
    rho, ``transmission_one_way`` T. Returns photons per pulse (before PDE and fill).
    """
    cos_i = np.maximum(np.cos(incidence_rad), 0.0)
    irradiance = np.asarray(intensity_j_per_sr) / np.asarray(range_m, dtype=float) ** 2 * cos_i  # J/m^2
    radiance = irradiance * np.asarray(reflectance) / math.pi  # J m^-2 sr^-1
    n = radiance * np.asarray(transmission_one_way) ** 2 * photons_per_exposure(
        aperture_area_m2=aperture_area_m2, pixel_solid_angle_sr=pixel_solid_angle_sr,
        optics_transmission=optics_transmission, wavelength_nm=wavelength_nm)
    return float(n) if np.ndim(n) == 0 else n


def photons_per_exposure(*, aperture_area_m2: float, pixel_solid_angle_sr: float,
                         optics_transmission: float, wavelength_nm: float) -> float:
    """Photons at the pixel per unit radiant exposure per steradian [photons / (J m^-2 sr^-1)]:
    ``A_rx Omega_pix eta_rx / (h nu)``. Multiplied by a radiance [W m^-2 sr^-1] it gives
    a photon rate [1/s]."""
    return aperture_area_m2 * pixel_solid_angle_sr * optics_transmission / photon_energy_j(wavelength_nm)


def _check_solar_wavelength(wavelength_nm: float) -> None:
    if abs(wavelength_nm - 1064.0) > SOLAR_TABLE_TOLERANCE_NM:
        raise ValueError(
            "laser.wavelength_nm: the background model tabulates solar irradiance at 1064 nm "
            f"only (ASTM G173), got {wavelength_nm!r}")


def solar_spectral_irradiance(illuminance_lux: float, wavelength_nm: float = 1064.0) -> float:
    """Global spectral irradiance ``E_lambda = 0.632 (E_v / 110) / 1000`` [W m^-2 nm^-1]
    from the illuminance ``E_v`` [lux] (docs/physics.md#background-light)."""
    if illuminance_lux < 0:
        raise ValueError(f"atmosphere.illuminance_lux: must be >= 0, got {illuminance_lux!r}")
    _check_solar_wavelength(wavelength_nm)
    total_w_m2 = illuminance_lux / LUMINOUS_EFFICACY_LM_PER_W
    return SOLAR_IRRADIANCE_1064_PER_KW * total_w_m2 / 1000.0


@dataclass(frozen=True)
class SkyModel:
    """Ambient light at the laser wavelength.

    Attributes
    ----------
    sky_radiance : float
        Radiance of the (uniform) sky dome [W m^-2 sr^-1 nm^-1]; what a sky pixel sees.
    sun_irradiance : float
        Direct solar spectral irradiance on a surface facing the sun [W m^-2 nm^-1]
        (0 for an overcast sky or a sun below the horizon).
    sun_direction : (3,) float64
        Unit vector from the scene towards the sun (world: x east, y north, z up).
    """

    sky_radiance: float
    sun_irradiance: float
    sun_direction: np.ndarray


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards the sun, azimuth from north towards east (x east, y north, z up)."""
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


def sky_model(illuminance_lux: float, sky: str = "overcast", *, sun_elevation_deg: float = 45.0,
              sun_azimuth_deg: float = 180.0, wavelength_nm: float = 1064.0) -> SkyModel:
    """Sky radiance and sun irradiance from the illuminance (docs/physics.md#background-light).

    * ``"overcast"``: uniform dome ``L = E_lambda / pi``, no sun.
    * ``"clear"``: diffuse sky ``L = min(0.05, E_lambda / pi)`` W m^-2 sr^-1 nm^-1 and a
      sun that carries the rest of the global horizontal irradiance:
      ``E_sun = (E_lambda - pi L) / sin(elevation)`` on a surface facing it (0 when the
      sun is at or below the horizon; then the whole ``E_lambda`` is diffuse).
    """
    e_lambda = solar_spectral_irradiance(illuminance_lux, wavelength_nm)
    s = sun_direction(sun_elevation_deg, sun_azimuth_deg)
    if sky == "overcast":
        return SkyModel(e_lambda / math.pi, 0.0, s)
    if sky != "clear":
        raise ValueError(f"atmosphere.sky: must be 'overcast' or 'clear', got {sky!r}")
    sin_el = math.sin(math.radians(sun_elevation_deg))
    if sin_el <= 1e-6:
        return SkyModel(e_lambda / math.pi, 0.0, s)
    l_sky = min(CLEAR_SKY_RADIANCE, e_lambda / math.pi)
    return SkyModel(l_sky, (e_lambda - math.pi * l_sky) / sin_el, s)


def background_rate_hz(radiance, *, filter_bandwidth_nm: float, aperture_area_m2: float,
                       pixel_solid_angle_sr: float, optics_transmission: float,
                       wavelength_nm: float):
    """Background photon rate at a pixel ``L d_lambda A_rx Omega_pix eta_rx / (h nu)`` [1/s]
    for the spectral radiance ``radiance`` [W m^-2 sr^-1 nm^-1] it sees (scalar or array)."""
    k = filter_bandwidth_nm * photons_per_exposure(
        aperture_area_m2=aperture_area_m2, pixel_solid_angle_sr=pixel_solid_angle_sr,
        optics_transmission=optics_transmission, wavelength_nm=wavelength_nm)
    out = np.asarray(radiance, dtype=float) * k
    return float(out) if out.ndim == 0 else out


# -- scenario-level conveniences ---------------------------------------------------------

def scenario_intensity_j_per_sr(scn) -> float:
    """On-axis radiant intensity per pulse [J/sr] of ``scn.laser``."""
    las = scn.laser
    return radiant_intensity_j_per_sr(las.pulse_energy_j, las.transmission, las.divergence_deg, las.profile)


def scenario_photons_per_exposure(scn) -> float:
    """``A_rx Omega_pix eta_rx / (h nu)`` for ``scn.sensor`` at ``scn.laser.wavelength_nm``."""
    s = scn.sensor
    return photons_per_exposure(aperture_area_m2=s.aperture_area_m2,
                                pixel_solid_angle_sr=s.pixel_solid_angle_sr,
                                optics_transmission=s.receiver_transmission,
                                wavelength_nm=scn.laser.wavelength_nm)


def scenario_sky(scn) -> SkyModel:
    """:func:`sky_model` of ``scn.atmosphere`` at the laser wavelength."""
    a = scn.atmosphere
    return sky_model(a.illuminance_lux, a.sky, sun_elevation_deg=a.sun_elevation_deg,
                     sun_azimuth_deg=a.sun_azimuth_deg, wavelength_nm=scn.laser.wavelength_nm)


def scenario_background_rate_hz(scn, radiance):
    """:func:`background_rate_hz` with ``scn.sensor``'s filter, aperture and optics."""
    return radiance * scn.sensor.filter_bandwidth_nm * scenario_photons_per_exposure(scn)
