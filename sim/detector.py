"""Gm-APD array detector: first-photon law, defects, timing jitter, crosstalk (docs/physics.md#gm-apd-detector).

Input per frame (from the renderer), for a detector of ``H x W`` pixels and ``K`` TDC bins:

* ``signal_photons`` (H, W, K): signal photons per pulse per TDC bin reaching each pixel,
  *before* PDE and fill factor, already convolved with the pulse shape;
* ``background_rate_hz`` (H, W): background photons per second reaching each pixel,
  *before* PDE and fill factor (spread uniformly over the gate).

Model, one pixel and one pulse (bin k = 0..K-1 of width dt from the gate start):

* mean primary events ``N_k = pde * fill * (S_k + B dt) + DCR_pix dt``;
* first detection in bin k: ``P_k = exp(-sum_{j<k} N_j) (1 - exp(-N_k))``, none:
  ``P_none = exp(-sum_k N_k)``; M pulses per frame, re-armed every pulse, so the frame
  histogram of a pixel is ``Multinomial(M; P_1..P_K, P_none)``.
* defects: hot pixels (DCR = ``hot_pixel_rate_hz``) and dead pixels (never fire, and are
  not fired by crosstalk) are drawn once from the detector seed, fixed for a sequence.
* timing jitter (Gaussian, sigma = ``timing_jitter_ps``) moves the *detection*, not the
  photons: the first-detection law is convolved with the jitter kernel, never N_k.
  Discretisation: a bin offset D with the discrete Gaussian law
  ``P(D=d) = exp(-s^2) I_d(s^2)``, ``s = sigma / dt`` (:func:`jitter_kernel`), whose
  variance is exactly s^2, so binned times spread as sqrt(sigma_pulse^2 + sigma_jitter^2).
  (Taking the time uniform within its bin before adding a Gaussian would add a spurious
  1/6 bin^2 of variance for a smooth pulse: 21 % too much jitter at 300 ps / 500 ps.)
* **gate edges**: a detection jittered outside ``[0, K)`` is *lost* (the TDC records only
  inside the gate); it counts as "no detection" in both modes. The avalanche still
  happened, so in events mode it still fires crosstalk.
* **crosstalk** (probability ``p = crosstalk_probability`` per 4-neighbour per firing):
  a firing pixel fires each armed 4-neighbour in the *same* TDC bin as its own avalanche
  (optical crosstalk is sub-ns, shorter than a bin), before jitter; each fired pixel then
  gets its own independent jitter. Crosstalk-fired pixels fire their neighbours in turn
  (cascades). A pixel fires at most once per pulse: one that fired earlier in the pulse,
  or in the same bin, is not re-armed. Dead pixels neither fire nor are fired.

Two sampling modes, exact and equal in distribution when ``p = 0``:

* **events**: raw per-pulse output (:class:`Events`: pulse, row, col, tdc_bin of every
  recorded detection). Crosstalk is exact: one coin per directed neighbour edge and pulse
  (drawn sparsely by geometric skipping), and the firing time of every pixel is the
  fixed point ``T_v = min(X_v, min_{u -> v coin} T_u)`` (X = own first primary), i.e. the
  earliest own-primary time over the pixels that reach v through successful coins.
* **histogram**: per-pixel counts drawn without per-pulse work: detections per pixel
  ``Binomial(M, 1 - P_none)``, then each detection's bin. Background-only pixels
  (N_k = n constant: the bulk of a frame) are drawn from their exact *recorded* law,
  jitter and gate edges included, without a jitter draw: in the gate's interior
  (L <= k < K - L, L the jitter kernel's reach) that law is again geometric, so
  ``Binomial(c, m_int)`` of a pixel's c detections land there, at
  ``L + floor(E / n) mod (K - 2L)`` with E ~ Exp(1) (E mod nK' is exactly an exponential
  truncated to K' bins: memorylessness), and the rest in the 2L edge bins or lost, by
  their law (:meth:`Detector._edge_law`). Signal-bearing pixels (any S_k > 0) get a
  K-length CDF and a vectorised bisection, plus one jitter offset per detection. Cost
  grows with detections and signal-bearing pixels, not with M K (measured on 64 x 64 x
  400 frames: ~35 ns per detection, 4.3e5 detections at M = 200, 2.8e6 at M = 1000).
  Crosstalk, *tree (Bethe) approximation*: the coins are drawn as in events mode, but a
  coin u -> v in a pulse brings v an independent draw of u's firing time excluding v,
  ``T_u = min(X_u, T_w over coins w -> u, w != v)``, X_w an independent draw of w's own
  first-detection law, recursively (a subcritical branching process, 3 p < 1; cascades
  included). Pulses of v that receive no candidate are drawn as above. This is exact
  when the coin paths form no loop: it neglects the 4-cycles of the grid (four coins,
  O(p^4)) and the pixel-to-pixel correlation within a pulse (the per-pixel histogram law
  is all that histogram mode represents). Measured against events mode (9 x 9 pixels,
  0.75 background events per gate, one 3-pe pixel, 1e5 pulses): indistinguishable for
  every p <= 0.24 allowed (rms z-score 0.9-1.0 over the 81 detection probabilities, mean
  difference <= 3e-4), where a first-order approximation without cascades is low by up
  to 0.045 at p = 0.2 (tests).

Random streams: the defect map comes from ``SeedSequence(seed, spawn_key=(DEFECT_STREAM,))``;
every sampling call takes a ``numpy.random.Generator`` from the caller (the sequence layer
derives one per frame from (seed, frame index)). Same inputs and generator state give
identical bytes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ive

from .blade_states import SignalStates
from .scenario import DetectorConfig

DEFECT_STREAM = 0x44454645  # "DEFE": spawn key of the defect-map stream (> any frame index)
_PULSE_CHUNK_ELEMS = 1 << 21  # events mode: pulses x pixels processed at once
_EXP_MIN_RATE = 1e-6  # histogram mode: background rates per bin [events] for which bins are drawn as
_EXP_MAX_RATE = 50.0  # floor(E / n) mod K (below: E / n loses precision; above: e^(n L) overflows)


# --------------------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Events:
    """Raw per-pulse detections of one frame, sorted by (pulse, row, col).

    Attributes
    ----------
    pulse : (E,) uint32
        Pulse index 0..M-1 of each detection.
    row, col : (E,) uint16
        Pixel of each detection.
    tdc_bin : (E,) uint32
        TDC code 0..K-1 (after jitter; detections jittered outside the gate are absent).
    shape : (int, int)
        (H, W) of the array.
    n_bins : int
        K, TDC bins in the gate.
    pulses : int
        M, pulses in the frame.
    """

    pulse: np.ndarray
    row: np.ndarray
    col: np.ndarray
    tdc_bin: np.ndarray
    shape: tuple[int, int]
    n_bins: int
    pulses: int

    def __len__(self) -> int:
        return int(self.pulse.size)

    def to_histogram(self) -> np.ndarray:
        """The frame histogram (H, W, K): see :func:`events_to_histogram`."""
        return events_to_histogram(self)


def histogram_dtype(pulses: int) -> np.dtype:
    """Count dtype of a frame histogram, the narrowest that holds M in every bin: uint8 if
    M <= 255, uint16 if M <= 65535, else uint32 (a bin holds at most M detections). The
    narrow type halves what is hashed, compressed, stored and read of a 200-pulse frame
    (measured on elf4_hover_100m: Blosc 2.4 -> 1.3 ms, SHA-256 2.9 -> 1.5 ms)."""
    for dt in (np.uint8, np.uint16):
        if pulses <= np.iinfo(dt).max:
            return np.dtype(dt)
    return np.dtype(np.uint32)


def events_to_histogram(events: Events) -> np.ndarray:
    """Accumulate raw events into the frame histogram.

    Parameters
    ----------
    events : Events

    Returns
    -------
    (H, W, K) :func:`histogram_dtype` (uint8 for M <= 255, uint16, uint32)
        First detections per pixel and TDC bin, summed over the M pulses.
    """
    h, w = events.shape
    k = events.n_bins
    flat = (events.row.astype(np.int64) * w + events.col) * k + events.tdc_bin
    counts = np.bincount(flat, minlength=h * w * k)
    return counts.astype(histogram_dtype(events.pulses)).reshape(h, w, k)


@dataclass(frozen=True)
class DetectorOutput:
    """One frame out of the detector: the histogram, and the raw events in events mode."""

    histogram: np.ndarray
    events: Events | None


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def jitter_kernel(sigma_bins: float) -> tuple[np.ndarray, np.ndarray]:
    """Distribution of the TDC-bin offset caused by Gaussian timing jitter.

    The discrete Gaussian ``P(D=d) = exp(-s^2) I_d(s^2)`` (I: modified Bessel function;
    the law of the difference of two Poisson(s^2 / 2) variables), ``s = sigma / dt``. Its
    variance is exactly s^2 for every s, so that binned detection times spread as
    ``sqrt(sigma_pulse^2 + sigma_jitter^2)`` for a pulse that is smooth on the bin scale
    (the band-limited limit); a sub-bin jitter still moves a fraction ~ s^2 / 2 of the
    detections to each neighbouring bin.

    Parameters
    ----------
    sigma_bins : float
        Jitter sigma in units of the TDC bin (>= 0).

    Returns
    -------
    offsets : (2L+1,) int64
        d = -L..L with L = ceil(6 s) + 2 (``[0]`` for s = 0).
    weights : (2L+1,) float64
        P(D = d), symmetric, normalised after truncation (dropped mass < 1e-9).
    """
    if not (math.isfinite(sigma_bins) and sigma_bins >= 0):
        raise ValueError(f"sigma_bins: must be finite and >= 0, got {sigma_bins!r}")
    if sigma_bins == 0:
        return np.zeros(1, np.int64), np.ones(1)
    half = int(math.ceil(6 * sigma_bins)) + 2
    d = np.arange(-half, half + 1)
    w = ive(np.abs(d), sigma_bins * sigma_bins)  # exp(-s^2) I_|d|(s^2)
    return d.astype(np.int64), w / w.sum()


class _DiscreteSampler:
    """Exact inverse-CDF sampling of a small discrete law, with a guide table.

    ``sampler.draw(rng, n)`` returns ``values[i]`` with probability ``weights[i]``: the
    table answers directly for cells of width 2^-bits that contain no CDF step; the few
    others fall back to a binary search.
    """

    def __init__(self, weights: np.ndarray, values: np.ndarray, table_bits: int = 12):
        cdf = np.cumsum(weights, dtype=np.float64)
        cdf /= cdf[-1]
        cdf[-1] = 1.0
        self.cdf = cdf
        self.values = np.asarray(values)
        g = 1 << table_bits
        edges = np.arange(g + 1, dtype=np.float64) / g
        lo = np.searchsorted(cdf, edges[:-1], side="right")  # #{cdf <= j/G}
        hi = np.searchsorted(cdf, edges[1:], side="left")  # #{cdf < (j+1)/G}
        self.table = self.values[np.minimum(lo, cdf.size - 1)]
        self.ambiguous = hi != lo
        self.g = g
        # small integer values: one byte-wide table whose ambiguous cells hold a sentinel,
        # so a draw is one narrow gather and one comparison
        self._small = None
        v = self.values
        if np.issubdtype(v.dtype, np.integer) and v.size and -127 <= v.min() and v.max() <= 126:
            small = self.table.astype(np.int8)
            small[self.ambiguous] = 127
            self._small = small

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n independent draws. The cell is drawn as an integer; only in cells holding a
        CDF step is the position within the cell drawn (uniform), so the law is exact."""
        cell = rng.integers(0, self.g, size=n, dtype=np.uint16 if self.g <= 1 << 16 else np.int64)
        if self._small is not None:
            out = self._small.take(cell)
            amb = np.flatnonzero(out == 127)
        else:
            out = self.table[cell]
            amb = np.flatnonzero(self.ambiguous[cell])
        if amb.size:
            u = (cell[amb] + rng.random(amb.size)) / self.g
            i = np.searchsorted(self.cdf, u, side="right")
            out[amb] = self.values[np.minimum(i, self.cdf.size - 1)]
        return out


