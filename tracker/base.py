"""The common tracker interface: frames in, :class:`TrackState` out, and the registry.

A tracker is a class with ``init(frame, box=None) -> TrackState`` and
``update(frame) -> TrackState`` (got-10k style). It registers itself in the module that
defines it with ``@register("name")``; :func:`create` builds one by name with keyword
parameters, :func:`names` lists them.

Frames
------
A frame is a :class:`SensorFrame`: the intensity and range images, the pixel field of
view, the pulses per frame, and the TDC histogram with its gate start and bin width
(:class:`sim.frame.Frame` satisfies it; a hand-built :class:`FrameView` does too). A
tracker turns what it is given into a :class:`FrameView` with :func:`as_frame` (a plain
intensity array is accepted too: no histogram, no range, and without an explicit
``ifov_deg`` no size) and reads nothing else; in
particular never ``frame.truth``. Every sensor quantity a tracker uses comes from the
frame: no tracker holds a sensor constant.

Predicted range (optional)
--------------------------
A tracker that estimates the target's range may define ``predicted_range_m() -> float |
None``: its prediction [m] of the target's range in the *next* frame, asked after each
``init``/``update``; None when it has no range (not locked, lost, or never measured).
The closed loop's range-gate servo (``detector.gate_mode = "tracker"``,
:mod:`sim.range_gate`) centres the next gate on it; a tracker without the method leaves
the gate at the acquisition gate.

Boxes
-----
``box`` (for trackers that need a first box) is either

* corners, array-like (4, 2): the four corners (x, y) of a possibly rotated rectangle,
  in order around it (either winding); or
* ``(x, y, w, h)``, array-like (4,): an axis-aligned rectangle whose top-left corner is
  (x, y) and whose sides are w, h [px], in the same continuous coordinates as the
  corners. Pixel centres are at integers (docs/architecture.md#image-coordinates), so a box that exactly covers
  pixel columns i0..i1 has ``x = i0 - 0.5`` and ``w = i1 - i0 + 1``; its centre is
  ``(x + w / 2, y + h / 2)``.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

__all__ = [
    "TrackState", "SensorFrame", "CONTRACT_ATTRIBUTES", "FrameView", "as_frame", "Tracker", "register",
    "create", "names", "SEES", "box_corners", "box_geometry", "box_pixels", "inside_image", "check_param",
]


@dataclass
class TrackState:
    """What a tracker reports for one frame.

    Attributes
    ----------
    center_px : (2,) float64 or None
        Target centre (x, y) [px]; None when the tracker reports no target.
    corners_px : (4, 2) float64 or None
        Corners (x, y) of the tracker's (possibly rotated) box [px], in order around it.
    size_m : (2,) float64 or None
        Estimated (W, H) of the target [m] (paper Eq. 28); None when not estimated.
    lost : bool
        True when the tracker reports no target in this frame. By convention a lost
        state has ``center_px``, ``corners_px`` and ``size_m`` all None.
    score : float
        Tracker-specific confidence in [0, 1] (documented per tracker); 0 when lost.
    """

    center_px: np.ndarray | None
    corners_px: np.ndarray | None
    size_m: np.ndarray | None
    lost: bool
    score: float

    @classmethod
    def lost_state(cls) -> "TrackState":
        """The state of a tracker that reports no target."""
        return cls(None, None, None, True, 0.0)


class SensorFrame(Protocol):
    """The contract: what a frame gives a tracker. :class:`sim.frame.Frame` satisfies it;
    so does :class:`FrameView`, which trackers build from it with :func:`as_frame`.

    Attributes
    ----------
    intensity : (H, W) array
        Detections per pixel in the frame (0..M).
    range_m : (H, W) array or None
        Range [m], NaN where no return; None when the frame has no range image.
    ifov_deg : float
        Field of view of one pixel [deg] (the sensor's field over its pixels).
    pulses : int or None
        M, pulses accumulated in the frame; None when unknown.
    histogram : (H, W, K) array or None
        TDC histogram of the frame (first detections per bin, summed over the M pulses);
        None when the frame has none. A store frame reads it from the store when accessed.
    gate_start_m : float or None
        Range at the start of the range gate (of bin 0) [m]; None without a histogram.
    bin_width_m : float or None
        Range width of one TDC bin [m]; None without a histogram.
    """

    intensity: np.ndarray
    range_m: np.ndarray | None
    ifov_deg: float
    pulses: int | None
    histogram: np.ndarray | None
    gate_start_m: float | None
    bin_width_m: float | None


_MISSING = object()

CONTRACT_ATTRIBUTES = ("intensity", "range_m", "ifov_deg", "pulses", "histogram", "gate_start_m",
                       "bin_width_m")
"""The attributes of :class:`SensorFrame`, in order."""


class FrameView:
    """The frame a tracker reads: a :class:`SensorFrame` with a clean intensity image.

    Parameters and attributes as :class:`SensorFrame`, and

    intensity : (H, W) float32
        Non-finite values replaced by 0 (by :func:`as_frame`).
    range_m : (H, W) float32 or None
    ifov_deg : float or None
        None only for a plain intensity array given without it (:func:`as_frame`): the
        geometry is unknown and no size is estimated.
    histogram : (H, W, K) array, a callable returning one, or None
        A callable is called on the first read of ``histogram`` and its result kept: the
        histogram of a store frame is one (64, 64, 400) chunk, read only by the trackers
        that use it.
    """

    def __init__(self, intensity: np.ndarray, range_m: np.ndarray | None, ifov_deg: float | None,
                 pulses: int | None = None, *, histogram=None, gate_start_m: float | None = None,
                 bin_width_m: float | None = None):
        self.intensity = intensity
        self.range_m = range_m
        self.ifov_deg = ifov_deg
        self.pulses = pulses
        self._histogram = histogram
        self.gate_start_m = gate_start_m
        self.bin_width_m = bin_width_m

    @property
    def histogram(self) -> np.ndarray | None:
        if callable(self._histogram):
            self._histogram = self._histogram()
        return self._histogram

    @histogram.setter
    def histogram(self, value) -> None:
        self._histogram = value

    def __repr__(self) -> str:
        h = self._histogram
        hist = "lazy" if callable(h) else (None if h is None else np.shape(h))
        return (f"FrameView(intensity={self.intensity.shape}, range_m={self.range_m is not None}, "
                f"ifov_deg={self.ifov_deg!r}, pulses={self.pulses!r}, histogram={hist}, "
                f"gate_start_m={self.gate_start_m!r}, bin_width_m={self.bin_width_m!r})")


def _missing_attributes(frame) -> list[str]:
    """The :data:`CONTRACT_ATTRIBUTES` that ``frame`` lacks, as :func:`inspect.getattr_static`
    sees them (no property or ``__getattr__`` is run). An attribute in the instance's
    ``__dict__`` or in a class ``__dict__`` of its MRO is present (which is where
    ``getattr_static`` finds it); only the others are asked of ``getattr_static`` (slots,
    metaclasses): the same answer, at a fraction of the cost per frame."""
    own = getattr(frame, "__dict__", None)
    if not isinstance(own, dict):
        own = {}
    mro = type(frame).__mro__
    return [a for a in CONTRACT_ATTRIBUTES
            if a not in own and not any(a in vars(k) for k in mro)
            and inspect.getattr_static(frame, a, _MISSING) is _MISSING]


def as_frame(frame, range_m=None, ifov_deg: float | None = None, pulses: int | None = None) -> FrameView:
    """A :class:`FrameView` from a :class:`SensorFrame` or from a plain intensity array.

    Parameters
    ----------
    frame : SensorFrame or array-like (H, W)
        The frame (every attribute of :class:`SensorFrame` present; its histogram is not
        read here), or its intensity image alone: no histogram, and the pixel field of
        view unknown unless ``ifov_deg`` is given (then no tracker reports a size).
    range_m : array-like (H, W), optional
        Range image [m] (NaN where no return); overrides ``frame.range_m``.
    ifov_deg : float, optional
        Pixel field of view [deg]; overrides ``frame.ifov_deg``.
    pulses : int, optional
        Pulses per frame; overrides ``frame.pulses``.

    Raises
    ------
    TypeError
        If ``frame`` is an object without every attribute of :class:`SensorFrame`.
    ValueError
        If the intensity is not 2-D or is empty, the range image's shape differs, or the
        pixel field of view is given and is not a positive number.
    """
    histogram = gate_start_m = bin_width_m = None
    if isinstance(frame, (np.ndarray, list, tuple)):
        intensity = frame
    else:
        missing = _missing_attributes(frame)
        if missing:
            raise TypeError(f"frame: {type(frame).__name__} lacks {', '.join(missing)} "
                            f"(a tracker frame has {', '.join(CONTRACT_ATTRIBUTES)}; tracker.base.SensorFrame)")
        intensity = frame.intensity
        range_m = frame.range_m if range_m is None else range_m
        ifov_deg = frame.ifov_deg if ifov_deg is None else ifov_deg
        pulses = frame.pulses if pulses is None else pulses
        gate_start_m, bin_width_m = frame.gate_start_m, frame.bin_width_m
        histogram = frame._histogram if isinstance(frame, FrameView) else (lambda: frame.histogram)
    intensity = np.asarray(intensity, dtype=np.float32)
    if intensity.ndim != 2 or intensity.size == 0:
        raise ValueError(f"frame intensity must be a non-empty 2-D array, got shape {intensity.shape}")
    if not np.isfinite(intensity).all():
        intensity = np.nan_to_num(intensity, nan=0.0, posinf=0.0, neginf=0.0)
    if range_m is not None:
        range_m = np.asarray(range_m, dtype=np.float32)
        if range_m.shape != intensity.shape:
            raise ValueError(
                f"range_m shape {range_m.shape} differs from intensity shape {intensity.shape}")
    ifov = None
    if ifov_deg is not None:
        try:
            ifov = float(ifov_deg)
        except (TypeError, ValueError):
            ifov = float("nan")
        if not (np.isfinite(ifov) and ifov > 0):
            raise ValueError(f"ifov_deg must be a positive number, got {ifov_deg!r}")
    intensity = np.ascontiguousarray(intensity)
    if (isinstance(frame, FrameView) and intensity is frame.intensity and range_m is frame.range_m
            and ifov == frame.ifov_deg and pulses == frame.pulses):
        return frame  # already clean: no new object
    return FrameView(intensity, range_m, ifov, pulses, histogram=histogram, gate_start_m=gate_start_m,
                     bin_width_m=bin_width_m)


def box_corners(box) -> np.ndarray:
    """Corners (4, 2) float64 of a box given as corners (4, 2) or ``(x, y, w, h)``.

    ``(x, y, w, h)`` gives ``(x, y), (x + w, y), (x + w, y + h), (x, y + h)``.

    Raises
    ------
    ValueError
        If ``box`` is neither shape, is not finite, or has a non-positive side.
    """
    b = np.asarray(box, dtype=np.float64)
    if b.shape == (4,):
        x, y, w, h = b
        if not (np.isfinite(b).all() and w > 0 and h > 0):
            raise ValueError(f"box (x, y, w, h) needs finite values and w, h > 0, got {b.tolist()}")
        return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    if b.shape == (4, 2):
        if not np.isfinite(b).all():
            raise ValueError(f"box corners must be finite, got {b.tolist()}")
        return b.copy()
    raise ValueError(f"box must be corners of shape (4, 2) or (x, y, w, h), got shape {b.shape}")


def box_geometry(box) -> tuple[np.ndarray, float, float, float]:
    """Centre (x, y), side lengths w, h [px] and angle [rad] of a box (see :func:`box_corners`).

    ``w`` is the length of the side from corner 0 to corner 1, ``h`` of the side from
    corner 1 to corner 2, and the angle is that of the first side, ``atan2(dy, dx)``.
    The centre is the mean of the corners.
    """
    c = box_corners(box)
    d01 = c[1] - c[0]
    d12 = c[2] - c[1]
    w = float(np.hypot(*d01))
    h = float(np.hypot(*d12))
    if w <= 0 or h <= 0:
        raise ValueError(f"box has a side of zero length: {c.tolist()}")
    return c.mean(axis=0), w, h, float(np.arctan2(d01[1], d01[0]))


def check_param(name: str, value, *, integer: bool = False, minimum: float = 0.0, strict: bool = True):
    """``value`` as float (or int), or ValueError naming ``name`` and what was received."""
    try:
        ok = bool(np.isfinite(value))
    except TypeError:
        ok = False
    ok = ok and (value > minimum if strict else value >= minimum)
    if integer:
        ok = ok and float(value) == int(value)
    if not ok:
        rel = ">" if strict else ">="
        raise ValueError(f"{name} must be {'an integer' if integer else 'a number'} {rel} {minimum}, "
                         f"got {value!r}")
    return int(value) if integer else float(value)


def inside_image(p, shape) -> bool:
    """Whether point (x, y) lies on the image (pixel edges included)."""
    H, W = shape
    return bool(-0.5 <= p[0] <= W - 0.5 and -0.5 <= p[1] <= H - 0.5)


def box_pixels(box, shape) -> tuple[slice, slice] | None:
    """(rows, cols) slices of the pixels a box covers, or None when it misses the image."""
    c = box_corners(box)
    lo, hi = c.min(axis=0), c.max(axis=0)
    H, W = shape
    x0, y0 = max(int(np.floor(lo[0] + 0.5)), 0), max(int(np.floor(lo[1] + 0.5)), 0)
    x1, y1 = min(int(np.ceil(hi[0] - 0.5)), W - 1), min(int(np.ceil(hi[1] - 0.5)), H - 1)
    if x0 > x1 or y0 > y1:
        return None
    return slice(y0, y1 + 1), slice(x0, x1 + 1)


class Tracker:
    """Base class: subclasses implement :meth:`init` and :meth:`update`.

    Class attributes: ``name`` (registry name, set by :func:`register`),
    ``needs_box`` (True when :meth:`init` requires a first box) and ``sees``, what the
    tracker reads of a frame, from :data:`SEES`. The harness reads a store frame's
    histogram before timing a tracker that sees it.

    Optional method ``prepare(frame) -> input``: the tracker's conversion of a frame
    (e.g. to an 8-bit image). The harness calls it outside the timed section, reports its
    time with the frame's I/O, and passes its result to :meth:`init` / :meth:`update`.

    Optional method ``predicted_range_m()`` (module docstring, "Predicted range"): the
    range-gate servo's input; the base class has none.
    """

    name: str = ""
    needs_box: bool = False
    sees: tuple[str, ...] = ("intensity",)

    def init(self, frame, box=None) -> TrackState:  # pragma: no cover - interface
        raise NotImplementedError

    def update(self, frame) -> TrackState:  # pragma: no cover - interface
        raise NotImplementedError


SEES = {"intensity": "intensity", "intensity-8bit": "8-bit intensity", "range": "range",
        "histogram": "histogram"}
"""What a tracker may read of a frame (``Tracker.sees``) and its label: the intensity
(detections per pixel), its 8-bit image (:mod:`tracker.grey8`), the range image, the TDC
histogram."""

_REGISTRY: dict[str, type[Tracker]] = {}


def register(name: str) -> Callable[[type[Tracker]], type[Tracker]]:
    """Class decorator: register a :class:`Tracker` subclass under ``name``."""

    def deco(cls: type[Tracker]) -> type[Tracker]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"tracker name {name!r} is already registered by {_REGISTRY[name]!r}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def names() -> list[str]:
    """Names of the registered trackers, sorted."""
    return sorted(_REGISTRY)


def create(name: str, **params) -> Tracker:
    """A new tracker ``name`` built with keyword ``params`` (see each tracker's docstring).

    Raises
    ------
    ValueError
        If ``name`` is not registered, or a parameter is unknown or out of range.
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown tracker {name!r}; available: {', '.join(names())}")
    cls = _REGISTRY[name]
    try:
        return cls(**params)
    except TypeError as e:  # unknown keyword: say which tracker and what it accepts
        raise ValueError(f"tracker {name!r}: {e}") from None
