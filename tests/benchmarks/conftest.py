"""Drawn sequence stores whose answer is known, and small test trackers.

A drawn store is a real sequence store (sim.store.SequenceWriter with the arrays of
sim.pipeline.array_specs) holding an ellipse target with Poisson noise moving along a
known path; its truth arrays (centre, rotated box, sizes, coverage, visibility) are the
drawing's exact parameters. It exercises the harness without the renderer.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.pipeline import array_specs
from sim.scenario import scenario_from_dict
from sim.store import SequenceWriter, fingerprint
from sim.truth_boxes import imaged_box
from tracker.base import TrackState, box_corners

PIXELS = 64
AXES_PX = (10.0, 6.0)  # ellipse diameters = true box sides (w, h)


def box_of(center, size, angle_deg) -> np.ndarray:
    """Rotated rectangle corners (4, 2) around ``center`` with sides ``size`` along ``angle``."""
    th = math.radians(angle_deg)
    u = np.array([math.cos(th), math.sin(th)]) * size[0] / 2
    v = np.array([-math.sin(th), math.cos(th)]) * size[1] / 2
    c = np.asarray(center, float)
    return np.array([c - u - v, c + u - v, c + u + v, c - u + v])


def ellipse_coverage(center, size, angle_deg, s: int = 6) -> np.ndarray:
    off = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(PIXELS)[:, None] + off).ravel()
    th = math.radians(angle_deg)
    dx, dy = xs[None, :] - center[0], xs[:, None] - center[1]
    u = dx * math.cos(th) + dy * math.sin(th)
    v = -dx * math.sin(th) + dy * math.cos(th)
    inside = (u / (size[0] / 2)) ** 2 + (v / (size[1] / 2)) ** 2 <= 1
    return inside.reshape(PIXELS, s, PIXELS, s).mean(axis=(1, 3)).astype(np.float32)


def default_path(i: int):
    """Centre (x, y) [px] and angle [deg] of frame i: ~1 px/frame to the right, a slow
    vertical wave and a slow turn."""
    return (18.0 + 0.9 * i, 30.0 + 4.0 * math.sin(i / 4.0)), 10.0 + 1.5 * i


def make_store(path, *, n_frames: int = 16, seed: int = 0, name: str = "drawn", absent=(),
               path_fn=default_path, range_m: float = 100.0, amplitude: float = 60.0,
               background: float = 0.5, scn=None, record=None, edit=None):
    """Write a drawn store and return its path. ``absent`` frames have no target.

    ``edit(i, arrays)``, if given, changes frame ``i``'s arrays (a dict by array name)
    before they are written (a store edited afterwards fails verification).

    ``scn`` and ``record`` (both or neither) give the scenario whose arrays are written and
    the store record (e.g. ``sim.simulate.store_record(scn)`` to stand in for a simulation).
    """
    if scn is None:
        scn = scenario_from_dict({
            "name": name, "sensor": {}, "laser": {}, "atmosphere": {},
            "detector": {"gate_start_m": range_m - 5.0, "gate_width_m": 0.75},
            "target": {"model": "plate", "position_m": [0.0, range_m, 50.0]},  # on the axis, in the gate
            "run": {"frames": n_frames, "seed": seed}})
    if record is None:
        record = {"name": name, "scenario": scn.model_dump(mode="json"), "seed": seed,
                  "n_frames": n_frames, "drawn": True}
        record["fingerprint"] = fingerprint(record)
    rec = record
    specs = array_specs(scn)
    w = SequenceWriter(path, specs, n_frames, rec)
    rng = np.random.default_rng(seed)
    pix_m = math.radians(scn.sensor.fov_deg) / scn.sensor.pixels * range_m
    m = scn.detector.pulses_per_frame
    for i in range(n_frames):
        (cx, cy), ang = path_fn(i)
        present = i not in set(absent)
        cov = ellipse_coverage((cx, cy), AXES_PX, ang) if present else np.zeros((PIXELS, PIXELS), np.float32)
        mean = background + amplitude * cov
        inten = np.minimum(rng.poisson(mean), m).astype(np.float32)
        data = {s.name: np.full(s.shape, s.fill, dtype=s.dtype) for s in specs}
        data.update(
            intensity=inten,
            range_m=np.where(cov > 0, range_m + rng.normal(0, 0.05, cov.shape), np.nan).astype(np.float32),
            signal_photons=(amplitude / m * cov).astype(np.float32),
            background_pe=np.full((PIXELS, PIXELS), background / m, np.float32),
            coverage=cov, range_map_m=np.where(cov > 0, range_m, np.nan).astype(np.float32),
            center_px=np.array([cx, cy]) if present else np.full(2, np.nan),
            corners_px=box_of((cx, cy), AXES_PX, ang) if present else np.full((4, 2), np.nan),
            corners_body_px=box_of((cx, cy), AXES_PX, ang) if present else np.full((4, 2), np.nan),
            corners_imaged_px=imaged_box(cov),
            true_range_m=np.float64(range_m),
            size_body_m=np.array(AXES_PX) * pix_m, size_deployed_m=np.array(AXES_PX) * pix_m * 1.4,
            visible=np.uint8(present), time_s=np.float64((i + 0.5) * scn.frame_time_s),
            gate_start_m=np.float64(range_m - 5.0))
        if edit is not None:
            edit(i, data)
        w.write_frame(i, data)
    w.finish()
    return path


@pytest.fixture
def drawn(tmp_path):
    """Factory: ``drawn("name", **make_store kwargs)`` -> store path under tmp_path."""
    def make(store_name: str = "drawn-s0", **kw):
        return make_store(tmp_path / "stores" / store_name, **kw)
    return make


# ------------------------------------------------------------------- test trackers

class ShiftedOracle:
    """Truth moved by ``(dx, dy)`` px; lost on absent frames. Needs the first box."""

    needs_box = True

    def __init__(self, dx=1.0, dy=0.0):
        self.d = np.array([dx, dy])

    def init(self, frame, box=None):
        return self.update(frame)

    def update(self, frame):
        t = frame.truth
        if not t.visible:
            return TrackState.lost_state()
        return TrackState(t.center_px + self.d, t.corners_px + self.d, None, False, 1.0)


class AlwaysReports:
    """The truth where present, the last truth box on absent frames (never says "no target")."""

    needs_box = True

    def init(self, frame, box=None):
        self.last = None
        return self.update(frame)

    def update(self, frame):
        t = frame.truth
        if t.visible:
            self.last = (t.center_px.copy(), t.corners_px.copy())
        return TrackState(self.last[0], self.last[1], None, False, 1.0)


class Crashes:
    """Raises on update of frame ``at``."""

    needs_box = True

    def __init__(self, at=3):
        self.at = at

    def init(self, frame, box=None):
        return TrackState(np.asarray(frame.truth.center_px), None, None, False, 1.0)

    def update(self, frame):
        if frame.index == self.at:
            raise RuntimeError(f"boom at frame {frame.index}")
        return TrackState(np.asarray(frame.truth.center_px), None, None, False, 1.0)


class CentroidBox:
    """A real (truth-blind) tracker with an axis-aligned box: intensity-weighted centroid of
    the pixels above ``thresh`` within ``radius`` px of the last centre; box of the first
    box's bounding size centred there. Its centre is its box centre."""

    needs_box = True

    def __init__(self, radius=9.0, thresh=5.0):
        self.radius, self.thresh = radius, thresh

    def init(self, frame, box=None):
        k = box_corners(box)
        self.c = k.mean(axis=0)
        self.wh = k.max(axis=0) - k.min(axis=0)
        return self._state()

    def _state(self):
        x0, y0 = self.c - self.wh / 2
        w, h = self.wh
        return TrackState(self.c.copy(), box_corners((x0, y0, w, h)), None, False, 1.0)

    def update(self, frame):
        im = np.asarray(frame.intensity, float)
        yy, xx = np.mgrid[: im.shape[0], : im.shape[1]]
        sel = (np.hypot(xx - self.c[0], yy - self.c[1]) <= self.radius) & (im > self.thresh)
        if not sel.any():
            return TrackState.lost_state()
        wgt = im[sel]
        self.c = np.array([np.sum(xx[sel] * wgt), np.sum(yy[sel] * wgt)]) / wgt.sum()
        return self._state()


class NoBox:
    """Needs no first box (like improved-meanshift): brightest pixel; records what init got."""

    needs_box = False
    seen_box = "unset"

    def init(self, frame, box=None):
        NoBox.seen_box = box
        return self.update(frame)

    def update(self, frame):
        im = np.asarray(frame.intensity)
        y, x = np.unravel_index(np.argmax(im), im.shape)
        return TrackState(np.array([float(x), float(y)]), None, None, False, 0.5)


@pytest.fixture
def tk():
    """The test trackers and drawing helpers (test modules cannot import conftest)."""
    from types import SimpleNamespace

    return SimpleNamespace(ShiftedOracle=ShiftedOracle, AlwaysReports=AlwaysReports,
                           Crashes=Crashes, CentroidBox=CentroidBox, NoBox=NoBox,
                           box_of=box_of, make_store=make_store, AXES_PX=AXES_PX)
