"""Calibration of a scenario's unknown link parameters from observations (docs/calibrate.md).

What is fitted (each a multiplier of the base scenario's value, fitted in log):

* ``pulse_energy_j``: the laser's pulse energy (equivalently a link scale on every
  signal return: energy, transmitter and receiver transmission and aperture enter the
  signal only as their product);
* ``background_scale``: a multiplier on the ambient background rate (written back as
  ``atmosphere.illuminance_lux``, which the rate is proportional to).

Aperture and focus: the aperture area scales signal *and* background alike, so with the two
parameters above free it is not identified by detection counts (it is degenerate with
them); calibrate says so and keeps the scenario's value. Focus is not fitted.

Observations (TOML, or JSON with the same keys; :func:`load_observations`), each giving
per-pixel Bernoulli data of the first-photon law
``P(detect per pulse) = 1 - prob_none`` of :meth:`sim.detector.Detector.first_detection_law`
(``1 - exp(-(pde fill (S + B dt K) + DCR dt K))`` less the jitter lost at the gate edges):

* ``[[counts]]``: a known target at a known range: per-pixel ``detections`` over
  ``pulses`` pulses, with each pixel's ``coverage`` (fraction of the pixel the target
  fills) and the target's ``reflectance`` and ``range_m``;
* ``[[sky]]``: sky pixels: ``detections`` per pixel over ``pulses`` (background only);
* ``[[contrast]]``: a target that must appear at a stated contrast ``z`` =
  ``M (p_t - p_b) / sqrt(M p_b (1 - p_b))`` (the SNR of
  :func:`benchmarks.analysis.return_budget`) with a stated uncertainty ``z_sigma``: a
  Gaussian pseudo-likelihood;
* ``[bounds]``: optional ``name = [low, high]`` limits of a fitted parameter (SI): with haze
  backscatter a stated contrast can be met on two branches (:data:`SCAN_LOG`);
* ``[[frame]]``: a measured intensity frame (detections per pixel, ``.npy`` or 16-bit
  ``.png``) and a ``mask`` (``.npy``/``.png``; > 0: target pixels, its value / max the
  coverage; 0: sky pixels), over ``pulses`` pulses, at ``range_m`` with ``reflectance``.

Signal per pixel: the closed-form lidar equation of an extended Lambertian surface at
normal incidence (:func:`sim.radiometry.lidar_signal_photons`) times the coverage, with
the atmosphere's two-way transmission, all in one TDC bin at the gate's centre; with
``atmosphere.backscatter`` the haze's return in the gate is added to it (it scales with the
pulse energy). Background per pixel: :func:`sim.radiometry.scenario_background_rate_hz` of
the sky radiance, or for a target pixel the radiance it sees (the target lit by the sky
through the airlight): the uniform dome, or with ``sky_distribution = "cie"`` the CIE sky
in the sensor's look direction and the sky and ground light on a surface facing the sensor
(:func:`ambient_light`). Crosstalk and defects are left out (the law is per pixel; pick
good pixels). The maximum-likelihood fit uses :func:`scipy.optimize.minimize`; the
uncertainties are from the observed Fisher information (the Hessian of the negative
log-likelihood in the log-parameters, by central differences of its analytic gradient).
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import backscatter as haze
from . import catalog, radiometry, sky
from .atmosphere import extinction_per_m, transmission
from .detector import Detector
from .scenario import Scenario, ScenarioError

PARAMETERS = ("pulse_energy_j", "background_scale")
"""The parameters calibrate can fit (``fit = [...]`` in the observation file)."""

ALTERNATIVE_NLL = 2.0
"""A local optimum whose -log L is within this of the best is reported as an alternative
(a likelihood ratio of e^2: not rejected at about 2 sigma)."""

SCAN_LOG = 12.0
"""The one-parameter fit scans ``u = log(theta / theta_0)`` over ``[-SCAN_LOG, SCAN_LOG]``
(within ``[bounds]``) for its starts: with haze backscatter the contrast is not monotonic in
the pulse energy (it falls again once the haze saturates the sky), so the likelihood can
have several optima."""

_KINDS = ("counts", "sky", "contrast", "frame")


@dataclass(frozen=True)
class PixelSet:
    """Per-pixel Bernoulli data: ``detections`` (N,) of ``pulses`` (N,) pulses, the signal
    photons per pulse (N,) at the scenario's pulse energy (before PDE and fill), and the
    background rate (N,) [photons/s] at background scale 1."""

    name: str
    detections: np.ndarray
    pulses: np.ndarray
    signal_photons: np.ndarray
    background_rate_hz: np.ndarray


@dataclass(frozen=True)
class ContrastSet:
    """A stated contrast ``z +- z_sigma`` of a target pixel (signal photons ``signal_photons``
    per pulse at the scenario's energy, background ``background_rate_hz``) against a sky
    pixel (``sky_rate_hz``; laser photons ``sky_signal_photons``, the haze backscatter) over
    ``pulses`` pulses."""

    name: str
    z: float
    z_sigma: float
    pulses: int
    signal_photons: float
    background_rate_hz: float
    sky_rate_hz: float
    sky_signal_photons: float = 0.0


@dataclass
class Observations:
    """A base scenario, what to fit and the data (:func:`load_observations`)."""

    scenario: Scenario
    fit: tuple[str, ...]
    pixels: list[PixelSet] = field(default_factory=list)
    contrasts: list[ContrastSet] = field(default_factory=list)
    source: str = ""
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class Fit:
    """Maximum-likelihood fit: ``values`` (the fitted multipliers' results in SI: pulse
    energy [J], background scale [1]), ``sigma`` (1-sigma, same units, from the Fisher
    information), ``log_sigma`` (1-sigma of the natural log of each), ``covariance_log``
    (P, P), ``neg_log_likelihood`` at the optimum, and the pixel and contrast counts."""

    names: tuple[str, ...]
    values: dict[str, float]
    sigma: dict[str, float]
    log_sigma: dict[str, float]
    covariance_log: np.ndarray
    neg_log_likelihood: float
    n_pixels: int
    n_contrasts: int
    converged: bool
    alternatives: tuple[tuple[dict, float], ...] = ()
    """Other local optima ``(values, -log L)`` within :data:`ALTERNATIVE_NLL` of the best:
    solutions the data do not tell apart (restrict them with ``[bounds]``)."""


# -- the model ---------------------------------------------------------------------------

def calibration_detector(scn: Scenario, n: int) -> Detector:
    """A (1, n) detector of ``scn.detector`` without defects (every pixel a good one)."""
    cfg = scn.detector.model_copy(update={"hot_pixel_fraction": 0.0, "dead_pixel_fraction": 0.0})
    return Detector(cfg, (1, max(int(n), 1)), seed=0)


def detection_probability(det: Detector, signal_photons, background_rate_hz) -> np.ndarray:
    """Per-pulse probability that each pixel records a detection (first-photon law with
    jitter, :meth:`Detector.first_detection_law`), the whole signal in the centre bin.

    Parameters
    ----------
    det : Detector of shape (1, N)
    signal_photons : (N,) signal photons per pulse (before PDE and fill)
    background_rate_hz : (N,) background rate [photons/s] (before PDE and fill)

    Returns
    -------
    (N,) float64
    """
    s = np.asarray(signal_photons, float).ravel()
    b = np.asarray(background_rate_hz, float).ravel()
    cube = np.zeros((1, s.size, det.n_bins))
    cube[0, :, det.n_bins // 2] = s
    _, none = det.first_detection_law(cube, b[None, :])
    return 1.0 - none[0]


def pixel_signal_photons(scn: Scenario, *, range_m: float, reflectance: float, coverage) -> np.ndarray:
    """Laser photons per pulse in the gate (before PDE and fill) of pixels a Lambertian target
    at ``range_m`` [m] covers by ``coverage`` (array, 0..1): the target's return at normal
    incidence through the atmosphere (closed form), plus, with ``atmosphere.backscatter``,
    the haze's (:func:`pixel_backscatter_photons`; it scales with the pulse energy too)."""
    s = scn.sensor
    t = transmission(range_m, scn.atmosphere.visibility_km, scn.laser.wavelength_nm)
    full = radiometry.lidar_signal_photons(
        intensity_j_per_sr=radiometry.scenario_intensity_j_per_sr(scn), range_m=range_m, incidence_rad=0.0,
        reflectance=reflectance, aperture_area_m2=s.aperture_area_m2, pixel_solid_angle_sr=s.pixel_solid_angle_sr,
        optics_transmission=s.receiver_transmission, wavelength_nm=scn.laser.wavelength_nm,
        transmission_one_way=t)
    c = np.asarray(coverage, float)
    return full * c + pixel_backscatter_photons(scn, range_m=range_m, coverage=c)


def calibration_gate_m(scn: Scenario, range_m: float | None = None) -> tuple[float, float]:
    """The gate ``(start, end)`` [m] an observation is taken in: centred on ``range_m`` for a
    gate that follows the target (``gate_mode`` "tracker" once locked, or "oracle-truth"),
    else the scenario's fixed gate from ``gate_start_m``."""
    det = scn.detector
    if range_m is not None and det.gate_mode in ("tracker", "oracle-truth"):
        start = max(0.0, float(range_m) - det.gate_width_m / 2)
    else:
        start = float(det.gate_start_m)
    return start, start + det.n_bins * det.bin_width_m


def pixel_backscatter_photons(scn: Scenario, *, range_m: float | None = None, coverage=0.0) -> np.ndarray:
    """Haze backscatter photons per pulse in the gate (:func:`calibration_gate_m`) of
    pixels a target at ``range_m`` covers by ``coverage`` (it hides ``coverage`` of the air
    behind it; :mod:`sim.backscatter`, overlap 1: the beam covers the pixel); 0 when
    ``atmosphere.backscatter`` is off. Its spread over the gate is left out: the first-photon
    law counts it with the target's return."""
    c = np.asarray(coverage, float)
    a = scn.atmosphere
    if not a.backscatter:
        return np.zeros(c.shape)
    g0, g1 = calibration_gate_m(scn, range_m)
    kw = dict(intensity_j_per_sr=radiometry.scenario_intensity_j_per_sr(scn),
              extinction_per_m=extinction_per_m(a.visibility_km, scn.laser.wavelength_nm),
              lidar_ratio_sr=a.lidar_ratio_sr, photons_per_exposure=radiometry.scenario_photons_per_exposure(scn))
    if range_m is None:
        return np.full(c.shape, float(haze.photons_per_shell(g0, g1, **kw)))
    r = min(max(float(range_m), g0), g1)
    front, behind = float(haze.photons_per_shell(g0, r, **kw)), float(haze.photons_per_shell(r, g1, **kw))
    return front + (1.0 - c) * behind


def ambient_light(scn: Scenario) -> tuple[float, float]:
    """``(L, L_lit)``: the sky radiance a pixel looking along the sensor's axis sees, and
    ``E / pi`` of the irradiance E on a surface facing the sensor (a white Lambertian
    surface's radiance) [W m^-2 sr^-1 nm^-1]. Uniform dome (default): both ``L``.
    ``sky_distribution = "cie"``: the CIE sky (or the ground through the haze below the
    horizon) in the look direction, and the sky + ground irradiance on the tilted surface
    (:mod:`sim.sky`; the direct sun of a clear sky left out)."""
    l_sky = radiometry.scenario_sky(scn).sky_radiance
    if scn.atmosphere.sky_distribution != "cie":
        return float(l_sky), float(l_sky)
    dist = sky.scenario_sky_distribution(scn)
    d = np.asarray(scn.sensor.look_at_m, float) - np.asarray(scn.sensor.position_m, float)
    d = d / np.linalg.norm(d)
    sun = np.asarray(dist.sun_direction, float)
    l_dir = dist.radiance(np.array([d[2]]), np.array([d @ sun]), sky.horizon_sun_cosine(d[None, :], sun))
    e_face = dist.tilted_irradiance(np.array([-d[2]]))
    return float(np.asarray(l_dir).ravel()[0]), float(np.asarray(e_face).ravel()[0]) / math.pi


def pixel_background_rate_hz(scn: Scenario, *, range_m: float | None = None, reflectance: float = 0.0,
                             coverage=0.0) -> np.ndarray:
    """Background rate [photons/s] of pixels that see the sky, or a target at ``range_m``
    of ``reflectance`` covering ``coverage`` of them, lit by the ambient light and seen
    through the airlight (:func:`ambient_light`)."""
    l_sky, l_lit = ambient_light(scn)
    c = np.asarray(coverage, float)
    if range_m is None:
        radiance = np.full(c.shape, l_sky)
    else:
        t = transmission(range_m, scn.atmosphere.visibility_km, scn.laser.wavelength_nm)
        seen = t * reflectance * l_lit + (1 - t) * l_sky
        radiance = (1 - c) * l_sky + c * seen
    return np.asarray(radiometry.scenario_background_rate_hz(scn, radiance), float)


def contrast_z(det: Detector, pulses: int, signal_photons: float, background_rate_hz: float,
               sky_rate_hz: float, sky_signal_photons: float = 0.0) -> float:
    """``M (p_t - p_b) / sqrt(M p_b (1 - p_b))`` of a target pixel against a sky pixel (whose
    laser photons per pulse, the haze backscatter, are ``sky_signal_photons``)."""
    p = detection_probability(det, [signal_photons, sky_signal_photons], [background_rate_hz, sky_rate_hz])
    pt, pb = float(p[0]), float(p[1])
    return pulses * (pt - pb) / math.sqrt(pulses * pb * (1 - pb))


class Model:
    """The negative log-likelihood of :class:`Observations` in the log-multipliers
    ``u = log(theta / theta_0)`` of the fitted parameters (others held at 1)."""

    def __init__(self, obs: Observations):
        self.obs = obs
        scn = obs.scenario
        cat = (lambda key: np.concatenate([getattr(p, key) for p in obs.pixels]).astype(float)
               if obs.pixels else np.zeros(0))
        s, b, n, m = cat("signal_photons"), cat("background_rate_hz"), cat("detections"), cat("pulses")
        self.n_pixels = s.size
        # pixels of equal (S, B) share one law: sum their counts (sufficient statistics)
        sb, inv = np.unique(np.stack([s, b], axis=1), axis=0, return_inverse=True)
        inv = inv.ravel()
        self.s, self.b = sb[:, 0], sb[:, 1]
        self.n = np.bincount(inv, weights=n, minlength=sb.shape[0])
        self.m = np.bincount(inv, weights=m, minlength=sb.shape[0])
        self.det = calibration_detector(scn, self.s.size)
        self.det2 = calibration_detector(scn, 2)

    def scales(self, u) -> tuple[float, float]:
        """(signal scale, background scale) of the log-multipliers ``u``."""
        k = dict(zip(self.obs.fit, np.exp(np.asarray(u, float))))
        return k.get("pulse_energy_j", 1.0), k.get("background_scale", 1.0)

    def probabilities(self, u) -> np.ndarray:
        """(N,) per-pulse detection probability of every observed pixel at ``u``."""
        a, k = self.scales(u)
        return detection_probability(self.det, a * self.s, k * self.b)

    def contrasts(self, u) -> np.ndarray:
        a, k = self.scales(u)
        return np.array([contrast_z(self.det2, c.pulses, a * c.signal_photons, k * c.background_rate_hz,
                                    k * c.sky_rate_hz, a * c.sky_signal_photons) for c in self.obs.contrasts])

    def nll(self, u) -> float:
        """Negative log-likelihood (Binomial counts + Gaussian contrast terms), constants dropped."""
        out = 0.0
        if self.s.size:
            p = np.clip(self.probabilities(u), 1e-300, 1 - 1e-16)
            out -= float(np.sum(self.n * np.log(p) + (self.m - self.n) * np.log1p(-p)))
        for c, z in zip(self.obs.contrasts, self.contrasts(u)):
            out += 0.5 * ((z - c.z) / c.z_sigma) ** 2
        return out


def _log_bounds(obs: Observations) -> tuple[np.ndarray, np.ndarray]:
    """``[bounds]`` as limits on the log-multipliers (-inf, inf where unbounded)."""
    base = {"pulse_energy_j": obs.scenario.laser.pulse_energy_j, "background_scale": 1.0}
    lo = np.full(len(obs.fit), -np.inf)
    hi = np.full(len(obs.fit), np.inf)
    for i, name in enumerate(obs.fit):
        if name in obs.bounds:
            a, b = obs.bounds[name]
            lo[i], hi[i] = math.log(a / base[name]), math.log(b / base[name])
    return lo, hi


def _starts(model: Model, lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """Starting points: for one parameter, every local minimum of -log L on a grid of
    ``u`` (step 0.25) over :data:`SCAN_LOG` within the bounds; else 0, +-2 (clipped)."""
    P = lo.size
    if P == 1:
        g = np.arange(max(lo[0], -SCAN_LOG), min(hi[0], SCAN_LOG) + 1e-12, 0.25)
        if g.size < 3:
            return [np.array([float(np.clip(0.0, lo[0], hi[0]))])]
        v = np.array([model.nll([u]) for u in g])
        idx = [i for i in range(g.size) if (i == 0 or v[i] <= v[i - 1]) and (i == g.size - 1 or v[i] <= v[i + 1])]
        return [np.array([g[i]]) for i in idx]
    return [np.clip(np.full(P, st), lo, hi) for st in (0.0, 2.0, -2.0)]


def fit(obs: Observations, *, step: float = 1e-3) -> Fit:
    """Maximum-likelihood fit of ``obs.fit`` (:class:`Fit`) within ``obs.bounds``,
    uncertainties from the Hessian; other optima the data do not reject are kept in
    ``alternatives``."""
    from scipy.optimize import minimize

    model = Model(obs)
    P = len(obs.fit)
    lo, hi = _log_bounds(obs)

    def nll(u):
        u = np.asarray(u, float)
        if np.any(u < lo) or np.any(u > hi):
            return np.inf
        return model.nll(u)

    runs = []
    for start in _starts(model, lo, hi):  # the likelihood can be flat far off, or have several optima
        r = minimize(nll, start, method="Nelder-Mead",
                     options={"xatol": 1e-7, "fatol": 1e-9, "maxiter": 4000 * P})
        runs.append(r)
    runs.sort(key=lambda r: r.fun)
    best = runs[0]
    u = best.x
    h = _hessian(nll, u, step)
    try:
        cov = np.linalg.inv(h)
    except np.linalg.LinAlgError:
        cov = np.full((P, P), np.inf)
    if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) <= 0):
        cov = np.full((P, P), np.inf)
    scn = obs.scenario
    base = {"pulse_energy_j": scn.laser.pulse_energy_j, "background_scale": 1.0}
    values, sigma, lsig = {}, {}, {}
    for i, name in enumerate(obs.fit):
        v = base[name] * math.exp(u[i])
        ls = math.sqrt(cov[i, i])
        values[name], lsig[name], sigma[name] = v, ls, v * ls
    alts, seen = [], [u]
    for r in runs[1:]:
        if r.fun - best.fun < ALTERNATIVE_NLL and all(np.max(np.abs(r.x - w)) > 0.25 for w in seen):
            seen.append(r.x)
            alts.append(({n: base[n] * math.exp(r.x[i]) for i, n in enumerate(obs.fit)}, float(r.fun)))
    return Fit(tuple(obs.fit), values, sigma, lsig, cov, float(best.fun), int(model.n_pixels),
               len(obs.contrasts), bool(best.success), tuple(alts))


