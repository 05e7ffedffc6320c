"""Target region extraction: the one threshold + connected-component step every method shares.

Method (documented choice; the paper leaves it open, docs/trackers.md#target-region)
-------------------------------------------------------
1. **Background** (:func:`background`): level ``b`` and noise ``sigma`` of the image by
   iterated sigma clipping (mean and standard deviation of the pixels at or below
   ``b + clip * sigma``), started from the median and the MAD, so that a target covering
   up to about half of the frame is ignored.
   Gm-APD intensity is a count of detections, so for integer-valued images the noise is
   floored at the Poisson value ``sqrt(b)`` and the clip level is raised by one count
   (otherwise a background of 0.05 counts/pixel, all 0s and 1s, would clip its own 1s away).
2. **Threshold**: pixels with ``I > b + k * sigma`` (``k = 3`` by default). A fixed
   multiple of a robust noise estimate, not Otsu: Otsu always splits an image in two,
   also one that holds only noise, and its level depends on the target's size.
3. **Components**: 8-connected components of the thresholded pixels.
4. **Significance**: a component is kept when it holds a pixel whose intensity, or whose
   3 x 3 sum, background alone exceeds with probability below ``alpha / (2 N)``, N the
   number of pixels searched (two scales, N positions each: the look-elsewhere
   correction, so ``alpha`` (1e-3) is the false-alarm probability per search). The tail
   is Poisson with mean ``b`` (or ``9 b``) for count images (or Gaussian with the
   measured ``sigma`` when that is larger: over-dispersed background), Gaussian
   ``N(b, sigma^2)`` (``N(9 b, 9 sigma^2)``) otherwise. Testing fixed windows keeps the
   test valid for background (a sum over pixels the threshold selected would be biased;
   the Bonferroni factor is conservative for the overlapping 3 x 3 windows); the 1 x 1
   scale finds a single bright pixel, the 3 x 3 scale a faint extended target. This is
   what makes an empty or all-noise frame report "no target" (no false alarm in 120
   seeded noise frames of 0.01..20 counts/pixel, tests/tracker/test_region.py).
5. **Choice**: the "largest" component is the one with the largest excess signal
   ``S - n b``; for a uniformly bright target that is the largest area, and a bright
   compact target beats a wide faint patch.

In a noise-free image (``b = sigma = 0``) every positive pixel is above threshold and
every component is significant.

A tracker searching its window passes ``within``: only components touching the window
count and N is the window's size. The components are then labelled on the window plus
a margin of its own size, and again on the whole frame when the strongest one reaches
the margin's edge, so a region is never cut by the search window.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import gammainc, ndtr, ndtri

__all__ = ["Background", "Region", "background", "find_regions", "target_region"]


@dataclass(frozen=True)
class Background:
    """Background of an image: ``level`` b and ``noise`` sigma (same units as the image).

    ``counts`` tells whether the image was treated as integer counts (Poisson floor).
    """

    level: float
    noise: float
    counts: bool

    def threshold(self, k: float) -> float:
        """Detection threshold ``b + k * sigma``."""
        return self.level + k * self.noise


@dataclass(frozen=True)
class Region:
    """One connected target region, in the coordinates of the array it was found in.

    Attributes
    ----------
    mask : (H, W) bool
        Pixels of the region.
    bbox : (x0, y0, x1, y1) int
        Bounding box, inclusive pixel indices.
    n_pixels : int
    signal : float
        Summed intensity over the region.
    excess : float
        ``signal - n_pixels * background.level``.
    peak : float
        Largest intensity in the region.
    peak3 : float
        Largest 3 x 3 sum centred on a region pixel.
    trials : float
        Look-elsewhere factor of the search that found it (pixels searched, N).
    background : Background
    """

    mask: np.ndarray
    bbox: tuple[int, int, int, int]
    n_pixels: int
    signal: float
    excess: float
    peak: float
    peak3: float
    trials: float
    background: Background

    @property
    def slices(self) -> tuple[slice, slice]:
        """``(rows, cols)`` slices of the bounding box."""
        x0, y0, x1, y1 = self.bbox
        return slice(y0, y1 + 1), slice(x0, x1 + 1)

    @property
    def pvalue(self) -> float:
        """Look-elsewhere-corrected chance (``2 N`` times the smaller tail) that background
        alone reaches the region's peak pixel or peak 3 x 3 sum; below ``alpha``."""
        b, sig, cnt = self.background.level, self.background.noise, self.background.counts
        p = min(_tail_p(np.array([self.peak]), b, sig, cnt)[0],
                _tail_p(np.array([self.peak3]), 9 * b, 3 * sig, cnt)[0])
        return float(min(2.0 * self.trials * p, 1.0))


_MAX_COUNT_BINS = 1 << 16  # count images up to this value are clipped on their histogram


