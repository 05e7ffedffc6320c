"""Acquisition: the search over the whole frame (or the first box) and the whole gate.

The histogram is summed in blocks of ``g`` bins (:func:`search_cubes`); windows of two
blocks at every block, with per-pixel background from the counts outside a guard band
around each window, are tested at 1 x 1 and 3 x 3 pixels (:func:`most_significant_cell`)
on the current frame and on an exponentially weighted stationary accumulation of the
search cubes (:class:`SearchAccumulation`, realigned in range when the gate moves), with
the look-elsewhere factor of all (pixel, window, scale, map) tests.
"""
from __future__ import annotations

import math

import numpy as np

from .accumulation import effective_counts
from .gating import GatedHistogram
from .poisson import best_cell
from .windows import grow_window

__all__ = ["search_cubes", "compact_windows", "SearchAccumulation", "most_significant_cell",
           "CLUTTER_RING_PX", "CLUTTER_RING_RATIO"]

CLUTTER_RING_PX = 3
CLUTTER_RING_RATIO = 0.5
"""A designated search skips range windows whose excess per pixel in a ring of
``CLUTTER_RING_PX`` around the first box is at least ``CLUTTER_RING_RATIO`` of that
inside it (:func:`compact_windows`)."""


def search_cubes(gh: GatedHistogram, g: int, guard: int):
    """Window counts and background (H, W, J) for windows of two blocks of ``g`` bins.

    The histogram is summed in blocks of ``g`` bins; a window of two blocks (~ the
    gate) starts at every block, with each pixel's background from its counts and
    profile-weighted exposure outside a ``guard``-bin band around the window.

    Returns (c_win, mu, var, centres, step): counts, expected background and its
    estimation variance per pixel and window (H, W, J), the fractional bin at each
    window's centre (J,), and the block length ``step`` = g [bins]."""
    H, W, K = gh.h.shape
    s = g
    nb = -(-K // s)
    if K % s:
        hp = np.zeros((H, W, nb * s), np.float32)
        hp[..., :K] = gh.h
    else:
        hp = gh.h
    # per block b: counts, and the profile-weighted exposure
    # sum_{k in b} r_k (M - before_k) = rho_b (M - before_b) - sum_{j in b} h_j omega_j,
    # rho_b = sum_{k in b} r_k, omega_j = sum_{k in b, k > j} r_k (0 on padded bins)
    rp = np.zeros(nb * s)
    rp[:K] = gh.profile
    rcp = np.concatenate(([0.0], np.cumsum(rp)))
    ends = np.repeat(np.arange(1, nb + 1) * s, s)
    omega = (rcp[ends] - rcp[1:]).reshape(nb, s)
    rho = rcp[np.arange(1, nb + 1) * s] - rcp[np.arange(nb) * s]
    h4 = hp.reshape(H * W, nb, s).astype(np.float32, copy=False)
    # counts per block: sums of whole counts below 2^24, exact in float32 in any order
    # (einsum's, a fraction of the cost of a reduction over a 10-long last axis)
    hb = np.einsum("pbs->pb", h4).reshape(H, W, nb)
    inner = np.einsum("pbs,bs->pb", h4, omega.astype(np.float32)).reshape(H, W, nb)
    # cumulative sums, held constant beyond the gate's ends, so that every window and
    # guard band is a difference of two slices
    wb = 2
    J = nb - wb + 1
    gbk = int(math.ceil(guard / s))

    def cum(x):
        """[0] * (gbk + 1), cumsum(x), [its last] * gbk along the last axis. The cumulative
        sum is np.cumsum's, bit for bit (one float32 addition per block, in order), taken
        one block at a time for all pixels: a sixth of np.cumsum's time on 40-long rows."""
        c = np.empty((H, W, nb + 1 + 2 * gbk), np.float32)
        c[..., :gbk + 1] = 0.0
        c[..., gbk + 1] = x[..., 0]
        for k in range(1, nb):
            np.add(c[..., gbk + k], x[..., k], out=c[..., gbk + 1 + k])
        c[..., gbk + 1 + nb:] = c[..., gbk + nb:gbk + 1 + nb]
        return c

    cc = cum(hb)
    # ab = max(rho (M - before) - inner, 0), before = cumsum(hb) - hb, in one buffer
    ab = np.subtract(cc[..., gbk + 1:gbk + 1 + nb], hb)
    np.subtract(np.float32(gh.pulses), ab, out=ab)
    np.multiply(rho.astype(np.float32), ab, out=ab)
    np.subtract(ab, inner, out=ab)
    np.maximum(ab, np.float32(0.0), out=ab)
    ca = cum(ab)
    o = gbk  # offset of block boundary 0
    c_win = cc[..., o + wb:o + wb + J] - cc[..., o:o + J]
    a_win = np.maximum(ca[..., o + wb:o + wb + J] - ca[..., o:o + J], c_win)
    gw = 2 * gbk + wb
    c_out = np.maximum(cc[..., -1:] - (cc[..., gw:gw + J] - cc[..., :J]), np.float32(0.0))
    a_out = np.maximum(ca[..., -1:] - (ca[..., gw:gw + J] - ca[..., :J]), np.float32(0.0))
    mu = (c_out + np.float32(1.0)) / (a_out + np.float32(1.0)) * a_win
    var = mu * mu / (c_out + np.float32(1.0))
    j = np.arange(J)
    centres = j * s + wb * s / 2.0 - 0.5  # fractional bin at the window's centre
    return c_win, mu, var, centres, s


def compact_windows(c_win, mu, sel) -> np.ndarray:
    """(H, W, J) cells of a designated search (``sel``, the first box's pixels) whose
    range window holds a compact return: a window whose mean excess per pixel in a
    ring of ``CLUTTER_RING_PX`` around the box is at least ``CLUTTER_RING_RATIO`` of
    that inside it is an extended surface around the target (a wall, a tree line)
    and is not searched; the target in front of it returns at its own range."""
    shape = sel.shape
    rows, cols = np.nonzero(sel)
    box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    ring = np.zeros(shape, bool)
    ring[grow_window(box, CLUTTER_RING_PX, shape)] = True
    ring &= ~sel
    ok = np.ones(c_win.shape[-1], bool)
    if ring.any():
        e = c_win - mu
        e_in, e_ring = e[sel].mean(axis=0), e[ring].mean(axis=0)
        ok = ~((e_in > 0) & (e_ring >= CLUTTER_RING_RATIO * e_in))
    return sel[..., None] & ok[None, None, :]


class SearchAccumulation:
    """Exponentially weighted (``decay``) accumulation of the search cubes over frames.

    Attributes
    ----------
    cubes : list of 4 (H, W, J) arrays
        ``C, B, D, V`` as in :class:`~tracker.range_gated.accumulation.AccumulatedMaps`:
        counts, background, ``sum lambda^2j mu0_j`` and ``sum lambda^2j var0_j`` per pixel
        and range window.
    gate_start_m : float
        Range of bin 0 the cubes are aligned to [m].
    frames : int
        Frames accumulated.
    """

    def __init__(self, c_win, mu, var, gate_start_m: float):
        self.cubes = [c_win, mu, mu.copy(), var]
        self.gate_start_m = gate_start_m
        self.frames = 1

    @classmethod
    def update(cls, acc: "SearchAccumulation | None", c_win, mu, var, gh: GatedHistogram, step: int,
               decay: float) -> "SearchAccumulation":
        """``acc`` with this frame's cubes added (a new accumulation when ``acc`` is None or
        of another shape); the cubes are first realigned in range by whole windows of
        ``step`` bins when the gate moved."""
        if acc is None or acc.cubes[0].shape != c_win.shape:
            return cls(c_win, mu, var, gh.gate_start_m)
        g0 = acc.gate_start_m
        shift = int(round((gh.gate_start_m - g0) / (gh.bin_width_m * step)))
        if shift:  # the gate moved: realign the cubes in range
            for a in acc.cubes:
                a[:] = np.roll(a, -shift, axis=-1)
                if shift > 0:
                    a[..., -shift:] = 0.0
                else:
                    a[..., :-shift] = 0.0
            g0 += shift * gh.bin_width_m * step
        lam = decay
        C, B, D, V = acc.cubes
        acc.cubes = [lam * C + c_win, lam * B + mu, lam * lam * D + mu, lam * lam * V + var]
        acc.gate_start_m = g0
        acc.frames += 1
        return acc

    def weight(self, decay: float) -> float:
        """``sum_j lambda^j`` over the accumulated frames."""
        return (1.0 - decay ** self.frames) / (1.0 - decay)


def most_significant_cell(cubes, cell_mask, trials: float):
    """The most significant 1 x 1 or 3 x 3 cell over the search ``cubes`` (a list of
    (C, B, D, V)): (corrected p, row, col, window, cube index), or None. ``cell_mask``
    (H, W, J) bool restricts the cells; ``trials`` is the look-elsewhere factor."""
    best = None
    for ci, cube in enumerate(cubes):
        n1, m1, n3, m3 = effective_counts(*cube)
        for n, m in ((n1, m1), (n3, m3)):
            cell = best_cell(n, m, cell_mask)
            if cell is None:
                continue
            r, c, jj = np.unravel_index(cell[0], n.shape)
            p = cell[1] * trials
            if best is None or p < best[0]:
                best = (p, int(r), int(c), int(jj), ci)
    return best
