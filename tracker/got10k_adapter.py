"""Outside trackers with the GOT-10k toolkit's interface, run unmodified on our sequences.

A GOT-10k tracker (``got10k.trackers.Tracker``) is any object with ``init(image, box)``
and ``update(image) -> box``. ``gmapd bench --tracker-module pkg.module:Class`` (or
``tracker_module = [...]`` in a suite file) builds ``Class()`` for each sequence and
feeds it what the toolkit's own loop (``Tracker.track``, used by ``ExperimentGOT10k``)
would:

* ``image``: a ``PIL.Image.Image`` in mode ``"RGB"``, the 8-bit grey frame of
  :mod:`tracker.grey8` (``rint(255 * detections / pulses)``) in all three channels, as
  ``Image.open(<grey PNG>).convert("RGB")`` gives for the frames
  :func:`benchmarks.importer.export_dataset` writes;
* ``box``: the first box as a (4,) float64 ``numpy`` array ``[x, y, w, h]`` in the
  toolkit's convention: axis-aligned, top-left corner ``(x, y)``, 0-based with pixel
  ``j`` spanning ``[j, j + 1]`` (``got10k.utils.metrics.rect_iou`` intersects
  ``[x, x + w]``). In this project's coordinates (pixel centres at integers,
  docs/architecture.md#image-coordinates) that is ``x = left edge + 0.5`` (:data:`benchmarks.boxes.OFFSET_PX`); a rotated
  truth box is replaced by its axis-aligned bounding rectangle, which is what the export
  writes in ``groundtruth.txt``.

What it returns is read back in the same convention: any array-like of 4 finite numbers
``x, y, w, h`` with ``w, h >= 0``. Its centre is the box centre; ``w`` or ``h`` 0 gives a
centre without a box, ``0, 0, 0, 0`` no target (as :mod:`benchmarks.importer` reads
result files). Anything else (NaN, wrong shape, negative side) raises ``ValueError``,
which the harness records as a crash of that tracker on that sequence.

The conversion to a PIL image is :meth:`GOT10kAdapter.prepare`, which the harness times
apart from ``init`` / ``update`` (the toolkit, too, times only ``init`` / ``update``).
"""
from __future__ import annotations

import hashlib
import importlib
import inspect
import os
import sys

import numpy as np

from .base import TrackState, Tracker, box_corners
from .grey8 import Grey8

__all__ = ["GOT10K_OFFSET_PX", "GOT10kAdapter", "load_tracker_class", "box_to_got10k", "got10k_to_state"]

GOT10K_OFFSET_PX = 0.5
"""GOT-10k ``x`` = this project's left edge + 0.5 (same as ``benchmarks.boxes.OFFSET_PX["got10k"]``)."""


def load_tracker_class(spec: str) -> type:
    """The class named by ``"package.module:Class"``, checked for the GOT-10k interface.

    The module is imported from ``sys.path`` with the current directory first (as
    ``python -m`` does).

    Raises
    ------
    ValueError
        A malformed spec, a module that cannot be imported, no such attribute, not a
        class, or a class without callable ``init`` and ``update``; the message names
        ``--tracker-module`` and the spec.
    """
    what = f"--tracker-module {spec!r}"
    mod_name, sep, cls_name = str(spec).partition(":")
    if not sep or not mod_name or not cls_name or ":" in cls_name:
        raise ValueError(f"{what}: expected 'package.module:Class'")
    cwd = os.getcwd()
    if cwd not in sys.path:
        sys.path.insert(0, cwd)
    try:
        mod = importlib.import_module(mod_name)
    except Exception as exc:  # ModuleNotFoundError, or the module itself failing to import
        raise ValueError(f"{what}: cannot import module {mod_name!r}: {type(exc).__name__}: {exc}") from None
    obj = mod
    for part in cls_name.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"{what}: module {mod_name!r} has no {cls_name!r}")
        obj = getattr(obj, part)
    if not inspect.isclass(obj):
        raise ValueError(f"{what}: {cls_name!r} is a {type(obj).__name__}, not a class")
    missing = [m for m in ("init", "update") if not callable(getattr(obj, m, None))]
    if missing:
        raise ValueError(f"{what}: class {cls_name} has no {' and no '.join(missing)} method "
                         f"(a GOT-10k tracker has init(image, box) and update(image) -> box)")
    return obj


def source_digest(cls: type) -> str:
    """sha256 (12 hex) of the file that defines ``cls``: a changed tracker runs again."""
    try:
        path = inspect.getsourcefile(cls)
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()[:12]
    except (TypeError, OSError):
        return ""


def box_to_got10k(box) -> np.ndarray:
    """The toolkit's ``[x, y, w, h]`` (4,) float64 of a box (corners or x, y, w, h in this
    project's coordinates): its axis-aligned bounding rectangle, 0-based corner."""
    k = box_corners(box)
    lo, hi = k.min(axis=0), k.max(axis=0)
    return np.array([lo[0] + GOT10K_OFFSET_PX, lo[1] + GOT10K_OFFSET_PX, hi[0] - lo[0], hi[1] - lo[1]])


def got10k_to_state(box) -> TrackState:
    """The :class:`TrackState` of a box an outside tracker returned (module docstring).

    Raises
    ------
    ValueError
        Not 4 finite numbers, or a negative side.
    """
    try:
        b = np.asarray(box, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"returned {type(box).__name__} {box!r}, not a box [x, y, w, h]") from None
    if b.shape != (4,):
        b = b.reshape(-1) if b.size == 4 else b
        if b.shape != (4,):
            raise ValueError(f"returned a box of shape {np.shape(box)}, expected 4 values [x, y, w, h]")
    if not np.isfinite(b).all():
        raise ValueError(f"returned a box with non-finite values {b.tolist()}")
    x, y, w, h = b
    if w < 0 or h < 0:
        raise ValueError(f"returned a box with a negative side {b.tolist()}")
    if (b == 0).all():
        return TrackState.lost_state()
    center = np.array([x + w / 2 - GOT10K_OFFSET_PX, y + h / 2 - GOT10K_OFFSET_PX])
    if w == 0 or h == 0:
        return TrackState(center, None, None, False, 1.0)
    x0, y0 = x - GOT10K_OFFSET_PX, y - GOT10K_OFFSET_PX
    corners = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]])
    return TrackState(center, corners, None, False, 1.0)


class GOT10kAdapter(Tracker):
    """An outside GOT-10k tracker behind the :class:`tracker.base.Tracker` interface.

    Parameters
    ----------
    inner : object with ``init(image, box)`` and ``update(image) -> box``
        The outside tracker, used unmodified (module docstring).
    """

    needs_box = True
    sees = ("intensity-8bit",)

    def __init__(self, inner):
        self.inner = inner
        self._grey = Grey8()

    def prepare(self, frame):
        """The toolkit's image of ``frame``: an RGB ``PIL.Image`` of its 8-bit grey image."""
        from PIL import Image

        if isinstance(frame, Image.Image):
            return frame
        return Image.fromarray(self._grey(frame)).convert("RGB")  # uint8 (H, W): mode "L"

    def init(self, frame, box=None) -> TrackState:
        if box is None:
            raise ValueError("a GOT-10k tracker needs a first box")
        b = box_to_got10k(box)
        self.inner.init(self.prepare(frame), b.copy())
        return got10k_to_state(b)

    def update(self, frame) -> TrackState:
        return got10k_to_state(self.inner.update(self.prepare(frame)))
