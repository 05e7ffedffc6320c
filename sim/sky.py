"""Angular distribution of the ambient light at the laser wavelength: the CIE standard
skies, a Lambertian ground, and the irradiance they give a tilted surface
(``atmosphere.sky_distribution = "cie"``; docs/physics_added.md#sky-radiance-by-direction-and-the-ground).

The total levels are those of :func:`sim.radiometry.sky_model` (global horizontal
spectral irradiance ``E_h`` from the illuminance; for a clear sky the diffuse horizontal
part ``E_d = pi L_clear`` and the sun carries the rest); this module only distributes
them over directions.

Overcast: CIE standard overcast sky (Moon and Spencer 1942; CIE S 011/E:2003 type 1)
    ``L(el) = L_z (1 + 2 sin el) / 3``, horizontal illuminance ``E_h = 7 pi L_z / 9`` so
    ``L_z = 9 E_h / (7 pi)``; the horizon is a third of the zenith. A surface whose normal
    makes the angle ``s`` with the zenith receives from it (integral over the part of the
    sky above both the horizon and the surface's plane)
    ``E_sky(s) = L_z [pi (1 + cos s) / 6 + (4/9) ((pi - s) cos s + sin s)]``
    (``7 pi L_z / 9`` facing up, ``L_z (pi/6 + 4/9)`` vertical, 0 facing down).

Clear: CIE standard clear sky (CIE S 011/E:2003 type 12, the CIE clear sky of 1973)
    ``L(Z, gamma) / L_z = f(gamma) phi(Z) / (f(Z_s) phi(0))`` with the gradation
    ``phi(Z) = 1 + a exp(b / cos Z)`` (a = -1, b = -0.32) and the indicatrix
    ``f(chi) = 1 + c (exp(d chi) - exp(d pi / 2)) + e cos^2 chi`` (c = 10, d = -3,
    e = 0.45); Z the zenith angle of the view, gamma its angle to the sun, Z_s the sun's.
    ``L_z`` is set so that the sky gives the diffuse horizontal irradiance ``E_d``
    (numerical integral). The CIE coefficients are fitted to visible luminance; at 1064 nm
    the sky is less blue-Rayleigh and the shape is an assumption. Tilted surfaces get the
    diffuse part as an isotropic sky, ``E_d (1 + cos s) / 2`` (Liu and Jordan 1963: the
    circumsolar brightening on the sun-facing side is not integrated), plus the direct
    sun (:mod:`sim.render`).

Ground (both skies)
    A flat Lambertian ground at z = 0 of albedo ``rho_g`` under ``E_h``: radiance
    ``L_g = rho_g E_h / pi``. A surface tilted by ``s`` sees it over the view factor
    ``(1 - cos s) / 2``: ``E_gnd(s) = rho_g E_h (1 - cos s) / 2``. A pixel looking below
    the horizon (elevation el < 0) from the sensor height h sees the ground at
    ``d = h / sin(-el)`` through the haze: ``T(d) L_g + (1 - T(d)) L_horizon``
    (Koschmieder's airlight).

The formulas are written once for NumPy and Dr.Jit (``ops``: :data:`NUMPY_OPS` or
:func:`drjit_ops`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .atmosphere import extinction_per_m
from .radiometry import scenario_sky, solar_spectral_irradiance

CIE_CLEAR = dict(a=-1.0, b=-0.32, c=10.0, d=-3.0, e=0.45)  # CIE S 011 type 12
_COS_EPS = 1e-6

NUMPY_OPS = SimpleNamespace(exp=np.exp, sqrt=lambda x: np.sqrt(np.maximum(x, 0.0)),
                            acos=lambda x: np.arccos(np.clip(x, -1.0, 1.0)), where=np.where,
                            maximum=np.maximum)


def drjit_ops():
    """The ``ops`` namespace for Dr.Jit arrays (the renderer's truth pass)."""
    import drjit as dr

    return SimpleNamespace(exp=dr.exp, sqrt=dr.safe_sqrt, acos=dr.safe_acos, where=dr.select,
                           maximum=dr.maximum)


def _gradation(cos_z, ops):
    return 1.0 + CIE_CLEAR["a"] * ops.exp(CIE_CLEAR["b"] / ops.maximum(cos_z, _COS_EPS))


def _indicatrix(cos_gamma, ops):
    g = ops.acos(cos_gamma)
    return 1.0 + CIE_CLEAR["c"] * (ops.exp(CIE_CLEAR["d"] * g) - math.exp(CIE_CLEAR["d"] * math.pi / 2)) \
        + CIE_CLEAR["e"] * cos_gamma * cos_gamma


def overcast_relative(sin_el, ops=NUMPY_OPS):
    """CIE overcast ``L / L_z = (1 + 2 sin el) / 3`` (el >= 0)."""
    return (1.0 + 2.0 * sin_el) / 3.0


def clear_peak(sun_cos_z: float) -> float:
    """``f(Z_s) phi(0)``: the CIE clear sky's zenith value before normalisation."""
    return float(_indicatrix(np.float64(sun_cos_z), NUMPY_OPS)) * float(_gradation(np.float64(1.0), NUMPY_OPS))


def clear_relative(cos_z, cos_gamma, sun_cos_z: float, ops=NUMPY_OPS, *, peak=None):
    """CIE clear ``L / L_z`` at zenith-angle cosine ``cos_z`` and sun-angle cosine
    ``cos_gamma`` for a sun at zenith-angle cosine ``sun_cos_z`` (``peak``: a precomputed
    :func:`clear_peak`)."""
    norm = clear_peak(sun_cos_z) if peak is None else peak
    return _indicatrix(cos_gamma, ops) * _gradation(cos_z, ops) / norm


def overcast_tilted_irradiance(cos_s, zenith_radiance, ops=NUMPY_OPS):
    """Irradiance from the CIE overcast sky on a surface tilted by ``s`` from the zenith
    ``L_z [pi (1 + cos s) / 6 + (4/9) ((pi - s) cos s + sin s)]`` [W m^-2 nm^-1]."""
    s = ops.acos(cos_s)
    sin_s = ops.sqrt(1.0 - cos_s * cos_s)
    return zenith_radiance * (math.pi * (1.0 + cos_s) / 6.0 + (4.0 / 9.0) * ((math.pi - s) * cos_s + sin_s))


@dataclass(frozen=True)
class SkyDistribution:
    """The ambient light over directions (``sky_distribution = "cie"``).

    Attributes
    ----------
    kind : "overcast" or "clear"
        The CIE sky's shape ("overcast" too for a clear sky whose sun is below the horizon).
    zenith_radiance : float
        L_z [W m^-2 sr^-1 nm^-1].
    sun_direction : (3,) float64
        Unit vector towards the sun (world: x east, y north, z up).
    diffuse_horizontal : float
        E_d, the sky's horizontal irradiance [W m^-2 nm^-1].
    global_horizontal : float
        E_h, sky + sun on the ground [W m^-2 nm^-1].
    ground_albedo : float
    sensor_height_m : float
        Height of the sensor above the ground plane z = 0 [m].
    extinction_per_m : float
        Haze extinction sigma [1/m] (airlight over the ground).
    clear_peak : float
        :func:`clear_peak` of the sun (clear sky; 1 for overcast).

    The numeric attributes may be Dr.Jit (opaque) scalars for the renderer's kernel
    (:meth:`opaque`).
    """

    kind: str
    zenith_radiance: float
    sun_direction: np.ndarray
    diffuse_horizontal: float
    global_horizontal: float
    ground_albedo: float
    sensor_height_m: float
    extinction_per_m: float
    clear_peak: float = 1.0

    @property
    def ground_radiance(self):
        """L_g = rho_g E_h / pi."""
        return self.ground_albedo * self.global_horizontal / math.pi

    def opaque(self, to_opaque):
        """A copy whose numbers are ``to_opaque(float)`` (Dr.Jit opaque scalars: a new
        scene's values compile nothing new)."""
        import dataclasses

        names = ("zenith_radiance", "diffuse_horizontal", "global_horizontal", "ground_albedo",
                 "sensor_height_m", "extinction_per_m", "clear_peak")
        return dataclasses.replace(self, **{n: to_opaque(float(getattr(self, n))) for n in names})

    def sky_radiance(self, d_up, d_sun, ops=NUMPY_OPS):
        """Radiance of the sky (above the horizon) in directions whose zenith cosine is
        ``d_up`` and sun cosine ``d_sun`` (arrays)."""
        if self.kind == "overcast":
            return self.zenith_radiance * overcast_relative(ops.maximum(d_up, 0.0), ops)
        return self.zenith_radiance * clear_relative(ops.maximum(d_up, 0.0), d_sun, 0.0, ops, peak=self.clear_peak)

    def radiance(self, d_up, d_sun, d_sun_horizon=None, ops=NUMPY_OPS):
        """What a ray sees when nothing is in its way: the sky above the horizon, the
        ground through the haze below it. ``d_up``, ``d_sun``: the ray's zenith and sun
        cosines; ``d_sun_horizon``: the sun cosine of the horizon direction at the ray's
        azimuth (clear sky; default ``d_sun``)."""
        sky = self.sky_radiance(d_up, d_sun, ops)
        hz = self.sky_radiance(d_up * 0.0, d_sun if d_sun_horizon is None else d_sun_horizon, ops)
        down = ops.maximum(-d_up, _COS_EPS)
        t = ops.exp(-(self.extinction_per_m * self.sensor_height_m) / down)
        ground = t * self.ground_radiance + (1.0 - t) * hz
        return ops.where(d_up >= 0.0, sky, ground)

    def tilted_irradiance(self, cos_s, ops=NUMPY_OPS):
        """Sky + ground irradiance on a surface whose normal makes cos s with the zenith
        (the direct sun excluded) [W m^-2 nm^-1]."""
        gnd = self.ground_albedo * self.global_horizontal * (1.0 - cos_s) / 2.0
        if self.kind == "overcast":
            return overcast_tilted_irradiance(cos_s, self.zenith_radiance, ops) + gnd
        return self.diffuse_horizontal * (1.0 + cos_s) / 2.0 + gnd


def horizon_sun_cosine(d, sun):
    """Sun cosine of the horizon direction at the azimuth of each row of ``d`` (N, 3)."""
    h = np.array(d, float)
    h[..., 2] = 0.0
    n = np.linalg.norm(h, axis=-1, keepdims=True)
    h = np.where(n > 0, h / np.where(n > 0, n, 1.0), 0.0)
    return h @ np.asarray(sun, float)


def clear_normalisation(sun_direction) -> float:
    """``G = integral of clear_relative cos Z dOmega`` over the upper hemisphere [sr]
    (Gauss-Legendre in cos Z, trapezoid in azimuth), so that ``L_z = E_d / G``."""
    sun = np.asarray(sun_direction, float)
    mu, w = np.polynomial.legendre.leggauss(96)
    mu, w = 0.5 * (mu + 1.0), 0.5 * w  # cos Z in (0, 1)
    phi = (np.arange(384) + 0.5) / 384 * 2 * math.pi
    sz = np.sqrt(1 - mu**2)
    d = np.stack([sz[:, None] * np.cos(phi)[None], sz[:, None] * np.sin(phi)[None],
                  np.broadcast_to(mu[:, None], (mu.size, phi.size))], -1)
    rel = clear_relative(d[..., 2], np.clip(d @ sun, -1, 1), float(sun[2]))
    return float(((rel * mu[:, None]).mean(axis=1) * 2 * math.pi * w).sum())


def scenario_sky_distribution(scn) -> SkyDistribution:
    """The :class:`SkyDistribution` of ``scn.atmosphere`` (levels of
    :func:`sim.radiometry.scenario_sky`)."""
    a = scn.atmosphere
    base = scenario_sky(scn)
    e_h = solar_spectral_irradiance(a.illuminance_lux, scn.laser.wavelength_nm)
    sigma = extinction_per_m(a.visibility_km, scn.laser.wavelength_nm)
    h = max(float(scn.sensor.position_m[2]), 0.0)
    if a.sky == "clear" and base.sun_irradiance > 0:
        e_d = math.pi * base.sky_radiance
        lz = e_d / clear_normalisation(base.sun_direction)
        return SkyDistribution("clear", lz, base.sun_direction, e_d, e_h, a.ground_albedo, h, sigma,
                               clear_peak(float(base.sun_direction[2])))
    return SkyDistribution("overcast", 9.0 * e_h / (7.0 * math.pi), base.sun_direction, e_h, e_h,
                           a.ground_albedo, h, sigma)