@dataclass
class _Law:
    """Crosstalk-free, jitter-free first-detection law of every pixel of one frame."""

    n_const: np.ndarray  # (P,) constant per-bin rate of background-only pixels
    p_fire: np.ndarray  # (P,) 1 - P_none
    sig_row: np.ndarray  # (P,) row in cdf, -1 for background-only pixels
    sig_pix: np.ndarray  # (n_sig,) pixel index of each cdf row
    cdf: np.ndarray  # (n_sig, K) inclusive CDF F_k = 1 - exp(-sum_{j<=k} N_j)
    neg_inv_n: np.ndarray  # (P,) -1 / n_const on background-only pixels with n > 0, else -1
    pf_bg: np.ndarray  # (P,) p_fire on background-only pixels, else 0
    inv_n: np.ndarray  # (P,) 1 / n_const on background-only pixels with _EXP_MIN_RATE <= n <= _EXP_MAX_RATE, else 0


def _row_search(cdf: np.ndarray, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Smallest j with ``cdf[row, j] > u`` for each (row, u) (vectorised bisection;
    ``cdf`` (R, J) non-decreasing rows ending at 1, ``u`` in [0, 1))."""
    j = cdf.shape[1]
    flat = cdf.ravel()
    base = rows * j
    lo = np.zeros(rows.size, np.int64)
    hi = np.full(rows.size, j - 1, np.int64)
    for _ in range(max(1, int(math.ceil(math.log2(j))) + 1) if j > 1 else 0):
        mid = (lo + hi) >> 1
        go = flat[base + mid] > u
        hi = np.where(go, mid, hi)
        lo = np.where(go, lo, mid + 1)
    return hi


def _validate_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    return rng


# --------------------------------------------------------------------------------------
# the detector
# --------------------------------------------------------------------------------------
def defect_map(config: DetectorConfig, shape: tuple[int, int], seed: int | np.random.SeedSequence
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fixed defect map of an array: ``(dead, hot, dcr_hz)``, (H, W) bool, bool and
    float64 [Hz] (read-only; a dead pixel is never hot and has no dark counts), drawn from
    the ``DEFECT_STREAM`` child of ``seed`` (a non-negative int or a SeedSequence)."""
    if isinstance(seed, np.random.SeedSequence):
        ss = np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, DEFECT_STREAM))
    elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        ss = np.random.SeedSequence(int(seed), spawn_key=(DEFECT_STREAM,))
    else:
        raise ValueError(f"seed: expected a non-negative int or SeedSequence, got {seed!r}")
    drng = np.random.default_rng(ss)
    dead = drng.random(shape) < config.dead_pixel_fraction
    hot = (drng.random(shape) < config.hot_pixel_fraction) & ~dead
    dcr = np.where(hot, config.hot_pixel_rate_hz, config.dark_count_rate_hz).astype(np.float64)
    dcr[dead] = 0.0
    for a in (dead, hot, dcr):
        a.flags.writeable = False
    return dead, hot, dcr