def background(intensity: np.ndarray, *, clip: float = 3.0, iterations: int = 5,
               counts: bool | None = None) -> Background:
    """Robust background level and noise of an image by iterated sigma clipping.

    Parameters
    ----------
    intensity : (H, W) array
    clip : float
        Clip level in units of the noise (3).
    iterations : int
        Maximum clipping passes (5); stops early when nothing changes.
    counts : bool, optional
        Treat the image as integer counts (Poisson floor ``sqrt(b)`` on the noise, clip
        level raised by one count). Default: detect (non-negative integer values).

    Count images are clipped on their histogram (``np.bincount``), which gives the same
    result as clipping the pixels, at a fraction of the cost.
    """
    img = np.asarray(intensity)
    if img.size == 0:
        raise ValueError("background: empty image")
    lo, hi = img.min(), img.max()
    small = lo >= 0 and hi < _MAX_COUNT_BINS
    if small:
        iv = img.astype(np.int32)
        integral = bool((iv == img).all()) if img.dtype.kind == "f" else True
    else:
        integral = bool(lo >= 0 and np.array_equal(np.floor(img), img))
    if counts is None:
        counts = integral
    if counts and integral and small:
        b, s = _clip_histogram(np.bincount(iv.ravel()).astype(np.float64), clip, iterations)
    else:
        b, s = _clip_values(np.asarray(img, dtype=np.float64).ravel(), clip, iterations, counts)
    noise = max(s, np.sqrt(max(b, 0.0))) if counts else s
    return Background(float(b), float(noise), bool(counts))


def _clip_values(v: np.ndarray, clip: float, iterations: int, counts: bool) -> tuple[float, float]:
    quantum = 1.0 if counts else 0.0
    # start from the median and MAD (of every 4th pixel: enough for a start, and cheap),
    # which ignore a target covering up to half the frame
    sub = v[::4] if v.size >= 64 else v
    b = float(np.median(sub))
    s = 1.4826 * float(np.median(np.abs(sub - b)))
    for _ in range(iterations):
        sig = max(s, np.sqrt(max(b, 0.0))) if counts else s
        sel = v[v <= b + clip * sig + quantum]
        if sel.size == 0:
            break
        nb, ns = float(sel.mean()), float(sel.std())
        if nb == b and ns == s:
            break
        b, s = nb, ns
    return b, s


def _clip_histogram(h: np.ndarray, clip: float, iterations: int) -> tuple[float, float]:
    """:func:`_clip_values` for counts, on the histogram ``h[k]`` = pixels with value k."""
    k = np.arange(h.size, dtype=np.float64)
    c0 = np.cumsum(h)
    half = c0[-1] / 2.0
    b = float(np.searchsorted(c0, half))  # median
    dev = np.bincount(np.abs(np.arange(h.size) - int(b)), weights=h)
    s = 1.4826 * float(np.searchsorted(np.cumsum(dev), half))  # MAD
    n_, s1, s2 = c0, np.cumsum(h * k), np.cumsum(h * k * k)
    if h.size <= 4096:  # Python floats: faster scalar arithmetic in the loop below
        n_, s1, s2 = n_.tolist(), s1.tolist(), s2.tolist()
    last = h.size - 1
    for _ in range(iterations):
        i = min(math.floor(b + clip * max(s, math.sqrt(max(b, 0.0))) + 1.0), last)
        n = n_[i] if i >= 0 else 0.0
        if not n > 0:
            break
        nb = float(s1[i] / n)
        ns = math.sqrt(max(float(s2[i] / n) - nb * nb, 0.0))
        if nb == b and ns == s:
            break
        b, s = nb, ns
    return b, s


def _tail_level(mean: float, sigma: float, counts: bool, a: float) -> float:
    """Smallest level that background of ``mean`` (std ``sigma``) reaches with probability <= a."""
    z = float(ndtri(1.0 - a))
    level = mean + z * sigma
    if counts and mean > 0:
        # Poisson: P(X >= c) = P(c, mean) (regularised lower incomplete gamma), c integer.
        # Its quantile lies above the Gaussian one by less than z^2/6 + 1 (Cornish-Fisher):
        # search a few dozen integers from just below the Gaussian level.
        k0 = max(math.floor(mean + z * math.sqrt(mean)) - 3, 1)
        ks = np.arange(k0, k0 + int(z * z / 3) + 24, dtype=np.float64)
        tail = gammainc(ks, mean)
        c = ks[np.argmax(tail <= a)] if tail[-1] <= a else ks[-1]
        level = max(level, float(c) - 0.5)  # counts >= c
    return level


def _tail_p(values: np.ndarray, mean: float, sigma: float, counts: bool) -> np.ndarray:
    """P(background >= values): the larger of the Gaussian and (for counts) Poisson tails."""
    p = ndtr(-(values - mean) / sigma) if sigma > 0 else (values <= mean).astype(np.float64)
    if counts and mean > 0:
        p = np.maximum(p, gammainc(np.maximum(np.ceil(values - 1e-9), 1.0), mean))
    return p