def _hessian(f, x, h) -> np.ndarray:
    """Central-difference Hessian of the scalar ``f`` at ``x`` (step ``h`` in each coordinate)."""
    x = np.asarray(x, float)
    P = x.size
    H = np.zeros((P, P))
    f0 = f(x)
    for i in range(P):
        ei = np.zeros(P)
        ei[i] = h
        H[i, i] = (f(x + ei) - 2 * f0 + f(x - ei)) / h**2
        for j in range(i + 1, P):
            ej = np.zeros(P)
            ej[j] = h
            H[i, j] = H[j, i] = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)) / (4 * h * h)
    return H


# -- the observation file --------------------------------------------------------------

def load_observations(path: str | Path) -> Observations:
    """Read an observation file (TOML or JSON); errors (:class:`ScenarioError`) name the field.

    Keys: ``scenario`` (scenario file or scene name, relative paths against the file's
    directory then the repository), ``fit`` (names from :data:`PARAMETERS`), and the
    tables ``[[counts]]``, ``[[sky]]``, ``[[contrast]]``, ``[[frame]]`` (module docstring).
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"observations: file does not exist: {path}")
    try:
        raw = json.loads(path.read_text()) if path.suffix == ".json" else tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"observations: cannot parse {path}: {exc}") from None
    known = {"scenario", "fit", "description", "bounds", *_KINDS}
    for k in raw:
        if k not in known:
            raise ScenarioError(f"{k}: unknown key (known: {', '.join(sorted(known))})")
    if "scenario" not in raw or not isinstance(raw["scenario"], str):
        raise ScenarioError("scenario: give the base scenario (a file or a scene name)")
    ref = raw["scenario"]
    cand = path.parent / ref
    scn = catalog.load(str(cand) if cand.is_file() else ref)
    fit_names = raw.get("fit", list(PARAMETERS))
    if not isinstance(fit_names, list) or not fit_names or any(n not in PARAMETERS for n in fit_names) \
            or len(set(fit_names)) != len(fit_names):
        raise ScenarioError(f"fit: give a non-empty list of distinct names from {', '.join(PARAMETERS)}, got {fit_names!r}")
    obs = Observations(scn, tuple(fit_names), source=str(path), bounds=_bounds(raw.get("bounds", {}), fit_names))
    for kind in _KINDS:
        entries = raw.get(kind, [])
        if isinstance(entries, dict):
            entries = [entries]
        if not isinstance(entries, list):
            raise ScenarioError(f"{kind}: must be a table or an array of tables")
        for i, e in enumerate(entries):
            where = f"{kind}[{i}]"
            if not isinstance(e, dict):
                raise ScenarioError(f"{where}: must be a table")
            if kind == "contrast":
                obs.contrasts.append(_contrast(scn, e, where))
            elif kind == "frame":
                obs.pixels.extend(_frame(scn, e, where, path.parent))
            else:
                obs.pixels.append(_counts(scn, e, where, sky=kind == "sky"))
    if not obs.pixels and not obs.contrasts:
        raise ScenarioError("counts: the observations hold no data (give [[counts]], [[sky]], [[contrast]] or [[frame]])")
    has_target = any(np.any(p.signal_photons > 0) for p in obs.pixels) or bool(obs.contrasts)
    if "pulse_energy_j" in obs.fit and not has_target:
        raise ScenarioError("counts: no target pixels (coverage > 0) to fit laser.pulse_energy_j from; "
                            "give [[counts]] with coverage > 0, a [[contrast]], or a [[frame]] mask with target pixels")
    if "background_scale" in obs.fit and not obs.pixels:
        raise ScenarioError("sky: background_scale needs detection counts ([[sky]], [[counts]] or [[frame]])")
    return obs


def _bounds(raw, fit_names) -> dict[str, tuple[float, float]]:
    """``[bounds]``: ``name = [low, high]`` (SI, 0 < low < high) for fitted parameters."""
    if not isinstance(raw, dict):
        raise ScenarioError("bounds: must be a table of name = [low, high]")
    out = {}
    for name, v in raw.items():
        if name not in fit_names:
            raise ScenarioError(f"bounds.{name}: not a fitted parameter (fit = {list(fit_names)!r})")
        if (not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)
                or not 0 < v[0] < v[1]):
            raise ScenarioError(f"bounds.{name}: give [low, high] with 0 < low < high, got {v!r}")
        out[name] = (float(v[0]), float(v[1]))
    return out


def _number(e: dict, key: str, where: str, *, lo: float | None = None, lo_open: bool = True,
            hi: float | None = None, default=None) -> float:
    if key not in e:
        if default is not None:
            return default
        raise ScenarioError(f"{where}.{key}: missing")
    v = e[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{where}.{key}: must be a finite number, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ScenarioError(f"{where}.{key}: must be {'>' if lo_open else '>='} {lo}, got {v!r}")
    if hi is not None and v > hi:
        raise ScenarioError(f"{where}.{key}: must be <= {hi}, got {v!r}")
    return float(v)


def _array(e: dict, key: str, where: str) -> np.ndarray:
    if key not in e:
        raise ScenarioError(f"{where}.{key}: missing")
    try:
        a = np.asarray(e[key], float).ravel()
    except (TypeError, ValueError):
        raise ScenarioError(f"{where}.{key}: must be a list of numbers") from None
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise ScenarioError(f"{where}.{key}: must be a non-empty list of finite numbers")
    return a


def _check_counts(n: np.ndarray, m: np.ndarray, where: str) -> None:
    if np.any(n < 0) or np.any(n != np.round(n)):
        raise ScenarioError(f"{where}.detections: must be non-negative integers")
    if np.any(n > m):
        raise ScenarioError(f"{where}.detections: more detections than pulses ({int(n.max())} > {int(m.max())})")


def _counts(scn: Scenario, e: dict, where: str, *, sky: bool) -> PixelSet:
    allowed = {"detections", "pulses", "name"} | (set() if sky else {"coverage", "range_m", "reflectance"})
    for k in e:
        if k not in allowed:
            raise ScenarioError(f"{where}.{k}: unknown key (known: {', '.join(sorted(allowed))})")
    n = _array(e, "detections", where)
    m = np.full(n.size, _number(e, "pulses", where, lo=0))
    _check_counts(n, m, where)
    if sky:
        s = pixel_backscatter_photons(scn, coverage=np.zeros(n.size))
        b = pixel_background_rate_hz(scn, coverage=np.zeros(n.size))
    else:
        c = _array(e, "coverage", where)
        if c.size != n.size:
            raise ScenarioError(f"{where}.coverage: need one value per pixel ({n.size}), got {c.size}")
        if np.any(c < 0) or np.any(c > 1):
            raise ScenarioError(f"{where}.coverage: must lie in [0, 1]")
        if not np.any(c > 0):
            raise ScenarioError(f"{where}.coverage: no target pixels (every coverage is 0)")
        r = _number(e, "range_m", where, lo=0)
        rho = _number(e, "reflectance", where, lo=0, hi=1)
        s = pixel_signal_photons(scn, range_m=r, reflectance=rho, coverage=c)
        b = pixel_background_rate_hz(scn, range_m=r, reflectance=rho, coverage=c)
    return PixelSet(str(e.get("name", where)), n, m, s, b)


def _contrast(scn: Scenario, e: dict, where: str) -> ContrastSet:
    allowed = {"z", "z_sigma", "pulses", "coverage", "range_m", "reflectance", "name", "source"}
    for k in e:
        if k not in allowed:
            raise ScenarioError(f"{where}.{k}: unknown key (known: {', '.join(sorted(allowed))})")
    z = _number(e, "z", where)
    zs = _number(e, "z_sigma", where, lo=0, default=1.0)
    m = int(_number(e, "pulses", where, lo=0, default=float(scn.detector.pulses_per_frame)))
    c = _number(e, "coverage", where, lo=0, hi=1)
    r = _number(e, "range_m", where, lo=0)
    rho = _number(e, "reflectance", where, lo=0, hi=1)
    s = float(pixel_signal_photons(scn, range_m=r, reflectance=rho, coverage=c))
    b = float(pixel_background_rate_hz(scn, range_m=r, reflectance=rho, coverage=c))
    sky = float(pixel_background_rate_hz(scn, coverage=0.0))
    sky_s = float(pixel_backscatter_photons(scn, range_m=r, coverage=0.0))
    return ContrastSet(str(e.get("name", where)), z, zs, m, s, b, sky, sky_s)


def read_image(path: Path, where: str) -> np.ndarray:
    """A 2-D array from ``.npy`` or ``.png`` (8/16-bit grey, via OpenCV)."""
    if not path.is_file():
        raise ScenarioError(f"{where}: file does not exist: {path}")
    if path.suffix == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise ScenarioError(f"{where}: cannot read {path}: {exc}") from None
    elif path.suffix == ".png":
        import cv2

        a = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE)
        if a is None:
            raise ScenarioError(f"{where}: cannot read {path} as a PNG")
    else:
        raise ScenarioError(f"{where}: unsupported image type {path.suffix!r} (use .npy or .png)")
    a = np.asarray(a, float)
    if a.ndim != 2 or not np.all(np.isfinite(a)):
        raise ScenarioError(f"{where}: need a finite 2-D image, got shape {a.shape}")
    return a


def _frame(scn: Scenario, e: dict, where: str, base: Path) -> list[PixelSet]:
    allowed = {"intensity", "mask", "pulses", "range_m", "reflectance", "name"}
    for k in e:
        if k not in allowed:
            raise ScenarioError(f"{where}.{k}: unknown key (known: {', '.join(sorted(allowed))})")
    for k in ("intensity", "mask"):
        if not isinstance(e.get(k), str):
            raise ScenarioError(f"{where}.{k}: give an image file (.npy or .png)")
    img = read_image(base / e["intensity"], f"{where}.intensity")
    mask = read_image(base / e["mask"], f"{where}.mask")
    if mask.shape != img.shape:
        raise ScenarioError(f"{where}.mask: shape {mask.shape} differs from the intensity's {img.shape}")
    m = _number(e, "pulses", where, lo=0)
    _check_counts(img, np.full(img.shape, m), f"{where}.intensity")
    tgt = mask > 0
    if not tgt.any():
        raise ScenarioError(f"{where}.mask: no target pixels (mask > 0)")
    cov = mask[tgt] / mask.max()
    r = _number(e, "range_m", where, lo=0)
    rho = _number(e, "reflectance", where, lo=0, hi=1)
    name = str(e.get("name", where))
    target = PixelSet(name + ":target", img[tgt], np.full(int(tgt.sum()), m),
                      pixel_signal_photons(scn, range_m=r, reflectance=rho, coverage=cov),
                      pixel_background_rate_hz(scn, range_m=r, reflectance=rho, coverage=cov))
    n_sky = int((~tgt).sum())
    sky = PixelSet(name + ":sky", img[~tgt], np.full(n_sky, m),
                   pixel_backscatter_photons(scn, range_m=r, coverage=np.zeros(n_sky)),
                   pixel_background_rate_hz(scn, coverage=np.zeros(n_sky)))
    return [target, sky] if n_sky else [target]


# -- output ------------------------------------------------------------------------------

def fragment(obs: Observations, result: Fit) -> dict:
    """The scenario fields the fit sets: ``{"laser": {"pulse_energy_j": ...},
    "atmosphere": {"illuminance_lux": ...}}`` (the background scale times the base
    scenario's illuminance, which the background rate is proportional to)."""
    out: dict[str, dict[str, float]] = {}
    if "pulse_energy_j" in result.values:
        out["laser"] = {"pulse_energy_j": float(f"{result.values['pulse_energy_j']:.4g}")}
    if "background_scale" in result.values:
        lux = obs.scenario.atmosphere.illuminance_lux * result.values["background_scale"]
        out["atmosphere"] = {"illuminance_lux": float(f"{lux:.4g}")}
    return out


def fragment_toml(obs: Observations, result: Fit) -> str:
    """:func:`fragment` as TOML text, with the fit and its uncertainty as comments."""
    lines = [f"# gmapd calibrate {Path(obs.source).name}: maximum-likelihood fit, 1-sigma from the Fisher information",
             f"# {result.n_pixels} pixels, {result.n_contrasts} stated contrasts, -log L = {result.neg_log_likelihood:.6g}"]
    frag = fragment(obs, result)
    unc = {"laser": ("pulse_energy_j", "pulse_energy_j"), "atmosphere": ("illuminance_lux", "background_scale")}
    for table, fields in frag.items():
        lines.append(f"[{table}]")
        for k, v in fields.items():
            name = unc[table][1]
            rel = result.log_sigma[name]
            lines.append(f"{k} = {v!r}  # +- {100 * rel:.3g} % (1 sigma)")
    return "\n".join(lines) + "\n"


def summary(obs: Observations, result: Fit) -> str:
    """Human-readable lines: each parameter with its 1-sigma and the degeneracies."""
    units = {"pulse_energy_j": "J", "background_scale": ""}
    out = [f"calibrate: {result.n_pixels} pixels, {result.n_contrasts} stated contrasts; "
           f"-log L = {result.neg_log_likelihood:.6g}" + ("" if result.converged else " (optimizer did not converge)")]
    for name in result.names:
        v, s = result.values[name], result.sigma[name]
        out.append(f"  {name:18s} = {v:.4g} +- {s:.2g} {units[name]}  ({100 * result.log_sigma[name]:.3g} %)")
    if "pulse_energy_j" in result.values:
        las = obs.scenario.laser
        e = result.values["pulse_energy_j"]
        out.append(f"  = peak {e / (las.pulse_energy_j / las.peak_power_w):.4g} W at {las.pulse_width_ns:g} ns FWHM, "
                   f"average {e * las.repetition_hz:.4g} W at {las.repetition_hz:g} Hz")
    if len(result.names) == 2 and np.all(np.isfinite(result.covariance_log)):
        c = result.covariance_log
        out.append(f"  correlation(log E, log B) = {c[0, 1] / math.sqrt(c[0, 0] * c[1, 1]):.3f}")
    for name, (lo, hi) in obs.bounds.items():
        edge = " (at a bound: widen it)" if min(abs(math.log(result.values[name] / b)) for b in (lo, hi)) < 1e-3 else ""
        out.append(f"  {name} bounded to [{lo:.4g}, {hi:.4g}]{edge}")
    for vals, f in result.alternatives:
        out.append("  ANOTHER OPTIMUM the data do not reject: " + ", ".join(f"{n} = {v:.4g}" for n, v in vals.items())
                   + f" (-log L = {f:.4g}, best {result.neg_log_likelihood:.4g}); restrict it with [bounds]")
    out.append(f"  aperture_diameter_m = {obs.scenario.sensor.aperture_diameter_m:g} m held: it scales signal and "
               f"background alike, degenerate with the fitted pair; focus not fitted")
    return "\n".join(out)