def crosstalk_neighbours(dead: np.ndarray) -> np.ndarray:
    """(H W 4,) int64: the crosstalk target of (source pixel, direction up/down/left/right)
    at ``4 source + direction`` (row-major pixels), -1 where there is none or either pixel
    is dead (``dead``: (H, W) bool)."""
    h, w = dead.shape
    n_pixels = h * w
    r, c = np.divmod(np.arange(n_pixels), w)
    nbr = np.full((n_pixels, 4), -1, np.int64)
    for d, (dr, dc) in enumerate(((-1, 0), (1, 0), (0, -1), (0, 1))):
        ok = (r + dr >= 0) & (r + dr < h) & (c + dc >= 0) & (c + dc < w)
        nbr[ok, d] = (r[ok] + dr) * w + c[ok] + dc
    nbr[dead.ravel()] = -1  # a dead pixel fires nobody (it never fires anyway)
    nbr[np.isin(nbr, np.flatnonzero(dead.ravel()))] = -1  # ... and is fired by nobody
    return nbr.ravel()


def bernoulli_positions(n_slots: int, p: float, rng) -> np.ndarray:
    """Sorted positions of the successes of n_slots Bernoulli(p) trials, drawn by
    geometric skipping (cost ~ n_slots p): the gaps are ``1 + floor(E / -ln(1 - p))``,
    E ~ Exp(1), exactly geometric (no logarithm per draw, unlike ``Generator.geometric``).
    Requires n_slots p well below 2^62."""
    pos = []
    last = -1  # position of the last success drawn so far
    inv_rate = -1.0 / math.log1p(-p) if p < 1 else 0.0  # gap = 1 + floor(E / -ln(1 - p)), E ~ Exp(1)
    while last < n_slots:
        rest = (n_slots - last - 1) * p  # expected successes still to come
        size = int(rest + 6 * math.sqrt(rest) + 64)
        e = rng.standard_exponential(size)
        e *= inv_rate
        g = e.astype(np.int64)
        g += 1
        np.cumsum(g, out=g)
        g += last
        pos.append(g)
        last = int(g[-1])
    idx = np.concatenate(pos)
    return idx[idx < n_slots]