def find_regions(intensity: np.ndarray, *, k: float = 3.0, alpha: float = 1e-3,
                 bg: Background | None = None, n_trials: int | None = None,
                 within: tuple[slice, slice] | None = None,
                 max_regions: int | None = None) -> list[Region]:
    """Significant target regions of an image, strongest first (see the module docstring).

    Parameters
    ----------
    intensity : (H, W) array
    k : float
        Threshold ``b + k * sigma`` (3).
    alpha : float
        False-alarm probability per search (1e-3).
    bg : Background, optional
        Background to use (e.g. of the whole frame when searching a window of it);
        default :func:`background` of ``intensity``.
    n_trials : int, optional
        Look-elsewhere factor; default the number of pixels searched (of ``intensity``,
        or of ``within``).
    within : (rows, cols) slices, optional
        Search only components with a pixel in this window (a tracker's search window);
        the components keep their full extent, also outside the window.
    max_regions : int, optional
        Return at most this many.

    Returns
    -------
    list of Region, sorted by decreasing excess signal; empty when nothing is significant.
    """
    img = np.asarray(intensity, dtype=np.float32)
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"find_regions: need a non-empty 2-D image, got shape {img.shape}")
    if bg is None:
        bg = background(img)
    t = bg.threshold(k)
    if within is None:
        trials = img.size if n_trials is None else n_trials
        return _regions(img, img > t, None, bg, alpha / (2.0 * trials), trials, max_regions)
    rows, cols = within
    r0, r1, _ = rows.indices(img.shape[0])
    c0, c1, _ = cols.indices(img.shape[1])
    if r0 >= r1 or c0 >= c1:
        return []
    trials = (r1 - r0) * (c1 - c0) if n_trials is None else n_trials
    a = alpha / (2.0 * trials)
    # components touching the window, found on the window plus a margin of its own size;
    # if the strongest reaches the margin's edge (inside the image), redo on the whole frame
    H, W = img.shape
    R0, R1 = max(2 * r0 - r1, 0), min(2 * r1 - r0, H)
    C0, C1 = max(2 * c0 - c1, 0), min(2 * c1 - c0, W)
    sub = img[R0:R1, C0:C1]
    inner = (slice(r0 - R0, r1 - R0), slice(c0 - C0, c1 - C0))
    above = sub > t
    if not above[inner].any():
        return []
    regs = _regions(sub, above, inner, bg, a, trials, max_regions)
    cut = [(R0 > 0 and r.bbox[1] == 0) or (C0 > 0 and r.bbox[0] == 0)
           or (R1 < H and r.bbox[3] == R1 - R0 - 1) or (C1 < W and r.bbox[2] == C1 - C0 - 1)
           for r in regs]
    if any(cut):
        return _regions(img, img > t, (slice(r0, r1), slice(c0, c1)), bg, a, trials, max_regions)
    out = []
    for r in regs:
        mask = np.zeros(img.shape, bool)
        mask[R0:R1, C0:C1] = r.mask
        x0, y0, x1, y1 = r.bbox
        out.append(Region(mask, (x0 + C0, y0 + R0, x1 + C0, y1 + R0), r.n_pixels, r.signal,
                          r.excess, r.peak, r.peak3, r.trials, r.background))
    return out


def _regions(img: np.ndarray, above: np.ndarray, within, bg: Background, a: float, trials: float,
             max_regions: int | None) -> list[Region]:
    """Significant components of ``above`` (touching ``within`` when given), strongest first."""
    if not above.any():
        return []
    n, labels = cv2.connectedComponents(above.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    b, sig, cnt = bg.level, bg.noise, bg.counts
    sum3 = cv2.boxFilter(img, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    hit = above & ((img >= _tail_level(b, sig, cnt, a)) | (sum3 >= _tail_level(9 * b, 3 * sig, cnt, a)))
    ok = np.zeros(n, bool)
    ok[labels[hit]] = True
    ok[0] = False
    if within is not None:
        near = np.zeros(n, bool)
        near[labels[within].ravel()] = True
        ok &= near
    keep = np.flatnonzero(ok)
    if keep.size == 0:
        return []
    if keep.size > 1:  # order by excess signal
        flat = labels.ravel()
        sums = np.bincount(flat, weights=img.ravel(), minlength=n)[keep]
        npix = np.bincount(flat, minlength=n)[keep]
        keep = keep[np.argsort(-(sums - npix * b), kind="stable")]
    if max_regions is not None:
        keep = keep[:max_regions]
    out = []
    for lab in keep:
        mask = labels == lab
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        vals = img[mask]
        signal = float(vals.sum(dtype=np.float64))
        npx = int(vals.size)
        out.append(Region(mask=mask, bbox=(int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])),
                          n_pixels=npx, signal=signal, excess=signal - npx * b,
                          peak=float(vals.max()), peak3=float(sum3[mask].max()), trials=float(trials),
                          background=bg))
    return out


def target_region(intensity: np.ndarray, **kw) -> Region | None:
    """The strongest significant region of an image, or None (keywords: :func:`find_regions`)."""
    r = find_regions(intensity, max_regions=1, **kw)
    return r[0] if r else None
