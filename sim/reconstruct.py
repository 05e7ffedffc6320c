"""Per-frame reconstruction from a Gm-APD histogram (docs/physics.md#reconstruction): intensity, flux,
Coates pile-up correction, range by matched filter with a significance test, and plain
peak picking.

All functions take a frame histogram ``(H, W, K)`` of first-detection counts summed over
M pulses (any integer or float dtype; they also work on a single pixel ``(K,)`` or any
``(..., K)``) and keyword-only options. Time bin k covers ``[t0 + k dt, t0 + (k+1) dt)``
from the gate start t0; its range is ``R = c (t0 + (k + 0.5) dt) / 2``.

Range precision is physics-limited. For the default 5 ns FWHM pulse (sigma 4.25 bins of
500 ps), M = 200 and 0.75 background events per gate, the Cramer-Rao bound of the
first-photon model (location and amplitude unknown) is 0.84 bins at 0.3 photoelectrons
per pulse, 0.69 at 0.45, 0.54 at 0.8, 0.45 at 1.5-3 and 0.50 at 5 (pile-up: few pulses
survive the return to fix its amplitude). One bin on >= 95 % of pixels is therefore
reachable only from ~1 photoelectron per pulse; :func:`detect_returns` (``refine="ml"``)
attains the bound.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
from scipy.special import gammainc, ndtr

from .constants import C_M_PER_S
from .detector import jitter_kernel


BACKGROUND_EXCLUSION_SIGMAS = 5.0  # background is estimated outside k* +- 5 template sigmas


def _check_hist(histogram, name="histogram") -> np.ndarray:
    h = np.asarray(histogram)
    if h.ndim < 1 or h.shape[-1] < 1:
        raise ValueError(f"{name}: expected an array (..., K) with K >= 1, got shape {h.shape}")
    if not (np.issubdtype(h.dtype, np.integer) or np.issubdtype(h.dtype, np.floating)) or h.dtype == bool:
        raise ValueError(f"{name}: expected counts, got dtype {h.dtype}")
    return h


def _check_pulses(pulses) -> int:
    if isinstance(pulses, bool) or not isinstance(pulses, (int, np.integer)) or pulses < 1:
        raise ValueError(f"pulses: expected a positive int, got {pulses!r}")
    return int(pulses)


def intensity(histogram) -> np.ndarray:
    """Detections per pixel, ``n = sum_k h_k``.

    Parameters
    ----------
    histogram : (H, W, K) array
        First-detection counts per TDC bin, summed over the frame's pulses.

    Returns
    -------
    (H, W) float32
        Detections in the frame (0..M).
    """
    h = _check_hist(histogram)
    # unsigned counts add exactly in uint32 (at most M <= 1e6 per pixel), 2.5 x faster than float64
    return h.sum(axis=-1, dtype=np.uint32 if h.dtype.kind == "u" and h.dtype.itemsize <= 4 else np.float64
                 ).astype(np.float32)


def flux_estimate(counts, *, pulses: int) -> np.ndarray:
    """Photon-flux estimate ``-ln(1 - n / M)``: mean primary events per pulse.

    The maximum-likelihood estimate of ``sum_k N_k`` from n of M pulses detecting.

    Parameters
    ----------
    counts : (H, W) array
        Detections per pixel n (:func:`intensity`).
    pulses : int
        M, pulses in the frame.

    Returns
    -------
    (H, W) float32
        Events per pulse; ``inf`` where n = M.
    """
    m = _check_pulses(pulses)
    n = np.asarray(counts, dtype=np.float64)
    if n.size and (n.min() < 0 or n.max() > m):
        raise ValueError(f"counts: must lie in [0, pulses={m}], got range [{n.min()}, {n.max()}]")
    with np.errstate(divide="ignore"):
        return (-np.log1p(-n / m)).astype(np.float32)


def armed_pulses(histogram, *, pulses: int) -> np.ndarray:
    """Pulses still armed at the start of each bin, ``M - sum_{j<k} h_j``.

    Parameters
    ----------
    histogram : (H, W, K) array
    pulses : int
        M.

    Returns
    -------
    (H, W, K) float32
    """
    m = _check_pulses(pulses)
    h = _check_hist(histogram).astype(np.float32)
    cum = np.cumsum(h, axis=-1)
    cum -= h
    armed = np.subtract(m, cum, out=cum)
    if armed.size and armed.min() < 0:
        raise ValueError(f"histogram: holds more detections than pulses={m} in some pixel")
    return armed


def coates(histogram, *, pulses: int) -> np.ndarray:
    """Coates pile-up correction: mean primary events per bin, per pulse.

    ``N_k = -ln(1 - h_k / (M - sum_{j<k} h_j))`` (Coates 1968): the maximum-likelihood
    estimate of the per-bin hazard given the pulses still armed, which removes the
    pile-up bias of ``h_k / M`` (it stays noisy, and biased like any log-estimate, where
    few pulses remain armed). It estimates the hazard of the *recorded* (jittered)
    detections; with jitter small against the pulse this is the jitter-broadened flux.

    Parameters
    ----------
    histogram : (H, W, K) array
        First-detection counts.
    pulses : int
        M, pulses in the frame.

    Returns
    -------
    (H, W, K) float32
        Events per pulse per bin; ``inf`` where every armed pulse fired in the bin
        (h_k = armed > 0), ``NaN`` where no pulse was armed any more.
    """
    h = _check_hist(histogram).astype(np.float32)
    armed = armed_pulses(h, pulses=pulses)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.log1p(-h / armed)


def _armed_and_coates(h: np.ndarray, pulses: int) -> tuple[np.ndarray, np.ndarray]:
    """Armed pulses and Coates estimates made finite, in few passes (float32).

    ``N_k = ln(armed_k) - ln(armed_{k+1})`` with ``armed_{k+1} = armed_k - h_k``, each
    armed count floored at 1/2: 0 where nothing is armed, ``ln(2 armed)`` where every
    armed pulse fired (the estimate for half a pulse surviving).
    """
    armed_next = np.cumsum(h, axis=-1, dtype=np.float32)
    np.subtract(np.float32(pulses), armed_next, out=armed_next)  # M - sum_{j<=k} h_j
    if armed_next.size and armed_next.min() < 0:
        raise ValueError(f"histogram: holds more detections than pulses={pulses} in some pixel")
    log_next = np.log(np.maximum(armed_next, np.float32(0.5)))
    n_hat = np.empty_like(log_next)
    n_hat[..., 0] = math.log(pulses)
    n_hat[..., 1:] = log_next[..., :-1]
    n_hat -= log_next
    armed_next += h
    return armed_next, n_hat


def pulse_kernel(*, bin_width_s: float, pulse_sigma_s: float, jitter_sigma_s: float = 0.0,
                 truncate: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Matched-filter template: the pulse convolved with the jitter, on the TDC bins.

    A Gaussian of ``sigma = sqrt(sigma_pulse^2 + sigma_jitter^2)`` integrated over each
    bin (``Phi((d + 1/2)/s) - Phi((d - 1/2)/s)``, s in bins), truncated at
    ``truncate`` sigma and normalised to unit sum.

    Returns
    -------
    offsets : (2L+1,) int64
        Bin offsets -L..L.
    weights : (2L+1,) float64
    """
    for name, v in (("bin_width_s", bin_width_s), ("pulse_sigma_s", pulse_sigma_s)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
    if not (math.isfinite(jitter_sigma_s) and jitter_sigma_s >= 0):
        raise ValueError(f"jitter_sigma_s: must be finite and >= 0, got {jitter_sigma_s!r}")
    s = math.hypot(pulse_sigma_s, jitter_sigma_s) / bin_width_s
    half = max(1, int(math.ceil(truncate * s)))
    d = np.arange(-half, half + 1)
    w = ndtr((d + 0.5) / s) - ndtr((d - 0.5) / s)
    return d, w / w.sum()


def matched_filter(values, *, weights: np.ndarray) -> np.ndarray:
    """Cross-correlate ``values`` along the last axis with a symmetric template.

    ``y_k = sum_j w_j x_{k+j}``, j = -L..L, zero outside the gate (FFT, float32).

    Parameters
    ----------
    values : (H, W, K) array
        E.g. the Coates-corrected histogram.
    weights : (2L+1,) array
        Symmetric template (:func:`pulse_kernel`).

    Returns
    -------
    (H, W, K) float32
    """
    x = np.asarray(values, dtype=np.float32)
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or w.size % 2 != 1:
        raise ValueError(f"weights: expected an odd-length 1-D template, got shape {w.shape}")
    if not np.allclose(w, w[::-1]):
        raise ValueError("weights: template must be symmetric (correlation = convolution)")
    k = x.shape[-1]
    half = w.size // 2
    nfft = scipy.fft.next_fast_len(k + half, real=True)
    kpad = np.zeros(nfft)
    kpad[: half + 1] = w[half:]
    kpad[nfft - half:] = w[:half]
    kf = scipy.fft.rfft(kpad).astype(np.complex64)
    xf = scipy.fft.rfft(x, n=nfft, axis=-1)
    xf *= kf
    return scipy.fft.irfft(xf, n=nfft, axis=-1)[..., :k]


def bin_to_range(bin_index, *, bin_width_s: float, gate_start_s: float):
    """Range of (fractional) bin index k: ``R = c (t0 + (k + 0.5) dt) / 2`` [m]."""
    return C_M_PER_S * (gate_start_s + (np.asarray(bin_index, dtype=np.float64) + 0.5) * bin_width_s) / 2


@dataclass
class Returns:
    """Per-pixel result of :func:`detect_returns`.

    Attributes
    ----------
    range_m : (H, W) float32
        Range of the return [m]; NaN where not significant.
    peak_bin : (H, W) float32
        Matched-filter peak k* (+ sub-bin offset when refined), NaN where not significant.
    window_counts : (H, W) float32
        Detections in the window k* +- w.
    background_counts : (H, W) float32
        Expected background detections in that window, from the pixel's own counts
        outside it.
    pvalue : (H, W) float64
        Poisson p-value of ``window_counts`` given ``background_counts``.
    significant : (H, W) bool
        ``pvalue < false_alarm / K`` and ``window_counts >= min_counts``.
    """

    range_m: np.ndarray
    peak_bin: np.ndarray
    window_counts: np.ndarray
    background_counts: np.ndarray
    pvalue: np.ndarray
    significant: np.ndarray


def _check_options(*, false_alarm, refine, refine_sigmas, window_sigmas) -> None:
    if not 0 < false_alarm < 1:
        raise ValueError(f"false_alarm: must be in (0, 1), got {false_alarm!r}")
    if refine not in ("ml", "meanshift", "parabola", "none"):
        raise ValueError(f"refine: expected 'ml', 'meanshift', 'parabola' or 'none', got {refine!r}")
    if not refine_sigmas > 0:
        raise ValueError(f"refine_sigmas: must be > 0, got {refine_sigmas!r}")
    if not window_sigmas > 0:
        raise ValueError(f"window_sigmas: must be > 0, got {window_sigmas!r}")


def detect_returns(histogram, *, pulses: int, bin_width_s: float, gate_start_s: float, pulse_sigma_s: float,
                   jitter_sigma_s: float = 0.0, false_alarm: float = 1e-3, window_sigmas: float = 2.0,
                   min_counts: int = 2, refine: str = "ml", refine_sigmas: float = 2.0) -> Returns:
    """Range by matched filter on the Coates-corrected histogram, with a significance test.

    1. Coates correction ``N_k`` (:func:`coates`; undefined bins made finite).
    2. Cross-correlation with the pulse+jitter template (:func:`pulse_kernel`); peak k*.
    3. Test: counts c in the window ``k* +- ceil(window_sigmas * sigma)`` against the
       background hazard estimated from the same pixel outside ``k* +- 5 sigma`` (clear
       of the return's tails, which pile-up makes heavy at the leading edge),
       ``h_b = (c_out + 1) / (A_out + 1)`` with A the armed-pulse exposure
       ``sum_k (M - sum_{j<k} h_j)`` (one pseudo-count: conservative), expected
       ``mu0 = h_b A_window``; ``p = P(Poisson(mu0) >= c)``. Significant when
       ``p < false_alarm / K`` (Bonferroni over the K candidate positions, so the
       false-return rate on a noise-only pixel is <= ``false_alarm``, up to the noise of
       h_b) and ``c >= min_counts``.
    4. Sub-bin location, ``refine``: ``"ml"`` (default) maximises the likelihood of the
       detector's own law over the location tau and the amplitude A: pre-jitter hazard
       ``A g_k(tau) + b`` (g: bin-integrated Gaussian pulse, b: the background hazard
       above), first-photon law, convolved with the jitter kernel
       (:func:`sim.detector.jitter_kernel`); multinomial counts in tau +- (4 sigma + 1)
       bins; Fisher scoring started from the mean shift. Unbiased under pile-up, at the
       Cramer-Rao bound (tests).
       ``"meanshift"`` iterates the Gaussian-
       weighted centroid of ``N_k`` (bandwidth ``refine_sigmas`` template sigmas) from k*,
       i.e. the peak of the histogram smoothed by a kernel wider than the pulse. For a
       Gaussian return this M-estimator has variance ``(1+2a)^-1.5 (1+a)^3 sigma^2 / n``
       with ``a = 1 / refine_sigmas^2`` (1.06x the centroid's at 2 sigmas, against 1.54x
       for the matched-filter peak itself); uniform background adds noise but no bias
       away from the gate edges. ``"parabola"``: vertex of the parabola through the
       filter output at k*-1, k*, k*+1 (|delta| <= 0.5). ``"none"``: the peak bin.
       ``R = c (t0 + (k + 0.5) dt) / 2`` at the refined (fractional) bin k.

    Parameters
    ----------
    histogram : (H, W, K) array
        First-detection counts summed over the M pulses.
    pulses : int
        M.
    bin_width_s, gate_start_s : float
        TDC bin dt and gate start t0 [s].
    pulse_sigma_s, jitter_sigma_s : float
        Gaussian sigma of the laser pulse and of the timing jitter [s].
    false_alarm : float
        Bound on the per-pixel false-return probability (default 1e-3).
    window_sigmas : float
        Half-width of the test window in template sigmas.
    min_counts : int
        Minimum detections in the window for a return.
    refine : {"ml", "meanshift", "parabola", "none"}
        Sub-bin refinement of the peak (step 4).
    refine_sigmas : float
        Mean-shift bandwidth in template sigmas.

    Returns
    -------
    Returns
    """
    m = _check_pulses(pulses)
    _check_options(false_alarm=false_alarm, refine=refine, refine_sigmas=refine_sigmas, window_sigmas=window_sigmas)
    h = _check_hist(histogram).astype(np.float32)
    k = h.shape[-1]
    d, w = pulse_kernel(bin_width_s=bin_width_s, pulse_sigma_s=pulse_sigma_s, jitter_sigma_s=jitter_sigma_s)
    sigma_bins = math.hypot(pulse_sigma_s, jitter_sigma_s) / bin_width_s

    armed, n_hat = _armed_and_coates(h, m)
    y = matched_filter(n_hat, weights=w)
    kstar = np.argmax(y, axis=-1)
    c_win, mu0, hazard, pvalue = _window_test(h, armed, kstar, window_sigmas * sigma_bins,
                                              BACKGROUND_EXCLUSION_SIGMAS * sigma_bins)
    significant = (pvalue < false_alarm / k) & (c_win >= min_counts)

    peak = kstar.astype(np.float64)
    if refine == "parabola" and k >= 3:
        peak = peak + _parabola_offset(y, kstar)
    elif refine in ("meanshift", "ml"):
        sel = np.nonzero(significant)
        if sel[0].size:
            tau = _mean_shift(n_hat[sel], kstar[sel], bandwidth=refine_sigmas * sigma_bins)
            if refine == "ml":
                bg = -np.log1p(-np.minimum(hazard[sel], 0.5))
                _, wj = jitter_kernel(jitter_sigma_s / bin_width_s)
                tau = _ml_location(h[sel], tau, pulses=m, sigma_bins=pulse_sigma_s / bin_width_s, jitter_weights=wj,
                                   background=bg)
            peak[sel] = tau
    peak = np.where(significant, peak, np.nan)
    rng_m = bin_to_range(peak, bin_width_s=bin_width_s, gate_start_s=gate_start_s)
    return Returns(rng_m.astype(np.float32), peak.astype(np.float32), c_win.astype(np.float32),
                   mu0.astype(np.float32), pvalue, significant)


def _window_sums(h: np.ndarray, armed: np.ndarray, kstar: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray]:
    """Counts of ``h`` (..., K) and armed exposure of ``armed`` (..., K) summed over the
    window ``kstar +- half`` clipped to the gate, (...) float64 each."""
    k = h.shape[-1]
    widx = kstar[..., None] + np.arange(-half, half + 1)
    inside = (widx >= 0) & (widx < k)
    widx = np.clip(widx, 0, k - 1)
    return ((np.take_along_axis(h, widx, -1) * inside).sum(-1, dtype=np.float64),
            (np.take_along_axis(armed, widx, -1) * inside).sum(-1, dtype=np.float64))


def _window_test(h: np.ndarray, armed: np.ndarray, kstar: np.ndarray, window_bins: float, exclusion_bins: float):
    """Step 3 of :func:`detect_returns` at the peaks ``kstar`` (...): window counts
    ``c_win`` in ``kstar +- ceil(window_bins)``, the background hazard ``h_b`` from outside
    ``kstar +- ceil(exclusion_bins)``, its expectation ``mu0`` in the window and the
    p-value ``P(Poisson(mu0) >= c_win)``; returns ``(c_win, mu0, hazard, pvalue)``, (...)
    float64 each."""
    c_win, a_win = _window_sums(h, armed, kstar, max(1, int(math.ceil(window_bins))))
    c_x, a_x = _window_sums(h, armed, kstar, max(1, int(math.ceil(exclusion_bins))))
    c_out = h.sum(-1, dtype=np.float64) - c_x
    a_out = armed.sum(-1, dtype=np.float64) - a_x
    hazard = (c_out + 1.0) / (a_out + 1.0)
    mu0 = hazard * a_win
    with np.errstate(invalid="ignore"):
        pvalue = np.where(c_win >= 1, gammainc(np.maximum(c_win, 1), mu0), 1.0)  # P(Poisson(mu0) >= c)
    return c_win, mu0, hazard, pvalue


def _parabola_offset(y: np.ndarray, kstar: np.ndarray) -> np.ndarray:
    """Offset in [-0.5, 0.5] bins (...) of the vertex of the parabola through the filter
    output ``y`` (..., K) at ``kstar - 1, kstar, kstar + 1``; 0 at the gate's edges and
    where the parabola does not open downwards."""
    k = y.shape[-1]
    kc = np.clip(kstar, 1, k - 2)[..., None]
    ym = np.take_along_axis(y, kc - 1, -1)[..., 0].astype(np.float64)
    y0 = np.take_along_axis(y, kc, -1)[..., 0].astype(np.float64)
    yp = np.take_along_axis(y, kc + 1, -1)[..., 0].astype(np.float64)
    curv = ym - 2 * y0 + yp
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(curv < 0, 0.5 * (ym - yp) / curv, 0.0)
    inner = (kstar >= 1) & (kstar <= k - 2)
    return np.where(inner, np.clip(delta, -0.5, 0.5), 0.0)


def _mean_shift(n_hat: np.ndarray, kstar: np.ndarray, *, bandwidth: float, iterations: int = 8) -> np.ndarray:
    """Gaussian mean shift along K for each row of ``n_hat`` (n, K), from bin ``kstar``.

    Returns the fractional bin index k (centre of bin k at k + 0.5 is the time
    coordinate, so ``R = c (t0 + (k + 0.5) dt) / 2`` holds for the result).
    """
    k = n_hat.shape[-1]
    half = int(math.ceil(3 * bandwidth)) + 2
    offs = np.arange(-half, half + 1)
    idx = kstar[:, None] + offs[None, :]
    inside = (idx >= 0) & (idx < k)
    vals = np.take_along_axis(n_hat, np.clip(idx, 0, k - 1), -1).astype(np.float64) * inside
    pos = idx.astype(np.float64)
    tau = kstar.astype(np.float64)
    for _ in range(iterations):
        g = np.exp(-0.5 * ((pos - tau[:, None]) / bandwidth) ** 2) * vals
        sw = g.sum(-1)
        new = np.where(sw > 0, (g * pos).sum(-1) / np.where(sw > 0, sw, 1), tau)
        new = np.clip(new, kstar - half + 2, kstar + half - 2)  # stay where the window holds data
        if np.max(np.abs(new - tau), initial=0) < 1e-4:
            tau = new
            break
        tau = new
    return tau


def _ml_location(h: np.ndarray, tau0: np.ndarray, *, pulses: int, sigma_bins: float, jitter_weights: np.ndarray,
                 background: np.ndarray, iterations: int = 12) -> np.ndarray:
    """Maximum-likelihood return location under the jittered first-photon law, per row.

    Model (the detector's, docs/physics.md#first-photon-law): pre-jitter hazard per bin ``lam_j = A g_j(tau) + b``
    (g: bin-integrated Gaussian of ``sigma_bins`` centred at tau + 0.5, b: background
    events per bin), first detection ``P_j = exp(-sum_{i<j} lam_i)(1 - exp(-lam_j))``,
    recorded law ``P_k = sum_d w_d P_{k-d}`` (jitter; outside the gate: lost). Categories:
    each recorded bin in the window tau0 +- (4 sigma + 1), all bins before it, and "after
    it or none" (the pulses that survive the return: they fix A, hence tau under
    pile-up). Multinomial likelihood; (tau, A) by Fisher scoring with analytic
    derivatives, steps limited to one sigma.

    h : (n, K) counts; tau0, background : (n,). Returns tau (n,), fractional bin index.
    """
    n, k = h.shape
    s = sigma_bins
    w = np.asarray(jitter_weights, np.float64)
    lj = w.size // 2
    d = np.arange(-lj, lj + 1)
    half = int(math.ceil(4 * s)) + 1
    nw = 2 * half + 1
    base = np.rint(tau0).astype(np.int64)
    idx_w = base[:, None] + np.arange(-half, half + 1)  # recorded window
    in_w = (idx_w >= 0) & (idx_w < k)
    hw = np.take_along_axis(h, np.clip(idx_w, 0, k - 1), -1).astype(np.float64) * in_w
    w_lo = np.clip(idx_w[:, 0], 0, k)
    cum = np.concatenate([np.zeros((n, 1)), np.cumsum(h, -1, dtype=np.float64)], -1)
    h_before = np.take_along_axis(cum, w_lo[:, None], -1)[:, 0]
    h_after = pulses - h_before - hw.sum(-1)  # after the window, or none
    idx_e = base[:, None] + np.arange(-half - lj, half + lj + 1)  # pre-jitter bins feeding the window
    in_e = (idx_e >= 0) & (idx_e < k)
    # P(0 <= j + D < w_lo) for j in the extended window: jitter into "before"
    rec = idx_e[:, :, None] + d
    to_before = ((rec >= 0) & (rec < w_lo[:, None, None])) @ w * in_e
    # first detections before the extended window (background only), less those jittered
    # out through the gate start
    n_pre = np.clip(idx_e[:, 0], 0, k).astype(np.float64)
    b = background
    jj = np.arange(lj)
    p_lost = (np.exp(-b[:, None] * jj) * -np.expm1(-b[:, None]) * (jj[None, :] < n_pre[:, None])
              ) @ np.array([w[: lj - j].sum() for j in jj]) if lj else np.zeros(n)
    c0 = -np.expm1(-b * n_pre) - p_lost
    c_w = hw.sum(-1)
    tau = tau0.astype(np.float64).copy()
    amp = np.maximum(-np.log1p(-np.minimum(c_w / pulses, 0.999)) - b * nw, 1e-3)
    inv = 1 / (s * math.sqrt(2 * math.pi))

    # recorded window from the extended window: out_c = sum_d w_d x[c + lj - d], one
    # matrix product with the banded (nw + 2 lj, nw) matrix J[c + 2 lj - i, c] = w_i
    jmat = np.zeros((nw + 2 * lj, nw))
    for i, wd in enumerate(w):  # d = i - lj
        jmat[np.arange(nw) + 2 * lj - i, np.arange(nw)] = wd

    # per iteration: the Gaussian's CDF and density at the extended window's bin edges
    # (one evaluation per edge, shared by the two bins beside it); the three jittered
    # quantities (P, dP/dtau, dP/dA) in one matrix product
    edges = (np.concatenate([idx_e, idx_e[:, -1:] + 1], -1) - 0.5).astype(np.float64)
    in_e_f = in_e.astype(np.float64)
    b_in = b[:, None] * in_e_f
    inv_in = inv * in_e_f
    log_pre = (b * n_pre)[:, None]
    stack = np.empty((3, n, idx_e.shape[1]))
    for _ in range(iterations):
        ze = (edges - tau[:, None]) / s
        cdf = ndtr(ze)
        g = (cdf[:, 1:] - cdf[:, :-1]) * in_e_f
        phi = np.exp(-0.5 * ze * ze)
        dl_t = (phi[:, :-1] - phi[:, 1:]) * inv_in  # d g / d tau
        dl_t *= amp[:, None]  # d lam / d tau; d lam / d A = g
        lam = amp[:, None] * g + b_in
        before = np.cumsum(lam, -1) - lam
        surv = np.exp(-log_pre - before)
        e = np.exp(-lam)
        fire = 1 - e
        np.multiply(surv, fire, out=stack[0])  # P before jitter
        for i, dl in ((1, dl_t), (2, g)):
            cd = np.cumsum(dl, -1) - dl
            np.multiply(surv, e * dl - fire * cd, out=stack[i])
        jw = (stack @ jmat) * in_w  # (3, n, nw): recorded window
        jb = (stack * to_before).sum(-1)  # (3, n): jittered into "before"
        p_w = np.maximum(jw[0], 1e-300)
        p_b = np.maximum(c0 + jb[0], 1e-300)
        p_a = np.maximum(1 - p_b - p_w.sum(-1), 1e-300)
        ip = np.where(in_w, 1 / p_w, 0)
        gw_t, gw_a = jw[1], jw[2]
        gb_t, gb_a = jb[1], jb[2]
        ga_t, ga_a = -gb_t - gw_t.sum(-1), -gb_a - gw_a.sum(-1)
        hb, ha = h_before / p_b, h_after / p_a
        hip = hw * ip
        score_t = (hip * gw_t).sum(-1) + hb * gb_t + ha * ga_t
        score_a = (hip * gw_a).sum(-1) + hb * gb_a + ha * ga_a
        ipt = ip * gw_t
        i_tt = pulses * ((ipt * gw_t).sum(-1) + gb_t * gb_t / p_b + ga_t * ga_t / p_a)
        i_ta = pulses * ((ipt * gw_a).sum(-1) + gb_t * gb_a / p_b + ga_t * ga_a / p_a)
        i_aa = pulses * ((ip * gw_a * gw_a).sum(-1) + gb_a * gb_a / p_b + ga_a * ga_a / p_a)
        det = i_tt * i_aa - i_ta ** 2
        ok = det > 0
        safe = np.where(ok, det, 1)
        d_t = np.where(ok, (i_aa * score_t - i_ta * score_a) / safe, 0)
        d_a = np.where(ok, (i_tt * score_a - i_ta * score_t) / safe, 0)
        tau = np.clip(tau + np.clip(d_t, -s, s), base - half + 1, base + half - 1)
        amp = np.clip(amp + d_a, 0.5 * amp, 2 * amp + 1e-3)
    return tau


def range_image(histogram, *, pulses: int, bin_width_s: float, gate_start_s: float, pulse_sigma_s: float,
                jitter_sigma_s: float = 0.0, false_alarm: float = 1e-3, window_sigmas: float = 2.0,
                min_counts: int = 2, refine: str = "ml", refine_sigmas: float = 2.0) -> np.ndarray:
    """Range image [m] by matched filter, NaN where no significant return.

    See :func:`detect_returns` for the method and the parameters.

    Only the pixels that pass :func:`significance_screen` (a necessary condition for a
    significant return, cheap to test) go through the matched filter and the refinement;
    the others cannot be significant, so the image is that of :func:`detect_returns`.

    Returns
    -------
    (H, W) float32
    """
    kw = dict(pulses=pulses, bin_width_s=bin_width_s, gate_start_s=gate_start_s, pulse_sigma_s=pulse_sigma_s,
              jitter_sigma_s=jitter_sigma_s, false_alarm=false_alarm, window_sigmas=window_sigmas,
              min_counts=min_counts, refine=refine, refine_sigmas=refine_sigmas)
    h = _check_hist(histogram)
    if h.dtype.kind != "u" or h.ndim < 2:  # the screen needs non-negative integer counts
        return detect_returns(h, **kw).range_m
    # the options are checked here, not only by detect_returns: it may get no pixel
    _check_pulses(pulses)
    _check_options(false_alarm=false_alarm, refine=refine, refine_sigmas=refine_sigmas, window_sigmas=window_sigmas)
    pulse_kernel(bin_width_s=bin_width_s, pulse_sigma_s=pulse_sigma_s, jitter_sigma_s=jitter_sigma_s)
    cand = significance_screen(h, pulses=pulses, bin_width_s=bin_width_s, pulse_sigma_s=pulse_sigma_s,
                               jitter_sigma_s=jitter_sigma_s, false_alarm=false_alarm,
                               window_sigmas=window_sigmas, min_counts=min_counts)
    out = np.full(h.shape[:-1], np.nan, np.float32)
    if cand.any():
        out[cand] = detect_returns(h[cand], **kw).range_m
    return out


def significance_screen(histogram, *, pulses: int, bin_width_s: float, pulse_sigma_s: float,
                        jitter_sigma_s: float = 0.0, false_alarm: float = 1e-3, window_sigmas: float = 2.0,
                        min_counts: int = 2, block: int = 25) -> np.ndarray:
    """Pixels that may hold a significant return (:func:`detect_returns`, step 3).

    A necessary condition, exact for non-negative integer counts. The test of step 3 is
    made at the matched-filter peak k*, so a pixel can be significant only if *some*
    window position k passes it with a background hazard and a window exposure no larger
    than the pixel's at k*:

    * hazard ``h_lb = (n - max_k c_excl(k) + 1) / (A - min_k A'_excl(k) + 1)`` (n, A: the
      pixel's detections and armed exposure; c_excl the detections inside the excluded
      window k +- 5 sigma, ``A'`` a lower bound of its armed exposure, below);
    * window exposure ``A'_win(k) = n_win(k) (M - C_hi(k)) <= sum_window (M - C_i)``, C_i
      the detections before bin i (non-decreasing), C_hi the count at the window's end,
      n_win the window's bins inside the gate;
    * ``P(Poisson(mu) >= c) < false_alarm / K`` exactly when ``mu < mu_max(c) =
      gammaincinv(c, false_alarm / K)`` (the p-value grows with mu).

    The screen is ``any_k h_lb A'_win(k) < mu_max(c_win(k))`` (with a 1e-6 relative margin
    for rounding), on sliding sums of one cumulative sum, first per ``block`` of positions
    (the block's largest count against its smallest exposure), then position by position
    in the blocks that pass: a few passes over the histogram, against the matched filter's
    FFT of every pixel.

    Parameters
    ----------
    histogram : (..., K) unsigned integer array
    pulses, bin_width_s, pulse_sigma_s, jitter_sigma_s, false_alarm, window_sigmas, min_counts
        As :func:`detect_returns`.
    block : int
        Window positions per block of the first pass.

    Returns
    -------
    (...) bool
        False where :func:`detect_returns` surely finds no significant return.
    """
    from scipy.special import gammaincinv

    m = _check_pulses(pulses)
    h = _check_hist(histogram)
    if h.dtype.kind != "u":
        raise ValueError(f"histogram: the screen needs unsigned integer counts, got dtype {h.dtype}")
    shape, k = h.shape[:-1], h.shape[-1]
    h = np.ascontiguousarray(h.reshape(-1, k).T)  # (K, P): bins along the slow axis
    n_px = h.shape[1]
    n_tot = h.sum(0, dtype=np.uint32 if h.dtype.itemsize <= 4 else np.uint64).astype(np.int64)  # exact, narrow accumulator
    if n_px and n_tot.max() > m:
        raise ValueError(f"histogram: holds more detections than pulses={m} in some pixel")
    sigma_bins = math.hypot(pulse_sigma_s, jitter_sigma_s) / bin_width_s
    hw = max(1, int(math.ceil(window_sigmas * sigma_bins)))
    hx = max(1, int(math.ceil(BACKGROUND_EXCLUSION_SIGMAS * sigma_bins)))
    # row pad + j holds C_j (detections before bin j, j = 0..K), held constant outside the
    # gate, so that a window [k - w, k + w] clipped to the gate is a difference of two slices
    pad = max(hw, hx) + 1
    cdt = h.dtype if np.iinfo(h.dtype).max >= m else np.int64
    c = np.empty((k + 1 + 2 * pad, n_px), cdt)
    c[:pad + 1] = 0
    for j in range(k):  # row by row: numpy's cumsum along an axis is far slower
        np.add(c[pad + j], h[j], out=c[pad + j + 1])
    c[pad + k + 1:] = c[pad + k]
    a_tot = m * k - c[pad:pad + k].sum(0, dtype=np.uint64).astype(np.float64)  # sum_k (M - C_k), exact
    cols = np.arange(k)

    def n_in(half):  # bins of the window [k - half, k + half] inside the gate
        return (np.minimum(cols + half + 1, k) - np.maximum(cols - half, 0)).astype(np.float32)

    # smallest n_win (M - C_hi) over the positions (a lower bound of the excluded window's
    # armed exposure): M - C_hi does not increase with k and n_win is constant inside, so
    # only the edge positions and the last inner one can hold it
    rows = np.arange(k)
    if k > 2 * hx + 1:
        rows = np.r_[0:hx, k - hx - 1:k]
    a_x = np.subtract(m, c[pad + hx + 1 + rows], dtype=np.float32)
    a_x *= n_in(hx)[rows, None]
    c_x = c[pad + hx + 1:pad + hx + 1 + k] - c[pad - hx:pad - hx + k]
    hz_lb = (n_tot - c_x.max(0, initial=0) + 1.0) / (a_tot - a_x.min(0, initial=np.inf) + 1.0)
    hz_lb = (hz_lb * (1 - 1e-6)).astype(np.float32)
    del c_x
    c_w = c[pad + hw + 1:pad + hw + 1 + k] - c[pad - hw:pad - hw + k]  # (K, P)
    cmax = int(c_w.max(initial=0))
    mu_max = np.full(cmax + 1, -np.inf)
    lo_c = max(1, int(min_counts))  # c_win = 0 has p = 1; c_win < min_counts never counts
    if lo_c <= cmax:
        mu_max[lo_c:] = gammaincinv(np.arange(lo_c, cmax + 1, dtype=np.float64), false_alarm / k) * (1 + 1e-6)
    mu_max = mu_max.astype(np.float32)
    # pass 1, per block of positions: largest count against the smallest exposure
    # (n_win at its smallest in the block, M - C_hi at the block's last position)
    starts = np.arange(0, k, block)
    ends = np.minimum(starts + block, k) - 1
    if k % block:  # zero counts never pass: pad to whole blocks
        c_w = np.concatenate([c_w, np.zeros((block - k % block, n_px), c_w.dtype)])
    c_blk = c_w.reshape(-1, block, n_px).max(1)  # (B, P)
    n_blk = np.minimum.reduceat(n_in(hw), starts)
    a_blk = np.subtract(m, c[pad + hw + 1 + ends], dtype=np.float32) * n_blk[:, None]
    blk, pix = np.nonzero(a_blk * hz_lb < mu_max[c_blk])
    out = np.zeros(n_px, bool)
    if blk.size:
        # pass 2, the positions of the blocks that passed
        pos = starts[blk, None] + np.arange(block)
        inside = pos < k
        pos = np.minimum(pos, k - 1)
        pix2 = np.broadcast_to(pix[:, None], pos.shape)
        cw = c_w[pos, pix2]
        mu = (m - c[pad + hw + 1 + pos, pix2]).astype(np.float32) * n_in(hw)[pos] * hz_lb[pix2]
        ok = ((mu < mu_max[cw]) & inside).any(-1)
        out[pix[ok]] = True
    return out.reshape(shape)


def peak_range(histogram, *, bin_width_s: float, gate_start_s: float, min_counts: int = 3) -> np.ndarray:
    """Plain peak picking: range of the raw histogram's fullest bin.

    No pile-up correction and no background model: biased early under pile-up and
    prone to noise peaks under strong background; the simple baseline.

    Parameters
    ----------
    histogram : (H, W, K) array
    bin_width_s, gate_start_s : float
        TDC bin dt and gate start t0 [s].
    min_counts : int
        Minimum counts in the peak bin for a return.

    Returns
    -------
    (H, W) float32
        ``c (t0 + (k* + 0.5) dt) / 2`` [m], NaN where the peak holds < ``min_counts``.
    """
    h = _check_hist(histogram)
    kstar = np.argmax(h, axis=-1)
    peak = np.take_along_axis(h, kstar[..., None], -1)[..., 0]
    r = bin_to_range(kstar, bin_width_s=bin_width_s, gate_start_s=gate_start_s)
    return np.where(peak >= min_counts, r, np.nan).astype(np.float32)