class Detector:
    """A Gm-APD array: configuration, fixed defect map, and the two frame samplers.

    Parameters
    ----------
    config : DetectorConfig
        Validated detector section of the scenario.
    pixels : int or (int, int)
        Array size: ``pixels x pixels``, or (H, W).
    seed : int or numpy.random.SeedSequence
        Seed of the defect map (drawn once, here; the same for every frame).

    Attributes
    ----------
    shape : (int, int)
        (H, W).
    n_bins : int
        K, TDC bins per gate.
    bin_width_s, gate_s, gate_start_s : float
        TDC bin dt [s], gate duration K dt [s], gate start time t0 [s].
    pulses : int
        M, pulses per frame.
    efficiency : float
        pde * fill_factor.
    hot, dead : (H, W) bool
        Defect map (a dead pixel is never hot).
    dcr_hz : (H, W) float64
        Dark count rate of each pixel [Hz] (``hot_pixel_rate_hz`` on hot pixels, 0 on dead).
    jitter_offsets : (2L+1,) int64
    jitter_weights : (2L+1,) float64
        Bin-offset law of the timing jitter (:func:`jitter_kernel`).
    """

    def __init__(self, config: DetectorConfig, pixels: int | tuple[int, int], *, seed: int | np.random.SeedSequence):
        if not isinstance(config, DetectorConfig):
            raise TypeError(f"config: expected a sim.scenario.DetectorConfig, got {type(config).__name__}")
        if isinstance(pixels, (int, np.integer)):
            shape = (int(pixels), int(pixels))
        else:
            shape = tuple(int(p) for p in pixels)
        if len(shape) != 2 or min(shape) < 1:
            raise ValueError(f"pixels: expected a positive int or (H, W), got {pixels!r}")
        self.config = config
        self.shape: tuple[int, int] = shape
        self.n_pixels = shape[0] * shape[1]
        self.n_bins = config.n_bins
        self.bin_width_s = config.tdc_bin_s
        self.gate_s = self.n_bins * self.bin_width_s
        self.gate_start_s = config.gate_start_s
        self.pulses = config.pulses_per_frame
        self.efficiency = config.pde * config.fill_factor
        self.crosstalk = config.crosstalk_probability

        self.dead, self.hot, self.dcr_hz = defect_map(config, shape, seed)

        self.jitter_offsets, self.jitter_weights = jitter_kernel(config.timing_jitter_ps / config.tdc_bin_ps)
        self._jitter_sampler = (_DiscreteSampler(self.jitter_weights, self.jitter_offsets)
                                if self.jitter_offsets.size > 1 else None)
        self._jitter_half = int(self.jitter_offsets[-1])
        # recorded edge bins from the pre-jitter bins feeding them (:meth:`_edge_law`):
        # W[i, c] = w_(j_c - i) for pre-jitter i = 0 .. 2L (low edge j = 0 .. L-1, and, for
        # the bins K-1-2L+i, the high edge j = L+1 .. 2L of that frame)
        lj = self._jitter_half
        dmat = np.arange(2 * lj + 1)[None, :] - np.arange(2 * lj + 1)[:, None]  # j - i
        wfull = np.where(np.abs(dmat) <= lj, self.jitter_weights[np.clip(dmat + lj, 0, 2 * lj)], 0.0)
        self._edge_weights = (wfull[:, :lj], wfull[:, lj + 1:])
        self._nbr = crosstalk_neighbours(self.dead)
        self._hist_dtype = histogram_dtype(self.pulses)

    def __repr__(self) -> str:
        return (f"Detector(shape={self.shape}, n_bins={self.n_bins}, pulses={self.pulses}, "
                f"hot={int(self.hot.sum())}, dead={int(self.dead.sum())})")

    # ---------------------------------------------------------------- input checks
    def _check_inputs(self, signal_photons, background_rate_hz):
        h, w = self.shape
        k = self.n_bins
        s = np.asarray(signal_photons)
        b = np.asarray(background_rate_hz)
        if s.shape != (h, w, k):
            raise ValueError(f"signal_photons: expected shape {(h, w, k)} (H, W, K), got {s.shape}")
        if b.shape != (h, w):
            raise ValueError(f"background_rate_hz: expected shape {(h, w)} (H, W), got {b.shape}")
        for name, a in (("signal_photons", s), ("background_rate_hz", b)):
            if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)) or a.dtype == bool:
                raise ValueError(f"{name}: expected a real array, got dtype {a.dtype}")
        bmin = b.min()
        if not np.isfinite(b).all() or bmin < 0:
            raise ValueError(f"background_rate_hz: must be finite and >= 0, got min {bmin!r}")
        smin = s.min()
        if not smin >= 0:  # also catches NaN
            raise ValueError(f"signal_photons: must be >= 0 and not NaN, got min {smin!r}")
        s_max = s.reshape(h * w, k).max(axis=1)
        if not np.isfinite(s_max).all():
            raise ValueError("signal_photons: must be finite, got inf")
        return s, b, s_max

    # ---------------------------------------------------------------- the law
    def _law(self, signal_photons, background_rate_hz) -> _Law:
        s, b, s_max = self._check_inputs(signal_photons, background_rate_hz)
        k = self.n_bins
        dead = self.dead.ravel()
        # N_k = pde fill (S_k + B dt) + DCR dt ; the constant part:
        n_const = (self.efficiency * b.ravel().astype(np.float64) + self.dcr_hz.ravel()) * self.bin_width_s
        n_const[dead] = 0.0
        p_fire = -np.expm1(-n_const * k)
        sig_pix = np.flatnonzero((s_max > 0) & ~dead)
        sig_row = np.full(self.n_pixels, -1, np.int64)
        sig_row[sig_pix] = np.arange(sig_pix.size)
        if sig_pix.size:
            n_k = self.efficiency * s.reshape(self.n_pixels, k)[sig_pix].astype(np.float64)
            n_k += n_const[sig_pix, None]
            cdf = -np.expm1(-np.cumsum(n_k, axis=1))
            p_fire[sig_pix] = cdf[:, -1]
        else:
            cdf = np.zeros((0, k))
        bg = (sig_row < 0) & (n_const > 0)
        with np.errstate(divide="ignore"):
            neg_inv_n = np.where(bg, -1.0 / n_const, -1.0)
        pf_bg = np.where(bg, p_fire, 0.0)
        with np.errstate(divide="ignore"):
            inv_n = np.where(bg & (n_const >= _EXP_MIN_RATE) & (n_const <= _EXP_MAX_RATE), 1.0 / n_const, 0.0)
        return _Law(n_const, p_fire, sig_row, sig_pix, cdf, neg_inv_n, pf_bg, inv_n)

    def mean_events(self, signal_photons, background_rate_hz) -> np.ndarray:
        """Mean primary events per bin ``N_k = pde fill (S_k + B dt) + DCR dt``.

        Parameters
        ----------
        signal_photons : (H, W, K) array
            Signal photons per pulse per bin before PDE and fill factor.
        background_rate_hz : (H, W) array
            Background photons per second before PDE and fill factor.

        Returns
        -------
        (H, W, K) float64
            N_k per pulse; 0 on dead pixels.
        """
        s, b, _ = self._check_inputs(signal_photons, background_rate_hz)
        n = self.efficiency * s.astype(np.float64)
        n += ((self.efficiency * b + self.dcr_hz) * self.bin_width_s)[..., None]
        n[self.dead] = 0.0
        return n

    def first_detection_law(self, signal_photons, background_rate_hz) -> tuple[np.ndarray, np.ndarray]:
        """Exact per-pulse law of the recorded TDC code, with jitter, without crosstalk.

        ``P_k = exp(-sum_{j<k} N_j)(1 - exp(-N_k))`` convolved with the jitter kernel;
        mass jittered outside the gate goes to "none".

        Returns
        -------
        prob : (H, W, K) float64
            Probability per pulse that the pixel records a detection in bin k.
        prob_none : (H, W) float64
            Probability of no recorded detection.
        """
        n = self.mean_events(signal_photons, background_rate_hz)
        lam = np.cumsum(n, axis=-1)
        p = np.exp(-(lam - n)) * -np.expm1(-n)  # exp(-sum_{j<k} N_j) (1 - exp(-N_k))
        if self.jitter_offsets.size > 1:
            k = self.n_bins
            pj = np.zeros_like(p)
            for d, wd in zip(self.jitter_offsets, self.jitter_weights):
                if d >= 0:
                    if d < k:
                        pj[..., d:] += wd * p[..., : k - d]
                elif -d < k:
                    pj[..., : k + d] += wd * p[..., -d:]
            p = pj
        return p, np.clip(1.0 - p.sum(axis=-1), 0.0, 1.0)

    def expected_signal_pe(self, signal_photons) -> np.ndarray:
        """Expected signal photoelectrons per pulse, ``pde fill sum_k S_k`` (truth).

        Parameters
        ----------
        signal_photons : (H, W, K) array

        Returns
        -------
        (H, W) float32
            0 on dead pixels.
        """
        s = np.asarray(signal_photons)
        if s.shape != (*self.shape, self.n_bins):
            raise ValueError(f"signal_photons: expected shape {(*self.shape, self.n_bins)}, got {s.shape}")
        e = self.efficiency * s.sum(axis=-1, dtype=np.float64)
        e[self.dead] = 0.0
        return e.astype(np.float32)

    def expected_background_pe(self, background_rate_hz) -> np.ndarray:
        """Expected background + dark primary events per gate, ``(pde fill B + DCR) K dt`` (truth).

        Parameters
        ----------
        background_rate_hz : (H, W) array
            Background photons per second before PDE and fill factor.

        Returns
        -------
        (H, W) float32
            Includes hot-pixel DCR; 0 on dead pixels.
        """
        b = np.asarray(background_rate_hz, dtype=np.float64)
        if b.shape != self.shape:
            raise ValueError(f"background_rate_hz: expected shape {self.shape}, got {b.shape}")
        e = (self.efficiency * b + self.dcr_hz) * self.gate_s
        e[self.dead] = 0.0
        return e.astype(np.float32)

    # ---------------------------------------------------------------- sampling primitives
    def _sample_bins(self, law: _Law, pix: np.ndarray, rng) -> np.ndarray:
        """Pre-jitter first-detection bin of one detection of each pixel ``pix`` (given it
        fired), any pixel order: background-only pixels with ``law.inv_n > 0`` as
        ``floor(E / n) mod K`` (E ~ Exp(1), see :meth:`_histogram`), other background-only
        ones by the inverse CDF ``floor(ln(1 - U F(K-1)) / -n)`` of
        ``F(k) = 1 - exp(-n (k+1))``, signal-bearing ones by bisection in their CDF."""
        pix = np.asarray(pix)
        bins = np.empty(pix.size, np.int64)
        inv = law.inv_n[pix]
        geo = inv > 0
        g = np.flatnonzero(geo)
        if g.size:
            e = rng.standard_exponential(g.size)
            e *= inv[g]
            bins[g] = np.remainder(e.astype(np.int64), self.n_bins)
        o = np.flatnonzero(~geo)
        if o.size:
            po = pix[o]
            u = rng.random(o.size)
            x = np.log1p(-u * law.pf_bg[po])
            x *= law.neg_inv_n[po]
            b = x.astype(np.int64)  # x >= 0: truncation is floor
            np.minimum(b, self.n_bins - 1, out=b)
            if law.sig_pix.size:
                rows = law.sig_row[po]
                sel = np.flatnonzero(rows >= 0)
                if sel.size:
                    b[sel] = self._bisect(law, rows[sel], u[sel])
            bins[o] = b
        return bins

    def _bisect(self, law: _Law, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Smallest k with cdf[row, k] > u * p_fire[row] (vectorised bisection)."""
        k = self.n_bins
        flat = law.cdf.ravel()
        base = rows * k
        v = u * law.cdf[rows, -1]
        lo = np.zeros(rows.size, np.int64)
        hi = np.full(rows.size, k - 1, np.int64)
        for _ in range(max(1, int(math.ceil(math.log2(k))) + 1)):
            mid = (lo + hi) >> 1
            go = flat[base + mid] > v
            hi = np.where(go, mid, hi)
            lo = np.where(go, lo, mid + 1)
        return hi

    def _jitter(self, bins: np.ndarray, rng) -> np.ndarray:
        """Add a jitter offset to every bin; lost detections (outside the gate) become K."""
        k = self.n_bins
        if self._jitter_sampler is None:
            return bins
        b = bins + self._jitter_sampler.draw(rng, bins.size)
        b[b.astype(np.uint64) >= k] = k
        return b

    def _coin_edges(self, n_pulses: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Successful crosstalk coins over (pulse, source, direction), sparse.

        Returns (pulse, source pixel, target pixel) of every success whose target exists
        and is not dead (a coin is a Bernoulli(p) per pulse and directed edge; the
        successes are found by geometric skipping, so the cost is ~ 4 M H W p).
        """
        idx = bernoulli_positions(n_pulses * self.n_pixels * 4, self.crosstalk, rng)
        per_pulse = self.n_pixels * 4
        m = idx // per_pulse
        rem = idx - m * per_pulse  # = 4 source + direction
        dst = self._nbr[rem]
        ok = np.flatnonzero(dst >= 0)
        return m[ok], rem[ok] >> 2, dst[ok]

    # ---------------------------------------------------------------- histogram mode
    def sample_histogram(self, signal_photons, background_rate_hz, rng: np.random.Generator) -> np.ndarray:
        """Draw one frame histogram directly (histogram mode).

        Exact per pixel when ``crosstalk_probability = 0``; with crosstalk, the tree
        approximation of the module docstring. Cost ~ detections + signal-bearing pixels
        x K + 4 M H W p, not M K.

        Parameters
        ----------
        signal_photons : (H, W, K) array
            Signal photons per pulse per bin before PDE and fill factor.
        background_rate_hz : (H, W) array
            Background photons per second before PDE and fill factor.
        rng : numpy.random.Generator
            This frame's random stream.

        Returns
        -------
        (H, W, K) :func:`histogram_dtype` (uint8 for M <= 255, uint16, uint32)
            First detections per bin summed over the M pulses.
        """
        rng = _validate_rng(rng)
        return self._histogram(self._law(signal_photons, background_rate_hz), self.pulses, rng)

    def _histogram(self, law: _Law, m: int, rng) -> np.ndarray:
        """(H, W, K) histogram of ``m`` pulses of the law ``law`` (see :meth:`sample_histogram`).

        The bulk of a frame, the background-only pixels (rate n per bin, :meth:`_edge_law`),
        takes no jitter draw: their recorded law (jitter included) is, in the gate's
        interior ``L <= j < K - L`` (L: the jitter's reach), the geometric ``r^j`` again
        (r = e^-n), of mass ``m_int``; a pixel's c detections split as
        ``Binomial(c, m_int)`` interior ones, drawn as ``L + floor(E / n) mod (K - 2L)``
        with E ~ Exp(1) (E mod nK' is exactly the exponential truncated to K' bins, by
        memorylessness: no logarithm), and the rest, drawn one by one from the pixel's
        2L edge bins and "lost" (jittered out of the gate). Signal-bearing pixels, and
        background-only ones outside ``_EXP_MIN_RATE .. _EXP_MAX_RATE``, are drawn by
        :meth:`_sample_bins` plus a jitter offset, as are crosstalk-fired detections.
        Pixel block by pixel block (cache-sized work arrays), one ``bincount`` makes the
        block's histogram.
        """
        npx, k = self.n_pixels, self.n_bins
        xt_pix = xt_bins = None
        w_xt = 0
        if self.crosstalk > 0:
            xt_pix, xt_bins = self._crosstalk_pairs(law, rng, m)
            w_xt = np.bincount(xt_pix, minlength=npx)
        counts = rng.binomial(m - w_xt, law.p_fire)
        half = self._jitter_half
        k_int = k - 2 * half
        geo = law.inv_n > 0
        if k_int < 1:
            geo[:] = False  # a gate no wider than the jitter: every detection by inverse CDF
        geo_pix = np.flatnonzero(geo)
        m_int, edge_cdf = self._edge_law(law.n_const[geo_pix])
        c_int = np.zeros(npx, np.int64)
        c_int[geo_pix] = rng.binomial(counts[geo_pix], m_int)
        # (pixel, bin) of every other detection, sorted by pixel: edge bins of the
        # background-only pixels, then the other pixels, then crosstalk
        c_edge = counts[geo_pix] - c_int[geo_pix]
        e_pix = np.repeat(geo_pix, c_edge)
        e_row = np.repeat(np.arange(geo_pix.size), c_edge)
        cat = _row_search(edge_cdf, e_row, rng.random(e_pix.size))  # category 0 .. 2L (lost)
        e_bin = np.where(cat < half, cat, cat + k_int)  # 0 .. L-1, K-L .. K-1; 2L -> K (lost)
        rare = np.flatnonzero(~geo & (counts > 0))
        r_pix = np.repeat(rare, counts[rare])
        r_bin = self._jitter(self._sample_bins(law, r_pix, rng), rng)
        parts = [(e_pix, e_bin), (r_pix, r_bin)]
        if xt_pix is not None and xt_pix.size:
            parts.append((xt_pix, self._jitter(xt_bins, rng)))
        parts = [(p[b < k], b[b < k]) for p, b in parts]
        out = np.empty((npx, k), self._hist_dtype)
        chunk = max(1, (1 << 17) // k)  # pixel blocks: cache-sized work arrays
        offsets = np.arange(half, chunk * k, k, dtype=np.int64)  # bin L of each pixel of a block
        starts = np.concatenate([[0], np.cumsum(c_int)])
        for p0 in range(0, npx, chunk):
            p1 = min(npx, p0 + chunk)
            c = c_int[p0:p1]
            e = rng.standard_exponential(int(starts[p1] - starts[p0]))
            e *= np.repeat(law.inv_n[p0:p1], c)
            x = e.astype(np.int64)
            np.remainder(x, max(k_int, 1), out=x)
            x += np.repeat(offsets[:p1 - p0], c)
            idx = [x]
            for pix, b in parts:
                j0, j1 = np.searchsorted(pix, [p0, p1])
                idx.append((pix[j0:j1] - p0) * k + b[j0:j1])
            local = np.bincount(np.concatenate(idx), minlength=(p1 - p0) * k)
            out[p0:p1] = local.reshape(p1 - p0, k)
        return out.reshape(*self.shape, k)

    def _edge_law(self, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Recorded law of one detection of background-only pixels of rate ``n`` (G,) per
        bin, split as in :meth:`_histogram`: ``m_int`` (G,), the probability of the
        interior ``L <= j < K - L``, and (G, 2L + 1) the CDF, given "not interior", of
        the categories bins 0 .. L-1, bins K-L .. K-1, lost.

        Pre-jitter, ``p_i = (1 - r) r^i / (1 - r^K)`` (r = e^-n); recorded
        ``q_j = sum_d w_d p_{j-d}`` (jitter w, offsets -L..L), which inside the interior is
        ``r^j (1 - r) C / (1 - r^K)`` with ``C = sum_d w_d r^-d``, so
        ``m_int = C r^L (1 - r^(K-2L)) / (1 - r^K)``; the 2L edge bins by the sum itself.
        """
        k, half = self.n_bins, self._jitter_half
        n = np.asarray(n, np.float64)
        if half == 0:
            return np.ones(n.size), np.ones((n.size, 1))
        w = self.jitter_weights
        g = -np.expm1(-n * k)  # 1 - r^K
        i = np.arange(2 * half + 1)  # pre-jitter bins 0 .. 2L, and K-1-2L .. K-1
        r_i = np.exp(-n[:, None] * i)  # r^i
        c_sum = (r_i[:, ::-1] * w).sum(1) / r_i[:, half]  # C = sum_d w_d r^-d = r^-L sum_d w_d r^(L-d)
        m_int = c_sum * np.exp(-n * half) * -np.expm1(-n * (k - 2 * half)) / g
        p_lo = r_i * (-np.expm1(-n) / g)[:, None]  # p_i, i = 0 .. 2L
        p_hi = p_lo * np.exp(-n * (k - 1 - 2 * half))[:, None]  # p_i, i = K-1-2L .. K-1
        q = np.concatenate([p_lo @ self._edge_weights[0], p_hi @ self._edge_weights[1]], 1)
        rest = 1.0 - m_int
        lost = np.maximum(rest - q.sum(1), 0.0)
        cdf = np.cumsum(np.concatenate([q, lost[:, None]], 1), 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cdf /= cdf[:, -1:]
        cdf[:, -1] = 1.0
        return np.clip(m_int, 0.0, 1.0), np.nan_to_num(cdf, nan=1.0)

    def _crosstalk_pairs(self, law: _Law, rng, m_: int) -> tuple[np.ndarray, np.ndarray]:
        """(pixel, pre-jitter bin) of each (pixel, pulse) that receives a crosstalk candidate.

        Tree (Bethe) sampling: a successful coin u -> v in pulse m brings v the firing time
        of u *excluding v*: ``T_u = min(X_u, T_w for w -> u coins, w != v)``, each X an
        independent draw of that pixel's own law, recursively (a subcritical branching
        process: 3 p < 1). Exact where the coin paths form no loop.
        Sorted by pixel; each entry is one detection (the pixel surely fires in that pulse);
        ``m_`` pulses.
        """
        k = self.n_bins
        m, src, dst = self._coin_edges(m_, rng)
        levels = []  # per tree level: (firing time of the node's source, index of its parent node)
        cur, excl, parent = src, dst, None
        while cur.size:
            t_node = np.full(cur.size, k, np.int64)
            fire = np.flatnonzero(rng.random(cur.size) < law.p_fire[cur])  # own primary
            t_node[fire] = self._sample_bins(law, cur[fire], rng)
            levels.append((t_node, parent))
            pos = bernoulli_positions(cur.size * 4, self.crosstalk, rng)  # coins w -> cur
            node = pos >> 2
            w = self._nbr[cur[node] * 4 + (pos & 3)]
            ok = np.flatnonzero((w >= 0) & (w != excl[node]))  # not back to the node's target
            parent = node[ok]
            cur, excl = w[ok], cur[parent]
        for i in range(len(levels) - 1, 0, -1):  # bottom-up: T = min(own, children)
            t_child, par = levels[i]
            np.minimum.at(levels[i - 1][0], par, t_child)
        t = levels[0][0] if levels else np.zeros(0, np.int64)
        fired = np.flatnonzero(t < k)
        m, dst, t = m[fired], dst[fired], t[fired]
        key = (dst * m_ + m) * k + t
        key.sort()
        pair = key // k
        first = np.ones(pair.size, bool)
        first[1:] = pair[1:] != pair[:-1]
        pair = pair[first]
        tmin = key[first] - pair * k
        v = pair // m_
        own = np.flatnonzero(rng.random(v.size) < law.p_fire[v])  # v's own primary, same pulse
        t_own = self._sample_bins(law, v[own], rng)
        tmin[own] = np.minimum(tmin[own], t_own)
        return v, tmin

    # ---------------------------------------------------------------- events mode
    def sample_events(self, signal_photons, background_rate_hz, rng: np.random.Generator) -> Events:
        """Draw the raw per-pulse detections of one frame (events mode, exact crosstalk).

        Parameters
        ----------
        signal_photons : (H, W, K) array
            Signal photons per pulse per bin before PDE and fill factor.
        background_rate_hz : (H, W) array
            Background photons per second before PDE and fill factor.
        rng : numpy.random.Generator
            This frame's random stream.

        Returns
        -------
        Events
            Sorted by (pulse, row, col); one entry per recorded detection.
        """
        rng = _validate_rng(rng)
        law = self._law(signal_photons, background_rate_hz)
        m_, npx, k = self.pulses, self.n_pixels, self.n_bins
        chunk = max(1, _PULSE_CHUNK_ELEMS // npx)
        parts = []
        for m0 in range(0, m_, chunk):
            pulse, pix, b = self._pulse_events(law, min(chunk, m_ - m0), rng)
            parts.append((pulse + m0, pix, b))
        pulse = np.concatenate([p[0] for p in parts]).astype(np.uint32)
        pix = np.concatenate([p[1] for p in parts])
        b = np.concatenate([p[2] for p in parts]).astype(np.uint32)
        row, col = np.divmod(pix, self.shape[1])
        return Events(pulse, row.astype(np.uint16), col.astype(np.uint16), b, self.shape, k, m_)

    def _pulse_events(self, law: _Law, c: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The recorded detections of ``c`` pulses: (pulse within them, pixel, bin), int64
        each, sorted by (pulse, pixel); crosstalk exact (to the fixed point of the coins)."""
        npx, k = self.n_pixels, self.n_bins
        fired = np.flatnonzero(rng.random((c, npx)) < law.p_fire)  # own primary, per pulse
        t = np.full(c * npx, k, np.int32)
        t[fired] = self._sample_bins(law, fired % npx, rng)
        if self.crosstalk > 0:
            pm, src, dst = self._coin_edges(c, rng)
            src = pm * npx + src
            dst = pm * npx + dst
            while True:  # T_v = min(T_v, T_u) over successful coins u -> v, to the fixed point
                ts = t[src]
                upd = ts < t[dst]
                if not upd.any():
                    break
                np.minimum.at(t, dst[upd], ts[upd])
        idx = np.flatnonzero(t < k)
        b = self._jitter(t[idx].astype(np.int64), rng)
        keep = b < k
        idx, b = idx[keep], b[keep]
        pulse, pix = np.divmod(idx, npx)
        return pulse, pix, b

    # ---------------------------------------------------------------- dispatch
    def sample(self, signal_photons, background_rate_hz, rng: np.random.Generator, *,
               states: SignalStates | None = None) -> DetectorOutput:
        """One frame in the configured ``mode``: histogram, plus the raw events in events mode.

        ``states``: the frame's pulses see different blade states (spinning propellers,
        :mod:`sim.blade_states`); each pulse is drawn from its own state's law
        (:meth:`sample_states`) and ``signal_photons`` / ``background_rate_hz`` are unused."""
        if states is not None:
            return self.sample_states(states, rng)
        if self.config.mode == "events":
            ev = self.sample_events(signal_photons, background_rate_hz, rng)
            return DetectorOutput(ev.to_histogram(), ev)
        return DetectorOutput(self.sample_histogram(signal_photons, background_rate_hz, rng), None)

    # ---------------------------------------------------------------- blade states
    def sample_states(self, states: SignalStates, rng: np.random.Generator) -> DetectorOutput:
        """One frame whose pulses see different states (spinning propellers), both modes.

        Pulse m is drawn from the first-detection law of its state ``states.pulse_state[m]``.
        Given the states, pulses are independent and, without crosstalk, so are pixels,
        so the histogram is exactly the sum over states j of per-pixel
        ``Multinomial(n_j; P^(j))`` (n_j pulses in state j): drawn state by state with
        :meth:`sample_histogram`'s sampler. Events mode draws each state's pulses with its
        law and merges them in (pulse, row, col) order (crosstalk exact within a pulse).

        Parameters
        ----------
        states : sim.blade_states.SignalStates
            (J, H, W, K) photons, (J, H, W) background rates [Hz], (M,) state per pulse.
        rng : numpy.random.Generator

        Returns
        -------
        DetectorOutput
        """
        rng = _validate_rng(rng)
        ps = np.asarray(states.pulse_state)
        sig, bg = np.asarray(states.signal_photons), np.asarray(states.background_rate_hz)
        if ps.shape != (self.pulses,) or not np.issubdtype(ps.dtype, np.integer):
            raise ValueError(f"states.pulse_state: expected ({self.pulses},) integers, got {ps.shape} {ps.dtype}")
        if sig.ndim != 4 or bg.shape != sig.shape[:3] or ps.min() < 0 or ps.max() >= sig.shape[0]:
            raise ValueError(f"states: expected (J, H, W, K) photons, (J, H, W) background and states in 0..J-1, "
                             f"got {sig.shape}, {bg.shape}, states {ps.min()}..{ps.max()}")
        n_j = np.bincount(ps, minlength=sig.shape[0])
        if self.config.mode != "events":
            hist = np.zeros((*self.shape, self.n_bins), self._hist_dtype)
            for j in np.flatnonzero(n_j):
                hist += self._histogram(self._law(sig[j], bg[j]), int(n_j[j]), rng)
            return DetectorOutput(hist, None)
        parts = []
        chunk = max(1, _PULSE_CHUNK_ELEMS // self.n_pixels)
        for j in np.flatnonzero(n_j):
            law = self._law(sig[j], bg[j])
            idx = np.flatnonzero(ps == j)  # the pulses of state j
            for m0 in range(0, idx.size, chunk):
                pulse, pix, b = self._pulse_events(law, min(chunk, idx.size - m0), rng)
                parts.append((idx[m0 + pulse], pix, b))
        pulse = np.concatenate([p[0] for p in parts])
        pix = np.concatenate([p[1] for p in parts])
        b = np.concatenate([p[2] for p in parts])
        order = np.lexsort((pix, pulse))
        pulse, pix, b = pulse[order].astype(np.uint32), pix[order], b[order].astype(np.uint32)
        row, col = np.divmod(pix, self.shape[1])
        ev = Events(pulse, row.astype(np.uint16), col.astype(np.uint16), b, self.shape, self.n_bins, self.pulses)
        return DetectorOutput(ev.to_histogram(), ev)

    def states_law(self, states: SignalStates) -> tuple[np.ndarray, np.ndarray]:
        """Per-pulse law of a frame of blade states: the mixture
        ``sum_j (n_j / M) P^(j)`` of the states' :meth:`first_detection_law` (not the law
        of the mean flux). Returns ``prob`` (H, W, K) and ``prob_none`` (H, W), float64."""
        n_j = states.pulses_per_state
        prob = np.zeros((*self.shape, self.n_bins))
        none = np.zeros(self.shape)
        for j in np.flatnonzero(n_j):
            p, p0 = self.first_detection_law(states.signal_photons[j], states.background_rate_hz[j])
            prob += n_j[j] / n_j.sum() * p
            none += n_j[j] / n_j.sum() * p0
        return prob, none
