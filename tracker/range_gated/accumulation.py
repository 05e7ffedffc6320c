"""Accumulation over frames (track-before-detect in spirit): gated counts and background
summed along the predicted motion with a decay, and the effective Poisson counts that
make the accumulated maps testable as one frame's.

``S = lambda * shift(S, v) + G``, ``B = lambda * shift(B, v) + mu0`` with ``lambda`` the
decay and ``v`` the filter's velocity [px/frame] (bilinear shift, :func:`cv2.warpAffine`).
``S - B`` has variance ``D + V`` with ``D = sum lambda^2j mu0_j`` (Poisson) and
``V = sum lambda^2j var0_j`` (the background estimate's); ``f = B / (D + V)`` makes
``f S`` an "effective" Poisson count of mean ``f B`` (:func:`effective_counts`).
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["AccumulatedMaps", "effective_counts", "box3_sums", "warp"]


def box3_sums(a: np.ndarray) -> np.ndarray:
    """3 x 3 sums over the first two axes (zero outside), any trailing axes."""
    p = np.zeros((a.shape[0] + 2, a.shape[1] + 2) + a.shape[2:], a.dtype)
    p[1:-1, 1:-1] = a
    s = p[:-2] + p[1:-1] + p[2:]
    return s[:, :-2] + s[:, 1:-1] + s[:, 2:]


def warp(a: np.ndarray, v) -> np.ndarray:
    """``a`` shifted by ``v`` = (dx, dy) px (bilinear, zero outside)."""
    if not (abs(v[0]) > 1e-9 or abs(v[1]) > 1e-9):
        return a
    M = np.array([[1.0, 0.0, float(v[0])], [0.0, 1.0, float(v[1])]])
    return cv2.warpAffine(a, M, (a.shape[1], a.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


class AccumulatedMaps:
    """Accumulated maps (H, W), float64: counts ``C = sum_j lambda^j G_j``, background
    ``B = sum_j lambda^j mu0_j``, ``D = sum_j lambda^2j mu0_j`` (the Poisson variance of
    ``C``), ``V = sum_j lambda^2j var0_j`` (the variance of ``B`` as an estimate) and the
    weight ``W1 = sum_j lambda^j``; j = 0 is the current frame.

    :meth:`effective` is computed once for the maps it is asked of (detection and
    measurement of a frame ask it of the same maps): the maps are replaced or changed in
    place only by :meth:`single` and :meth:`accumulate` (or by assigning new arrays),
    which it notices."""

    def __init__(self, shape):
        self.C = np.zeros(shape)
        self.B = np.zeros(shape)
        self.D = np.zeros(shape)
        self.V = np.zeros(shape)
        self.W1 = np.zeros(shape)
        self._effective = None  # (arrays it was computed from, result)

    @classmethod
    def single(cls, shape, G, mu0, var0, obs) -> "AccumulatedMaps":
        m = cls(shape)
        m.C[obs], m.B[obs], m.D[obs], m.V[obs], m.W1[obs] = G, mu0, mu0, var0, 1.0
        return m

    def accumulate(self, decay: float, v, G, mu0, var0, obs) -> None:
        lam = decay
        self.C = lam * warp(self.C, v)
        self.B = lam * warp(self.B, v)
        self.D = lam * lam * warp(self.D, v)
        self.V = lam * lam * warp(self.V, v)
        self.W1 = lam * warp(self.W1, v)
        self.C[obs] += G
        self.B[obs] += mu0
        self.D[obs] += mu0
        self.V[obs] += var0
        self.W1[obs] += 1.0
        self._effective = None

    def effective(self):
        """Effective Poisson counts and means at 1 x 1 and 3 x 3: (n1, m1, n3, m3)."""
        src = (self.C, self.B, self.D, self.V)
        if self._effective is None or any(a is not b for a, b in zip(self._effective[0], src)):
            self._effective = (src, effective_counts(*src))
        return self._effective[1]


def effective_counts(C, B, D, V):
    """Scale ``f = B / (D + V)`` that makes ``f C`` an "effective" Poisson count of mean
    ``f B`` (variance equal to the mean), per cell and for 3 x 3 sums over the first two
    axes: (n1, m1, n3, m3). ``f = 0`` where nothing was observed."""
    den = D + V
    f1 = np.divide(B, den, out=np.zeros_like(B), where=den > 0)
    B3, den3 = box3_sums(B), box3_sums(den)
    f3 = np.divide(B3, den3, out=np.zeros_like(B3), where=den3 > 0)
    return f1 * C, f1 * B, f3 * box3_sums(C), B3 * f3
