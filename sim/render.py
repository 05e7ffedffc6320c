"""Radiometrically calibrated 1064 nm transient renderer (Mitsuba 3 + mitransient).

:class:`Renderer` builds the Mitsuba scene once per scenario: a perspective sensor at
``sensor.position_m`` looking at ``look_at_m``, a ``transient_hdr_film`` binned in optical
path length (OPL = 2 R for the co-located laser), a ``spot`` emitter at the sensor, the
target parts as meshes with two-sided Lambertian BSDFs at the laser wavelength, and the
``transient_path`` integrator (``max_depth = render.max_depth``; 2 = single bounce).
Each :meth:`Renderer.render` places the parts (a :class:`sim.targets.Target` at a pose and
time, or any list of ``(Part, 4x4 part-to-world)``) and returns the photons of one pulse.
When every part moved by one rigid motion G since the vertices were last written (a rigid
target flying, tumbling, wobbling), the sensors and the laser are moved by G^-1 instead
(opaque transforms: nothing recompiles, and the acceleration structure, whose rebuild costs
~5 us per triangle, ~50 ms for the Elf 4, stays); the camera position and the sun direction
of the truth pass follow. Parts that moved relative to each other (spinning blades,
flapping wings) get their vertex positions written through ``mi.traverse`` (no
recompilation, an acceleration-structure rebuild).

Several objects (``scenario.objects``: distractors and clutter)
    Their parts join the same Mitsuba scene: they return light (the transient and the
    background see every surface) and occlude, but the truth (coverage, range map,
    centre, box, size, visible) is the primary target's alone: a truth ray counts when the
    first surface it hits is one of the primary's meshes (``si.shape == mi.ShapePtr(mesh)``),
    so a distractor in front hides the target. With objects the rigid-motion shortcut is
    off (moving the camera would move the static objects too): each render writes the
    vertices of every object (the primary included) whose part-to-world transforms changed
    since they were last written (an acceleration-structure rebuild); a static object is
    written once only while the pointing stays put: a pointing change (``[servo]``,
    ``flight.look_at_schedule`` or ``follow_lag_s``) is rendered by rotating every object
    about the sensor (:class:`sim.pipeline.FrameSimulator`), so each frame whose pointing
    moved rewrites the vertices of every object, static ones included. The crop window covers the projected vertices of every object (in
    practice the full frame whenever a building or a tree line is in the scene), so every
    surface that can return light or background into a pixel is rendered. ``visible``
    then counts the signal of the primary's pixels within the pulse support of its true
    range only (a distractor within ~2 m in range of the target's pixels adds to it). The
    truth also gives each object's projected origin and range
    (:attr:`RenderResult.objects_center_px`, :attr:`RenderResult.objects_range_m`).

Translucent parts (``Part.opacity < 1``: a propeller's time-averaged swept disc) are
rendered opaque with ``effective_reflectance = reflectance * opacity``, the stand-in
:mod:`sim.targets` documents: the mean return of the disc is right, but it hides what lies
behind it (Mitsuba's shadow rays treat a ``mask`` BSDF as opaque, so a true mask would
darken the body behind the disc completely). The truth coverage counts such a part by
its opacity.

Units, verified against the closed-form lidar equation on plates (tests/sim/test_render.py)
    The spot emitter's ``intensity`` is radiant intensity (Mitsuba: "power per unit
    steradian"); we give it the energy of one pulse, ``I_0 = E_p eta_tx / Omega_beam``
    [J/sr] (``beam_width = cutoff_angle = divergence / 2`` for the top-hat profile, so
    Mitsuba's linear fall-off between the two angles is empty). A mitransient bin then
    holds the pixel-averaged radiant exposure per steradian of the paths whose OPL falls
    in the bin, *summed* over the bin (not a density: the film scatter-adds
    ``value / spp`` per sample; the bins of a pixel sum to its steady radiance), and the
    box reconstruction filter puts every sample in the pixel it was drawn in, so a pixel
    holds its area average. Photons per bin
    ``= L_bin A_rx Omega_pix eta_rx / (h nu)``, ``Omega_pix = ifov^2``.

Time axis
    mitransient ignores temporal filters, so the film is rendered on a fine grid
    (``time_oversample`` sub-bins per TDC bin, default 4, i.e. 125 ps for 500 ps bins)
    over the gate widened by 5 pulse sigmas on each side; the two-way atmospheric
    transmission ``T^2 = exp(-2 sigma R) = exp(-sigma OPL)`` is applied per fine bin from
    the OPL at the bin centre (exact for any path: several surfaces in a pixel, bounces),
    the result is convolved with the Gaussian pulse (sigma = FWHM / 2.3548, kernel
    integrated over each sub-bin and normalised to 1, so photons are conserved), summed
    into TDC bins and cut to the gate. Photons pushed outside the gate by the pulse are
    lost, as in the instrument; photons from just outside the gate that the pulse spreads
    into it are kept. The convolution, binning and cut are one banded matrix
    (:func:`pulse_matrix`), applied to the pixels and the span of fine bins that hold
    photons only: exact, no FFT round-off.

Film and kernels
    The paths are mitransient's ``transient_path``; their contributions are scatter-added
    into one single-channel Dr.Jit array of ``w * w * fine bins`` per window (what
    mitransient's ``transient_hdr_film`` holds in its light channel, without its weight
    channel, steady image and develop pass). At ``render.max_depth = 2`` (single bounce,
    the default) the path is :meth:`Renderer._single_bounce`, the same arithmetic on the
    same sampler dimensions without the second intersection that the generic loop traces
    and discards: the film is bit for bit mitransient's (tests/sim/test_render.py). The
    signal and truth rays of a window launch together, and on the JIT variants that work
    is a ``dr.freeze`` function per window size (:meth:`Renderer._window_kernels`; the
    default, ``GMAPD_DR_FREEZE=0`` in the environment turns it off): traced once, replayed
    with the scene and the frame's seeds, gate, camera and sun as inputs, the same bytes as
    tracing every frame. A frame that writes vertices (an acceleration-structure rebuild,
    which a recording does not follow) is traced instead, and so is a frame whose frozen
    call Dr.Jit refuses (its registry of Mitsuba objects does not fit the recording, e.g. a
    BSDF alive outside any scene: :meth:`Renderer._run_window_kernels`). Render on one
    thread per process: Mitsuba objects made or freed on another thread during a frozen
    call can crash it.

Crop
    Only a square window around the projected target (bounding box of the projected
    vertices + ``render.crop_margin_px``) is rendered and pasted into the full frame.
    Mitsuba bakes a film's ``crop_offset`` into the compiled kernel as a literal (measured:
    every new offset recompiles, ~0.13 s), so instead of moving a film crop the renderer
    holds one extra sensor per window size (8, 16, 24, 32, 48, 64, ... pixels) whose film is exactly
    the window and whose ``principal_point_offset`` (an opaque, traversable parameter)
    shifts it onto the window: its pixels coincide with the full frame's, and moving the
    window compiles nothing. Each window size compiles once, on first use.

Sampling
    ``render.spp`` is the minimum; a small window gets more samples per pixel, up to a
    budget of ``sample_budget`` (default 2^18) samples per frame, in powers of 4: an 8 x 8
    window renders at 4096 spp, 16 x 16 at 1024, 32 x 32 at 256, the 64 x 64 frame at 64.
    A far target that covers a fraction of a pixel thus gets its partial coverage (and
    signal) right to about 1 % at the cost of a full-frame render, instead of the ~10-30 %
    sampling noise of 64 spp on a sub-pixel edge.

Truth and background (a ray-cast pass on the same sensor, ``g x g`` jittered-stratified
rays per pixel, ``g = max(coverage_grid, sqrt(sample_budget) / w)``: 16 for the frame,
64 for an 8 x 8 window)
    coverage = fraction of a pixel's rays that hit the target; range map = mean
    Euclidean distance from the sensor of the hits. Background: a sky ray sees the sky
    radiance of docs/physics.md#background-light exactly; a target hit sees the Lambertian target lit by the
    uniform sky dome over the whole sphere (``rho L_sky``; for an overcast sky this is the
    documented analytic ``rho E_lambda / pi``) plus, for a clear sky, the sun
    (``rho / pi E_sun max(n.s, 0)``, shadow ray towards the sun), seen through the
    atmosphere with Koschmieder's airlight: ``T(R) L_target + (1 - T(R)) L_sky``.
"""
from __future__ import annotations

import gc
import math
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from . import backscatter as haze
from . import optics, radiometry, sky, targets
from .atmosphere import extinction_per_m
from .backend import set_variant
from .blade_states import SignalStates
from .constants import C_M_PER_S
from .frame import Truth
from .targets import Part, Target
from .camera import Camera
from .pose import apply, pose_matrix
from .truth import make_truth

WINDOW_SIZES_PX = (8, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512)
PULSE_SUPPORT_SIGMA = 5.0  # the pulse kernel and the gate margin reach 5 sigma
NEAR_CLIP_M = 1e-3  # ray origins start this far in front of the pinhole (OPL offset negligible)
FREEZE_ENV = "GMAPD_DR_FREEZE"  # "0": trace the window kernels every frame (no dr.freeze)
REFUSAL_BACKOFF_FRAMES = 32  # after a refused frozen call, trace that window this many runs
_MITSUBA_LOCK = threading.RLock()  # Mitsuba objects are made, and frozen kernels run, one at a time


def freeze_enabled() -> bool:
    """Whether new renderers replay their window kernels with ``dr.freeze`` (the default;
    ``GMAPD_DR_FREEZE=0`` in the environment turns it off)."""
    return os.environ.get(FREEZE_ENV, "1").strip() != "0"


@dataclass
class RenderResult:
    """Photons of one laser pulse at the pixels, before PDE and fill factor.

    Attributes
    ----------
    signal_photons : (H, W, K) float32
        Expected signal photons per pulse per TDC bin per pixel, after the pulse shape and
        the two-way atmosphere.
    background_rate_hz : (H, W) float32
        Expected background photons per second per pixel (sky or ambient-lit target,
        through the filter band); uniform in time, never time-binned.
    truth : sim.frame.Truth
        ``visible`` = the target covers a pixel and returns at least one expected signal
        photoelectron per frame (``sum(signal) * pde * fill * pulses_per_frame >= 1``).
    window_px : (x0, y0, w, h)
        The rendered pixel window (the full frame when not cropped; w = h = 0 when the
        target is out of view).
    render_time_s : float
        Wall time of the call [s].
    objects_center_px : (n_objects, 2) float64 or None
        Projection (x, y) of each scene object's origin [px] (None without objects).
    objects_range_m : (n_objects,) float64 or None
        Distance from the sensor to each object's origin [m].
    backscatter : sim.backscatter.BackscatterCube or None
        Haze backscatter photons per pulse per TDC bin (``atmosphere.backscatter``; None
        when off). Not part of ``signal_photons``: the detector gets their sum.
    states : sim.blade_states.SignalStates or None
        Per-blade-state flux of :meth:`Renderer.render_states` (signal + backscatter of
        each state; None from :meth:`Renderer.render`).
    """

    signal_photons: np.ndarray
    background_rate_hz: np.ndarray
    truth: Truth
    window_px: tuple[int, int, int, int]
    render_time_s: float
    objects_center_px: np.ndarray | None = None
    objects_range_m: np.ndarray | None = None
    backscatter: haze.BackscatterCube | None = None
    states: object = None


def scenario_target(scenario):
    """The :class:`sim.targets.Target` of ``scenario.target`` (built-in model or mesh)."""
    return targets.from_config(scenario.target)


def target_pose(scenario) -> np.ndarray:
    """(4, 4) target-to-world transform of ``scenario.target`` (position + yaw/pitch/roll)."""
    return pose_matrix(scenario.target.position_m, scenario.target.orientation_deg)


def gaussian_kernel(sigma_bins: float, support_sigma: float = PULSE_SUPPORT_SIGMA) -> np.ndarray:
    """Gaussian pulse integrated over unit bins, centred on the middle tap, sum 1.

    Returns (2 M + 1,) float64 with ``M = ceil(support_sigma * sigma_bins)``.
    """
    from scipy.special import ndtr

    if sigma_bins <= 0:
        return np.ones(1)
    m = int(math.ceil(support_sigma * sigma_bins))
    d = np.arange(-m, m + 1, dtype=float)
    k = ndtr((d + 0.5) / sigma_bins) - ndtr((d - 0.5) / sigma_bins)
    return k / k.sum()


def pulse_matrix(kernel: np.ndarray, fine_bins: int, oversample: int, margin_bins: int,
                 n_bins: int) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The linear map from photons on the fine time grid to photons in the gate's TDC bins.

    Fine bin ``j`` spreads over the fine bins ``i`` with weights ``kernel[i - j + M]``
    (the pulse, ``len(kernel) = 2 M + 1``; what falls off the fine grid is lost), which
    are summed in groups of ``oversample`` into TDC bins and cut to the gate's ``n_bins``
    (the grid starts ``margin_bins`` TDC bins before the gate). A row-vector of fine
    photons ``x`` gives ``x @ matrix``: exactly the pulse convolution, the binning and the
    cut, with no FFT round-off.

    Returns
    -------
    matrix : (fine_bins, n_bins) float64
    span : ((fine_bins,) int64, (fine_bins,) int64)
        First and one-past-last TDC bin that fine bin ``j`` reaches (``first >= last``
        when it reaches none): a block of consecutive fine bins maps onto
        ``[first[j0], last[j1 - 1])``.
    """
    m = len(kernel) // 2
    j = np.arange(fine_bins)
    i = j[:, None] + np.arange(-m, m + 1)[None, :]  # (fine, taps) fine bin reached
    k = i // oversample - margin_bins  # its TDC bin in the gate
    ok = (i >= 0) & (i < fine_bins) & (k >= 0) & (k < n_bins)
    matrix = np.zeros((fine_bins, n_bins), np.float64)
    np.add.at(matrix, (np.broadcast_to(j[:, None], i.shape)[ok], k[ok]),
              np.broadcast_to(kernel[None, :], i.shape)[ok])
    reach = matrix != 0
    first = np.where(reach.any(axis=1), reach.argmax(axis=1), n_bins)
    last = np.where(reach.any(axis=1), n_bins - reach[:, ::-1].argmax(axis=1), 0)
    # monotone envelopes, so that any block [j0, j1) maps into [first[j0], last[j1 - 1])
    return matrix, (np.minimum.accumulate(first[::-1])[::-1], np.maximum.accumulate(last))


def signal_sampler(spp: int) -> dict:
    """Mitsuba sampler of the signal pass: ``stratified`` when ``spp`` is a power of 4
    (1, 4, 16, 64, 256, ...), ``independent`` otherwise."""
    pow4 = spp > 0 and (spp & (spp - 1)) == 0 and (spp.bit_length() - 1) % 2 == 0
    return {"type": "stratified" if pow4 else "independent", "sample_count": spp}


def _interrupt_in(exc: BaseException) -> BaseException | None:
    """The interrupt (a ``BaseException`` that is not an ``Exception``: KeyboardInterrupt,
    the CLI's SIGTERM, SystemExit) in the cause/context chain of ``exc``, or None.
    Dr.Jit reports an exception raised inside a frozen call as a RuntimeError whose cause
    is the original, so a Ctrl-C during a replay would otherwise look like a refusal."""
    seen = set()
    e = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if not isinstance(e, Exception):
            return e
        e = e.__cause__ or e.__context__
    return None


class Renderer:
    """Transient renderer of one scenario; build once, render many poses.

    Parameters
    ----------
    scenario : sim.scenario.Scenario
    target : sim.targets.Target or list of sim.targets.Part, optional
        The target (parts in their local frames, metres); default: built from
        ``scenario.target``. Parts and topology are fixed here; each render only moves
        vertices. A plain list of parts is a static target whose every part is body.
    time_oversample : int, keyword-only
        Sub-bins per TDC bin on which the film is rendered before the pulse convolution.
    coverage_grid : int, keyword-only
        The truth / background pass casts at least ``coverage_grid**2`` rays per pixel.
    sample_budget : int, keyword-only
        Samples per frame that a small window may use above ``render.spp`` (0: never
        more than ``render.spp``); also sets the truth pass's rays per pixel.
    objects : list of sim.targets.Target, optional, keyword-only
        More objects in the scene (distractors, clutter), placed by each render's
        ``object_poses``; default: built from ``scenario.objects`` (static at their
        configured poses).

    Notes
    -----
    The signal sampler is Mitsuba's ``stratified`` when ``render.spp`` is a power of 4
    (1, 4, 16, 64, 256, ...) and ``independent`` otherwise.
    """

    def __init__(self, scenario, target=None, *, time_oversample: int = 4,
                 coverage_grid: int = 16, sample_budget: int = 2**18, objects=None):
        if int(time_oversample) < 1:
            raise ValueError(f"time_oversample: must be >= 1, got {time_oversample!r}")
        if int(coverage_grid) < 1:
            raise ValueError(f"coverage_grid: must be >= 1, got {coverage_grid!r}")
        self.scenario = scenario
        if target is None:
            target = scenario_target(scenario)
        if isinstance(target, Target):
            self.target = target
        else:
            parts = list(target)
            if not parts or not all(isinstance(p, Part) for p in parts):
                raise ValueError(f"target: must be a Target or a non-empty list of Part, got {target!r}")
            self.target = Target("parts", tuple(parts), tuple(True for _ in parts))
        self.parts = list(self.target.parts)
        if objects is None:
            objects = [targets.from_config(o.target) for o in getattr(scenario, "objects", ())]
            self._object_poses = [pose_matrix(o.target.position_m, o.target.orientation_deg)
                                  for o in getattr(scenario, "objects", ())]
        else:
            objects = list(objects)
            if not all(isinstance(o, Target) for o in objects):
                raise ValueError(f"objects: must be a list of Target, got {objects!r}")
            self._object_poses = [np.eye(4) for _ in objects]
        self.objects = objects
        self.time_oversample = int(time_oversample)
        self.coverage_grid = int(coverage_grid)
        if int(sample_budget) < 0:
            raise ValueError(f"sample_budget: must be >= 0, got {sample_budget!r}")
        self.sample_budget = int(sample_budget)
        self.mi = mi = set_variant(scenario.render.variant)
        import drjit as dr

        self._dr = dr
        sen, las, det, atm = scenario.sensor, scenario.laser, scenario.detector, scenario.atmosphere
        self.camera = Camera.from_sensor(sen)
        self.pixels = sen.pixels
        self.n_bins = det.store_bins  # the widest gate (a tracker-driven gate: acquisition); a frame uses its first bins
        self.bin_width_m = det.bin_width_m
        self.sigma_ext_per_m = extinction_per_m(atm.visibility_km, las.wavelength_nm)
        self.sky = radiometry.scenario_sky(scenario)
        self.photons_per_exposure = radiometry.scenario_photons_per_exposure(scenario)
        self.intensity_j_per_sr = radiometry.scenario_intensity_j_per_sr(scenario)
        self.sky_rate_hz = float(radiometry.scenario_background_rate_hz(scenario, self.sky.sky_radiance))
        # angular sky (atmosphere.sky_distribution = "cie"): per-pixel sky radiance map
        self.sky_distribution = None
        self._sky_map = None
        if atm.sky_distribution == "cie":
            self.sky_distribution = sky.scenario_sky_distribution(scenario)
            self._sky_map = self._pixel_sky_map()
        self.backscatter_on = bool(atm.backscatter)
        self.blur_on = optics.blur_enabled(scenario)
        if self.backscatter_on:
            self._bs_overlap = self._pixel_overlap()

        self._init_time_grid()
        spp = scenario.render.spp
        self._sampler = signal_sampler(spp)
        self.spp = spp

        self._windows = [w for w in WINDOW_SIZES_PX if w < self.pixels] + [self.pixels]
        self._kernels = {}  # window size -> frozen window kernels (_window_kernels)
        # dr.freeze of the window kernels (default; GMAPD_DR_FREEZE=0: off): replays are bit-equal
        # to tracing (tests/sim/test_render_freeze.py); a call Dr.Jit refuses is traced instead
        # (_run_window_kernels)
        self._freeze = freeze_enabled()
        self.freeze_fallbacks = 0  # frozen calls Dr.Jit refused (those frames traced)
        self.last_refusal = None  # Dr.Jit's exception of the last refused call
        self._calls = 0  # window kernel runs so far
        self._refused_until = {}  # window size -> traced until this many runs (after a refusal)
        self._geometry_version = 0  # vertex writes so far (an acceleration-structure rebuild each)
        self._kernels_version = -1  # the geometry the frozen kernels were recorded on
        self._build_scene()

    def __del__(self):
        # free the Mitsuba objects under the lock: not while another renderer's frozen call
        # traverses Dr.Jit's registry (a pointer freed meanwhile crashes the process)
        if _MITSUBA_LOCK is not None:  # None: the interpreter is shutting down
            with _MITSUBA_LOCK:
                self.__dict__.clear()

    def _init_time_grid(self) -> None:
        """The fine time grid: the gate widened by the pulse support on each side, in
        ``time_oversample`` sub-bins per TDC bin, and the pulse kernel on it."""
        las, det = self.scenario.laser, self.scenario.detector
        ovs = self.time_oversample
        sigma_fine = las.pulse_sigma_s / (det.tdc_bin_s / ovs)
        self._kernel = gaussian_kernel(sigma_fine)
        half = len(self._kernel) // 2
        self._margin_bins = int(math.ceil(half / ovs))
        self._fine_bins = (self.n_bins + 2 * self._margin_bins) * ovs
        self._pulse_matrix, self._pulse_span = pulse_matrix(self._kernel, self._fine_bins, ovs,
                                                            self._margin_bins, self.n_bins)
        bin_opl = C_M_PER_S * det.tdc_bin_s
        self._fine_opl = bin_opl / ovs
        self._bin_opl = bin_opl
        self._set_gate_opl(det.gate_start_m)

    def _set_gate_opl(self, gate_start_m: float) -> None:
        """Fine-grid start OPL and per-bin two-way transmission for a gate at ``gate_start_m``
        (and the haze backscatter profile of that gate when it is on)."""
        self.gate_start_m = float(gate_start_m)
        self._start_opl = 2 * self.gate_start_m - self._margin_bins * self._bin_opl
        fine_range = (self._start_opl + (np.arange(self._fine_bins) + 0.5) * self._fine_opl) / 2
        self._t2_fine = np.exp(-2 * self.sigma_ext_per_m * fine_range)
        if getattr(self, "backscatter_on", False):
            atm = self.scenario.atmosphere
            self._bs_fine_lo = self._start_opl / 2 + np.arange(self._fine_bins) * (self._fine_opl / 2)
            self._bs_fine = haze.fine_profile(
                self._bs_fine_lo, self._fine_opl / 2, intensity_j_per_sr=self.intensity_j_per_sr,
                extinction_per_m=self.sigma_ext_per_m, lidar_ratio_sr=atm.lidar_ratio_sr,
                photons_per_exposure=self.photons_per_exposure)
            self._bs_profile = self._fine_to_bins(self._bs_fine[None, :])[0]

    def _fine_to_bins(self, y: np.ndarray) -> np.ndarray:
        """(n, fine bins) photons on the fine grid -> (n, K): convolved with the pulse,
        summed into TDC bins and cut to the gate (:attr:`_pulse_matrix`), over the span of
        fine bins that hold photons only."""
        y = np.asarray(y, np.float64)
        out = np.zeros((len(y), self.n_bins), np.float64)
        cols = np.flatnonzero(y.any(axis=0))
        if len(cols):
            j0, j1 = cols[0], cols[-1] + 1
            k0, k1 = self._pulse_span[0][j0], self._pulse_span[1][j1 - 1]
            out[:, k0:k1] = y[:, j0:j1] @ self._pulse_matrix[j0:j1, k0:k1]
        return out

    def _subpixel_directions(self, n: int = 4) -> np.ndarray:
        """(H, W, n*n, 3) unit ray directions at n x n stratified points of every pixel."""
        H = W = self.pixels
        off = (np.arange(n) + 0.5) / n - 0.5
        yy, xx = np.mgrid[0:H, 0:W]
        oy, ox = np.meshgrid(off, off, indexing="ij")
        px = np.stack([(xx[..., None] + ox.ravel()).ravel(), (yy[..., None] + oy.ravel()).ravel()], -1)
        return self.camera.ray_direction(px).reshape(H, W, n * n, 3)

    def _pixel_sky_map(self) -> np.ndarray:
        """(H, W) float64 radiance of the CIE sky (or the ground) over each pixel."""
        d = self._subpixel_directions()
        sun = np.asarray(self.sky_distribution.sun_direction, float)
        lum = self.sky_distribution.radiance(d[..., 2], d @ sun, sky.horizon_sun_cosine(d, sun))
        return lum.mean(axis=-1)

    def _pixel_overlap(self) -> np.ndarray:
        """(H, W) float64 beam-profile overlap of each pixel's field of view (the laser
        shares the receiver's axis)."""
        las = self.scenario.laser
        d = self._subpixel_directions()
        theta = np.arccos(np.clip(d @ np.asarray(self.camera.forward, float), -1.0, 1.0))
        return radiometry.beam_profile(theta, las.divergence_deg, las.profile).mean(axis=-1)

    def _backscatter(self, coverage: np.ndarray, distance_m: np.ndarray) -> haze.BackscatterCube:
        """The haze backscatter of the current gate; pixels that a surface covers to the
        fraction ``coverage`` at ``distance_m`` (H, W; NaN: none) get the air in front of it
        and ``1 - coverage`` of the air behind."""
        cov = np.nan_to_num(np.asarray(coverage, float))
        dist = np.asarray(distance_m, float).ravel()
        end = self._bs_fine_lo[-1] + self._fine_opl / 2  # a surface beyond the fine grid hides nothing in it
        with np.errstate(invalid="ignore"):
            rows = np.flatnonzero((cov.ravel() > 0) & (dist < end))
        vals = np.zeros((0, self.n_bins))
        if len(rows):
            hidden = haze.hidden_fraction(self._bs_fine_lo, self._fine_opl / 2, cov.ravel()[rows],
                                          np.asarray(distance_m, float).ravel()[rows])
            vals = self._fine_to_bins(self._bs_fine[None, :] * (1.0 - hidden))
            vals *= self._bs_overlap.ravel()[rows, None]
        return haze.BackscatterCube(self._bs_profile.copy(), self._bs_overlap, rows, vals)

    def set_gate(self, gate_start_m: float) -> None:
        """Move the range gate to start at ``gate_start_m`` [m] (a range-gate servo).

        The films' ``start_opl`` becomes an opaque Dr.Jit value on first use, so moving
        the gate compiles nothing new."""
        if not gate_start_m >= 0:
            raise ValueError(f"gate_start_m: must be >= 0, got {gate_start_m!r}")
        if float(gate_start_m) == self.gate_start_m and self._gate_opaque:
            return
        self._set_gate_opl(gate_start_m)
        for sensor in self._sensors.values():
            sensor.film().start_opl = self._dr.opaque(self.mi.Float, self._start_opl)
        self._gate_opaque = True

    def spp_for_window(self, w: int) -> int:
        """Signal samples per pixel for a ``w`` x ``w`` window: ``render.spp`` raised to
        the largest power of 4 within ``sample_budget / w^2``."""
        per_px = self.sample_budget // (w * w)
        if per_px < 1:
            return self.spp
        return max(self.spp, 4 ** ((per_px.bit_length() - 1) // 2))

    def grid_for_window(self, w: int) -> int:
        """Rays per pixel side of the truth pass for a ``w`` x ``w`` window."""
        return max(self.coverage_grid, math.isqrt(self.sample_budget) // w)

    # -- scene ---------------------------------------------------------------------------
    def _sensor_dict(self, w: int, to_world) -> dict:
        return {
            "type": "perspective", "fov": self.camera.window_fov_deg(w), "fov_axis": "x", "to_world": to_world,
            "near_clip": NEAR_CLIP_M, "far_clip": 1e7,
            "sampler": dict(self._sampler),
            "film": {"type": "transient_hdr_film", "width": w, "height": w,
                     "temporal_bins": self._fine_bins, "start_opl": self._start_opl,
                     "bin_width_opl": self._fine_opl, "rfilter": {"type": "box"}},
        }

    def _emitter_dict(self, to_world) -> dict:
        las = self.scenario.laser
        cut = math.degrees(radiometry.beam_cutoff_rad(las.divergence_deg, las.profile))
        d = {"type": "spot", "to_world": to_world, "cutoff_angle": cut, "beam_width": cut,
             "intensity": {"type": "uniform", "value": self.intensity_j_per_sr}}
        if las.profile == "gaussian":
            # radial profile as a texture over the cone: uv = 0.5 + 0.5 tan(theta_xy) / tan(cutoff)
            n = 257
            u = (np.arange(n) + 0.5) / n * 2 - 1
            r = np.hypot(u[None, :], u[:, None]) * math.tan(math.radians(cut))
            f = radiometry.beam_profile(np.arctan(r), las.divergence_deg, "gaussian").astype(np.float32)
            d["texture"] = {"type": "bitmap", "bitmap": self.mi.Bitmap(f[:, :, None]), "raw": True,
                            "filter_type": "bilinear", "wrap_mode": "clamp"}
        return d

    def _build_scene(self) -> None:
        mi = self.mi
        sen = self.scenario.sensor
        to_world = mi.ScalarTransform4f().look_at(origin=list(map(float, sen.position_m)),
                                                  target=list(map(float, sen.look_at_m)),
                                                  up=list(map(float, sen.up)))
        scene = {"type": "scene",
                 "integrator": {"type": "transient_path", "max_depth": self.scenario.render.max_depth},
                 "laser": self._emitter_dict(to_world)}
        self._sensor_ids = {}
        for w in self._windows:
            sid = f"sensor_{w}"
            self._sensor_ids[w] = sid
            scene[sid] = self._sensor_dict(w, to_world)
        with _MITSUBA_LOCK:  # not while another renderer's frozen kernels run (Dr.Jit's registry)
            self._add_meshes(scene)
            self.scene = mi.load_dict(scene)
            self.params = mi.traverse(self.scene)
            self._sensors = {s.id(): s for s in self.scene.sensors()}
            self.integrator = self.scene.integrator()
            self._init_parameters(to_world)

    def _add_meshes(self, scene: dict) -> None:
        """Add a mesh per part of the target and of every object to the scene dict."""
        self._part_ids, self._meshes = [], []
        for i, part in enumerate(self.parts):
            pid = f"part{i}"
            mesh = self._mesh(pid, part)
            scene[pid] = mesh
            self._part_ids.append(pid)
            self._meshes.append(mesh)
        # more objects (distractors, clutter): their own meshes, vertices written when moved
        self._obj_part_ids, self._obj_meshes = [], []
        for k, obj in enumerate(self.objects):
            ids, meshes = [], []
            for i, part in enumerate(obj.parts):
                pid = f"obj{k}_part{i}"
                mesh = self._mesh(pid, part)
                scene[pid] = mesh
                ids.append(pid)
                meshes.append(mesh)
            self._obj_part_ids.append(ids)
            self._obj_meshes.append(meshes)
        # every part and mesh in the scene (translucency of whatever a truth ray hits)
        self._all_parts = self.parts + [p for obj in self.objects for p in obj.parts]
        self._all_meshes = self._meshes + [m for ms in self._obj_meshes for m in ms]

    def _init_parameters(self, to_world) -> None:
        """Write every per-frame parameter of the loaded scene once, and the geometry."""
        mi = self.mi
        # Write every per-frame parameter once now: Mitsuba turns a parameter into an
        # opaque kernel input when it is first updated, so later frames reuse the kernels.
        for sid in self._sensor_ids.values():
            self.params[f"{sid}.principal_point_offset_x"] = 0.0
            self.params[f"{sid}.principal_point_offset_y"] = 0.0
        self._current_ppo = {sid: (0.0, 0.0) for sid in self._sensor_ids.values()}
        self._gate_opaque = False
        self.set_gate(self.gate_start_m)
        # the sensors and the laser carry the inverse of the target's rigid motion since
        # the last vertex write (see render); written once now as opaque values
        self._base_to_world = np.array(to_world.matrix, np.float64)
        self._endpoint_keys = ["laser.to_world"] + [f"{sid}.to_world" for sid in self._sensor_ids.values()]
        self._endpoint_motion = {}
        for key in self._endpoint_keys:
            self._move_endpoint(key, np.eye(4))
        placed = self.placed()
        self._bvh_transforms = self._placed_transforms(placed)
        for pid, v in zip(self._part_ids, self._world_vertices(placed)):
            self.params[f"{pid}.vertex_positions"] = mi.Float(v.astype(np.float32).ravel())
        self._obj_transforms = [None] * len(self.objects)
        for k, pose in enumerate(self._object_poses):
            self._place_object(k, pose, 0.0)
        self.params.update()
        # keep only what the frames write: each update() schedules every parameter it holds
        self.params.keep([r".*\.vertex_positions$", r"laser\.to_world$",
                          r"sensor_\d+\.(to_world|principal_point_offset_[xy])$"])

    def _place_object(self, k: int, pose, t_s: float) -> np.ndarray:
        """Write object ``k``'s vertices at ``pose`` and ``t_s`` when its part transforms
        changed since the last write; returns its world vertices (N, 3)."""
        obj = self.objects[k]
        pose = np.asarray(pose, float)
        if pose.shape != (4, 4):
            raise ValueError(f"object_poses[{k}]: must be a (4, 4) transform, got shape {pose.shape}")
        transforms = [t for _, t in obj.placed(t_s, pose)]
        verts = [apply(t, part.mesh.vertices) for t, part in zip(transforms, obj.parts)]
        old = self._obj_transforms[k]
        if old is None or any(not np.array_equal(a, b) for a, b in zip(old, transforms)):
            for pid, v in zip(self._obj_part_ids[k], verts):
                self.params[f"{pid}.vertex_positions"] = self.mi.Float(v.astype(np.float32).ravel())
            self._obj_transforms[k] = transforms
            self._geometry_version += 1
        return np.concatenate(verts)

    def _move_endpoint(self, key: str, motion: np.ndarray) -> None:
        """Place the sensor or laser ``key`` at ``motion^-1`` applied to its pose (an opaque
        kernel input: moving it compiles nothing)."""
        mi, dr = self.mi, self._dr
        m = mi.Matrix4f((np.linalg.inv(motion) @ self._base_to_world).astype(np.float32))
        dr.make_opaque(m)
        t = mi.AffineTransform4f(m)
        dr.make_opaque(t)
        self.params[key] = t
        self._endpoint_motion[key] = motion

    def _rigid_motion(self, transforms: list[np.ndarray]) -> np.ndarray | None:
        """The rigid motion G with ``transforms[i] = G @ bvh[i]`` for every part (the parts
        whose vertices the acceleration structure holds), or None when the parts moved
        relative to each other (or G is not a proper rotation + translation)."""
        ref = self._bvh_transforms
        g = transforms[0] @ np.linalg.inv(ref[0])
        r = g[:3, :3]
        tol = 1e-9 * (1.0 + float(np.abs(g[:3, 3]).max()))
        if (np.abs(g[3] - (0, 0, 0, 1)).max() > 1e-12 or np.abs(r.T @ r - np.eye(3)).max() > 1e-9
                or np.linalg.det(r) <= 0):
            return None
        for t, t0 in zip(transforms[1:], ref[1:]):
            if np.abs(t - g @ t0).max() > tol:
                return None
        return g

    def _mesh(self, pid: str, part: Part):
        mi = self.mi
        v = np.asarray(part.mesh.vertices, dtype=np.float64)
        f = np.asarray(part.mesh.faces, dtype=np.uint32)
        props = mi.Properties()
        rho = float(part.reflectance) * float(getattr(part, "opacity", 1.0))  # opaque stand-in
        props["bsdf"] = mi.load_dict({"type": "twosided", "material": {
            "type": "diffuse", "reflectance": {"type": "uniform", "value": rho}}})
        mesh = mi.Mesh(pid, len(v), len(f), props=props)
        p = mi.traverse(mesh)
        p["vertex_positions"] = mi.Float(v.astype(np.float32).ravel())
        p["faces"] = mi.UInt32(f.ravel())
        p.update()
        return mesh

    # -- per frame -----------------------------------------------------------------------
    def placed(self, pose=None, t_s: float = 0.0) -> list[tuple[Part, np.ndarray]]:
        """``(Part, 4x4 part-to-world)`` of the target at ``pose`` (default: the scenario's)
        and time ``t_s`` [s] (propeller and wing motion)."""
        pose = target_pose(self.scenario) if pose is None else np.asarray(pose, float)
        if pose.shape != (4, 4):
            raise ValueError(f"pose: must be a (4, 4) transform, got shape {pose.shape}")
        return self.target.placed(t_s, pose)

    def _placed_transforms(self, placed) -> list[np.ndarray]:
        placed = list(placed)
        if len(placed) != len(self.parts):
            raise ValueError(f"placed: need one (Part, transform) per part ({len(self.parts)}), got {len(placed)}")
        out = []
        for (part, t), mine in zip(placed, self.parts):
            if part is not mine and part.name != mine.name:
                raise ValueError(f"placed: parts must come in the renderer's order; got {part.name!r} "
                                 f"where {mine.name!r} was built")
            t = np.asarray(t, float)
            if t.shape != (4, 4):
                raise ValueError(f"placed: transform of part {part.name!r} must be (4, 4), got {t.shape}")
            out.append(t)
        return out

    def _world_vertices(self, placed, transforms: list[np.ndarray] | None = None) -> list[np.ndarray]:
        if transforms is None:
            transforms = self._placed_transforms(placed)
        return [apply(t, part.mesh.vertices) for t, part in zip(transforms, self.parts)]

    def render(self, pose=None, *, t_s: float = 0.0, placed=None, seed: int = 0,
               crop: bool | None = None, gate_start_m: float | None = None,
               object_poses=None) -> RenderResult:
        """Render one pulse with the target at ``pose`` and time ``t_s``.

        Parameters
        ----------
        pose : (4, 4) array, optional
            Target-to-world transform; its translation is the target's reference centre
            (truth ``center_px``, ``range_m``). Default: the scenario's target position and
            orientation.
        t_s : float, keyword-only
            Time [s] for the target's part motion (``Target.transforms``).
        placed : list of (Part, (4, 4)), keyword-only
            Explicit part-to-world transforms, one per part in ``self.parts`` order (as
            ``Target.placed`` gives them); overrides ``pose`` / ``t_s`` for the geometry.
        seed : int, keyword-only
            Seed of the signal sampler and of the truth pass jitter.
        crop : bool, optional, keyword-only
            Render only the window around the target (default ``render.crop``).
        gate_start_m : float, optional, keyword-only
            Move the range gate first (:meth:`set_gate`); default: keep the current one.
        object_poses : list of (4, 4) arrays, optional, keyword-only
            Object-to-world transform of each of :attr:`objects` (at time ``t_s`` for
            their part motion); default: where they were last placed (at first, their
            configured poses).
        """
        t0 = time.perf_counter()
        if gate_start_m is not None:
            self.set_gate(gate_start_m)
        pose = target_pose(self.scenario) if pose is None else np.asarray(pose, float)
        transforms = self._placed_transforms(self.placed(pose, t_s) if placed is None else placed)
        verts = self._world_vertices(None, transforms)
        motion, obj_verts = self._write_geometry(transforms, verts, t_s, object_poses)
        crop = self.scenario.render.crop if crop is None else bool(crop)
        all_verts = np.concatenate(verts)
        window = self._window(np.concatenate([all_verts, *obj_verts]), crop)
        signal, coverage, range_map, radiance, win, surfaces = self._render_window(window, motion, seed)
        if self.blur_on:  # receiver defocus and diffraction, per bin at its range
            r_bins = self.gate_start_m + (np.arange(self.n_bins) + 0.5) * self.bin_width_m
            blur_px, airy_px = optics.scenario_blur_px(self.scenario, r_bins)
            signal = optics.blur_cube(signal, blur_px, airy_px)
        bs = None
        if self.backscatter_on:  # every surface hides the haze behind it
            bs = self._backscatter(*(surfaces if surfaces is not None else (coverage, range_map)))
        background = radiometry.scenario_background_rate_hz(self.scenario, radiance).astype(np.float32)
        body_verts = np.concatenate([v for v, b in zip(verts, self.target.body) if b])
        truth = self._frame_truth(pose, t_s, all_verts, signal, coverage, range_map, body_verts,
                                  window=None if self.blur_on else win)
        obj_xy = obj_rng = None
        if self.objects:
            origins = np.array([p[:3, 3] for p in self._object_poses], float)
            obj_xy = self.camera.project(origins)[0]
            obj_rng = np.linalg.norm(origins - self.camera.position_m, axis=1)
        return RenderResult(signal, background, truth, win, time.perf_counter() - t0, obj_xy, obj_rng, bs)

    def render_states(self, pose, schedule, *, seed: int = 0, gate_start_m: float | None = None,
                      object_poses=None) -> RenderResult:
        """Render the blade states of one frame (``propeller_model = "mixture"``).

        Each state j of ``schedule`` (:class:`sim.blade_states.BladeSchedule`) is one
        :meth:`render` with the target at ``pose`` and its blades at ``schedule.times_s[j]``
        (same ``seed``). The result's :attr:`RenderResult.states` holds the per-state
        photons and background for the detector; its ``signal_photons``,
        ``background_rate_hz`` and truth are the pulse-weighted means over the states
        (coverage and signal are time averages of the instantaneous blades; the box and
        ``corners_px`` take the target's swept envelope, as the disc model's do).
        """
        t0 = time.perf_counter()
        pose = target_pose(self.scenario) if pose is None else np.asarray(pose, float)
        times = np.asarray(schedule.times_s, float)
        w = np.bincount(schedule.pulse_state, minlength=times.size).astype(np.float64)
        w /= w.sum()
        runs = [self.render(pose, t_s=float(t), seed=seed, gate_start_m=gate_start_m if j == 0 else None,
                            object_poses=object_poses) for j, t in enumerate(times)]
        sig = np.stack([r.signal_photons for r in runs])
        bg = np.stack([r.background_rate_hz for r in runs])
        signal = np.tensordot(w, sig.astype(np.float64), axes=1).astype(np.float32)
        flux = np.stack([r.signal_photons if r.backscatter is None else r.signal_photons + r.backscatter.dense()
                         for r in runs])  # what each state's pulses bring the detector
        background = np.tensordot(w, bg.astype(np.float64), axes=1).astype(np.float32)
        cov = np.stack([r.truth.coverage.astype(np.float64) for r in runs])
        rng_sum = np.stack([np.nan_to_num(r.truth.range_map_m.astype(np.float64)) for r in runs])
        coverage = np.tensordot(w, cov, axes=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            range_map = np.where(coverage > 0, np.tensordot(w, cov * rng_sum, axes=1) / coverage, np.nan)
        t_mid = float(np.median(times))
        verts = apply(pose, self.target.points(t_mid, which="deployed"))
        body_verts = apply(pose, self.target.points(t_mid, which="body"))
        truth = self._frame_truth(pose, t_mid, verts, signal, coverage.astype(np.float32),
                                  range_map.astype(np.float32), body_verts)
        wins = np.array([r.window_px for r in runs if r.window_px[2] > 0])
        if wins.size:
            x0, y0 = wins[:, 0].min(), wins[:, 1].min()
            win = (int(x0), int(y0), int((wins[:, 0] + wins[:, 2]).max() - x0), int((wins[:, 1] + wins[:, 3]).max() - y0))
        else:
            win = (0, 0, 0, 0)
        states = SignalStates(flux, bg, np.asarray(schedule.pulse_state, np.int64))
        return RenderResult(signal, background, truth, win, time.perf_counter() - t0, runs[0].objects_center_px,
                            runs[0].objects_range_m, runs[0].backscatter, states)

    def _write_geometry(self, transforms: list[np.ndarray], verts: list[np.ndarray], t_s: float,
                        object_poses) -> tuple[np.ndarray, list[np.ndarray]]:
        """Bring the Mitsuba scene to the parts' ``transforms`` (world vertices ``verts``)
        and the objects to ``object_poses`` at ``t_s``: a rigid motion of the target moves
        the endpoints instead (returned as the (4, 4) ``motion``, identity when the
        vertices were written); returns ``(motion, object world vertices (N_k, 3) each)``."""
        mi = self.mi
        if self.objects:  # no rigid shortcut: moving the camera would move the objects
            motion = None if any(not np.array_equal(a, b) for a, b in zip(transforms, self._bvh_transforms)) else np.eye(4)
            if object_poses is None:
                object_poses = self._object_poses
            if len(object_poses) != len(self.objects):
                raise ValueError(f"object_poses: need one (4, 4) pose per object ({len(self.objects)}), got {len(object_poses)}")
            self._object_poses = [np.asarray(p, float) for p in object_poses]
            obj_verts = [self._place_object(k, p, t_s) for k, p in enumerate(self._object_poses)]
        else:
            motion = self._rigid_motion(transforms)
            obj_verts = []
        if motion is None:  # the parts moved relative to each other: new vertices
            for pid, v in zip(self._part_ids, verts):
                self.params[f"{pid}.vertex_positions"] = mi.Float(v.astype(np.float32).ravel())
            self._bvh_transforms = transforms
            self._geometry_version += 1
            motion = np.eye(4)
        return motion, obj_verts

    def _render_window(self, window, motion: np.ndarray, seed: int):
        """Render the crop ``window`` ((x0, y0, w) or None: out of view) with the endpoints
        at ``motion^-1`` and paste it into full frames: signal (H, W, K) photons per pulse,
        coverage (H, W), range map (H, W) [m], seen ambient radiance (H, W)
        [W m^-2 sr^-1 nm^-1], and the window (x0, y0, w, h)."""
        H = W = self.pixels
        K = self.n_bins
        signal = np.zeros((H, W, K), np.float32)
        coverage = np.zeros((H, W), np.float32)
        range_map = np.full((H, W), np.nan, np.float32)
        radiance = (np.full((H, W), self.sky.sky_radiance, np.float64) if self._sky_map is None
                    else self._sky_map.copy())
        any_cov = any_rng = None
        if window is None:
            self.params.update()
            win = (0, 0, 0, 0)
        else:
            ox, oy, w = window
            sid = self._sensor_ids[w]
            ppo = ((ox + w / 2 - W / 2) / w, (oy + w / 2 - H / 2) / w)
            if ppo != self._current_ppo[sid]:
                self.params[f"{sid}.principal_point_offset_x"] = ppo[0]
                self.params[f"{sid}.principal_point_offset_y"] = ppo[1]
                self._current_ppo[sid] = ppo
            for key in ("laser.to_world", f"{sid}.to_world"):
                if not np.array_equal(self._endpoint_motion[key], motion):
                    self._move_endpoint(key, motion)
            self.params.update()
            film, sums = self._run_window_kernels(w, self._frame_inputs(sid, seed))
            sig_w = self._window_photons(film, w)
            cov_w, rng_w, rad_w, *any_w = self._truth_maps(sums, w)
            # paste the part of the window inside the frame
            ys, xs = slice(oy, oy + w), slice(ox, ox + w)
            signal[ys, xs] = sig_w
            coverage[ys, xs] = cov_w
            range_map[ys, xs] = rng_w
            radiance[ys, xs] = rad_w
            if any_w:  # every surface's coverage and distance (objects + backscatter)
                any_cov, any_rng = np.zeros((H, W), np.float32), np.full((H, W), np.nan, np.float32)
                any_cov[ys, xs], any_rng[ys, xs] = any_w
            win = (ox, oy, w, w)
        surfaces = None if any_cov is None else (any_cov, any_rng)
        return signal, coverage, range_map, radiance, win, surfaces

    def _frame_truth(self, pose: np.ndarray, t_s: float, all_verts: np.ndarray, signal: np.ndarray,
                     coverage: np.ndarray, range_map: np.ndarray, body_verts: np.ndarray, window=None) -> Truth:
        """The primary target's :class:`Truth` of a rendered frame (``visible``: it
        covers a pixel and returns >= 1 expected signal photoelectron per frame;
        ``body_verts`` the body parts' world vertices, for the ``body`` truth box;
        ``window`` (x0, y0, w, h): the only pixels that hold signal (no blur), summed
        alone)."""
        det = self.scenario.detector
        if self.objects:
            total = self._primary_signal(signal, range_map)
        else:
            if window is not None:
                x0, y0, w, h = window
                signal = signal[y0:y0 + h, x0:x0 + w]
            total = float(signal.sum(dtype=np.float64))
        pe_per_frame = total * det.pde * det.fill_factor * det.pulses_per_frame
        visible = bool(coverage.max() > 0 and pe_per_frame >= 1.0)
        sen = self.scenario.sensor
        ts = self.target.transforms(t_s)  # once for both extents
        size_body = self.target.image_extent_m(t_s, pose, sen.position_m, which="body", up=sen.up, transforms=ts)[:2]
        size_deployed = self.target.image_extent_m(t_s, pose, sen.position_m, which="deployed", up=sen.up,
                                                   transforms=ts)[:2]
        return make_truth(self.camera, origin_m=pose[:3, 3], vertices_m=all_verts, size_body_m=size_body,
                          size_deployed_m=size_deployed, coverage=coverage, range_map_m=range_map,
                          visible=visible, body_vertices_m=body_verts)

    def _primary_signal(self, signal: np.ndarray, range_map: np.ndarray) -> float:
        """Signal photons per pulse of the primary target's pixels within the pulse support
        (5 sigma) + 0.5 m of their true range (with objects, whose returns share pixels)."""
        rows, cols = np.nonzero(np.isfinite(range_map))
        if len(rows) == 0:
            return 0.0
        las = self.scenario.laser
        half = PULSE_SUPPORT_SIGMA * las.pulse_sigma_s * C_M_PER_S / 2 + 0.5
        k = np.arange(self.n_bins)
        r = self.gate_start_m + (k[None, :] + 0.5) * self.bin_width_m
        near = np.abs(r - range_map[rows, cols, None].astype(np.float64)) <= half
        return float((signal[rows, cols].astype(np.float64) * near).sum())

    def _window(self, verts: np.ndarray, crop: bool):
        """(x0, y0, w) of the square window to render, or None when out of view."""
        W = self.pixels
        xy, depth = self.camera.project(verts)
        if not crop or np.any(depth <= NEAR_CLIP_M):
            return (0, 0, W)
        m = self.scenario.render.crop_margin_px
        x0 = max(int(math.floor(xy[:, 0].min() + 0.5)) - m, 0)
        y0 = max(int(math.floor(xy[:, 1].min() + 0.5)) - m, 0)
        x1 = min(int(math.floor(xy[:, 0].max() + 0.5)) + 1 + m, W)
        y1 = min(int(math.floor(xy[:, 1].max() + 0.5)) + 1 + m, W)
        if x1 <= x0 or y1 <= y0:
            return None
        need = max(x1 - x0, y1 - y0)
        w = next(s for s in self._windows if s >= need)
        ox = min(max((x0 + x1 - w) // 2, 0), W - w)
        oy = min(max((y0 + y1 - w) // 2, 0), W - w)
        return (ox, oy, w)

    def _frame_inputs(self, sid: str, seed: int) -> dict:
        """What changes from frame to frame in the window kernels, as opaque Dr.Jit values
        (:meth:`_window_kernels`): the seeds, the fine grid's start OPL (the gate) and,
        in the frame the sensor was moved into (the inverse of the target's rigid motion,
        :meth:`render`), the camera position, the zenith and the sun direction."""
        mi, dr = self.mi, self._dr
        inv = np.linalg.inv(self._endpoint_motion[f"{sid}.to_world"])

        def vec(cls, v):
            return cls(*(dr.opaque(mi.Float, float(c)) for c in v))

        return {
            "seed": dr.opaque(mi.UInt32, int(seed) % 2**32),
            "truth_seed": dr.opaque(mi.UInt64, (int(seed) * 0x9E3779B97F4A7C15 + 0x7275) % 2**64),
            "start_opl": dr.opaque(mi.Float, self._start_opl),
            "camera_m": vec(mi.Point3f, inv[:3, :3] @ np.asarray(self.camera.position_m, float) + inv[:3, 3]),
            "up": vec(mi.Vector3f, inv[:3, :3] @ np.array([0.0, 0.0, 1.0])),
            "sun": vec(mi.Vector3f, inv[:3, :3] @ np.asarray(self.sky.sun_direction, float)),
        }

    def _run_window_kernels(self, w: int, inputs: dict):
        """Run :meth:`_window_kernels` of window size ``w``.

        A frozen call traverses the scene and Dr.Jit's registry of the variant's Mitsuba
        objects (other renderers' too) before and after the replay, and Dr.Jit refuses a
        call when that registry does not fit (measured, tests/sim/test_render_freeze.py:
        a BSDF alive outside any scene fails every recording's validation, "The frozen
        function included a virtual function call ..."; once, in the full test suite,
        "The number of registry entries ... did not match the number of registry entries
        recorded"). Mitsuba objects made or freed by *another thread* during a frozen call
        can crash the process (measured: a thread making BSDFs while frames render, a
        segmentation fault):
        so the call runs under a process lock that this module's renderer construction
        and freeing also take, with the cyclic garbage collector paused (it could free
        another renderer mid-call). Mitsuba or Dr.Jit work on other threads outside this
        module is not covered: render on one thread per process.

        A refused call drops the recordings of ``w`` (:attr:`freeze_fallbacks` counts
        it, :attr:`last_refusal` holds the error) and the frame is traced: the same
        bytes, since tracing is what a replay repeats; that window is then traced for
        :data:`REFUSAL_BACKOFF_FRAMES` runs before freezing is tried again."""
        self._calls += 1
        fn = self._window_kernels(w, traced=self._calls < self._refused_until.get(w, 0))
        if fn is not self._kernels.get(w):
            return fn(self.scene, inputs)
        try:
            with _MITSUBA_LOCK:
                collecting = gc.isenabled()  # under the lock: another call may have paused it
                gc.disable()
                try:
                    return fn(self.scene, inputs)
                finally:
                    if collecting:
                        gc.enable()
        except RuntimeError as exc:
            interrupt = _interrupt_in(exc)
            if interrupt is not None:  # Ctrl-C or SIGTERM inside the replay: not a refusal
                raise interrupt from None
            self.last_refusal = exc
            self._kernels.pop(w, None)
            self.freeze_fallbacks += 1
            self._refused_until[w] = self._calls + REFUSAL_BACKOFF_FRAMES
            return self._window_kernels(w, traced=True)(self.scene, inputs)

    def _window_kernels(self, w: int, traced: bool = False):
        """The Dr.Jit work of one ``w`` x ``w`` window: ``f(scene, inputs) -> (film, sums)``
        with the fine-grid transient (:meth:`_transient`) and the truth pass's per-pixel
        sums (:meth:`_truth_pass`), evaluated together.

        On the JIT variants it is a ``dr.freeze`` function, one per window size: traced
        on its first calls and replayed after, with the scene (sensor and laser poses,
        principal point offsets) and :meth:`_frame_inputs` (seeds, gate, camera, sun) as
        its inputs; everything else is fixed per renderer. A vertex write (parts moving
        relative to each other, a moving object) rebuilds the acceleration structure,
        which a recording does not follow (measured: replays re-record or go wrong): such
        a frame is traced, and the recordings are dropped and made again on the next
        frame that writes no vertices."""
        sid = self._sensor_ids[w]

        def window(scene, inputs):
            film = self._transient(sid, w, inputs)
            per_ray = self._truth_pass(sid, w, inputs)
            self._dr.eval(film, *per_ray)  # the signal and the truth rays in one launch
            n_s = self.grid_for_window(w) ** 2
            return film, [self._dr.block_sum(v, n_s) for v in per_ray]

        if traced or not (self._freeze and self._dr.is_jit_v(self.mi.Float)):
            return window
        if self._kernels_version != self._geometry_version:  # new vertices: trace this frame
            self._kernels.clear()
            self._kernels_version = self._geometry_version
            return window
        fn = self._kernels.get(w)
        if fn is None:
            # limit: each set of Mitsuba objects alive in the process (other renderers) is
            # its own recording; keep the last few
            fn = self._kernels[w] = self._dr.freeze(window, warn_after=4, limit=4)
        return fn

    def _transient(self, sid: str, w: int, inputs: dict):
        """The fine-grid transient of the ``w`` x ``w`` window sensor ``sid`` for the
        frame's ``inputs`` (:meth:`_frame_inputs`: seed, start OPL): a Dr.Jit
        Float ``(w * w * fine bins,)`` (pixel-major; not evaluated) holding, per pixel and
        fine OPL bin, the radiance of the paths whose OPL falls in it, summed over the bin
        and averaged over the pixel's samples (what mitransient's ``transient_hdr_film``
        holds, without its weight channel, steady image and develop pass).

        The paths are mitransient's ``transient_path`` (``render.max_depth``); its
        single-bounce case (``max_depth = 2``, the default) runs as
        :meth:`_single_bounce`, the same arithmetic on the same samples without the
        second intersection that the generic loop traces and discards."""
        mi, dr = self.mi, self._dr
        sensor = self._sensors[sid]
        spp = self.spp_for_window(w)
        kf = self._fine_bins
        with dr.suspend_grad():
            sampler = sensor.sampler().clone()
            sampler.set_sample_count(spp)
            sampler.set_samples_per_wavefront(spp)
            sampler.seed(inputs["seed"], w * w * spp)
            ray, weight, pos = self.integrator.sample_rays(self.scene, sensor, sampler)
            film = dr.zeros(mi.Float, w * w * kf)
            pixel = mi.UInt32(dr.floor(pos.y)) * w + mi.UInt32(dr.floor(pos.x))
            start_opl = inputs["start_opl"]
            ray_weight = weight[0]

            def add_transient(spec, distance, wavelengths, active, laser_x=None, laser_y=None):
                value = spec[0] * (1.0 / spp) * ray_weight
                t = (distance - start_opl) / self._fine_opl
                on = active & (t >= 0) & (t < kf) & (value != 0)
                dr.scatter_reduce(dr.ReduceOp.Add, film, value, pixel * kf + mi.UInt32(dr.floor(t)), on)

            if self.scenario.render.max_depth == 2:
                self._single_bounce(sampler, ray, add_transient)
            else:
                from mitransient.utils import β_init

                self.integrator.sample(mode=dr.ADMode.Primal, scene=self.scene, sampler=sampler, ray=ray,
                                       depth=mi.UInt32(0), β=β_init(sensor, ray), δL=None, δaovs=None,
                                       state_in=None, active=mi.Bool(True), add_transient=add_transient, pos=pos)
        return film

    def _single_bounce(self, sampler, ray, add_transient) -> None:
        """mitransient's ``transient_path`` at ``max_depth = 2`` for this scene: the camera
        ray's first hit, lit by the laser through a shadow ray (next-event estimation;
        the laser is a delta spot, so MIS weights are 1 and no BSDF-sampled ray can reach
        it; no surface emits). Same sampler dimensions in the same order as
        mitransient, hence the same contributions (tests/sim/test_render.py)."""
        mi, dr = self.mi, self._dr
        # what the diffuse BSDF and the laser need (the parts' reflectances are uniform,
        # so no UVs or their derivatives): the same bits as RayFlags.All, less work
        si = self.scene.ray_intersect(ray, ray_flags=mi.RayFlags.Minimal | mi.RayFlags.ShadingFrame, coherent=True)
        active = si.is_valid()
        bsdf = si.bsdf(ray)
        active &= mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        ds, em_weight = self.scene.sample_emitter_direction(si, sampler.next_2d(), True, active)
        active &= ds.pdf != 0.0
        value = bsdf.eval(mi.BSDFContext(), si, si.to_local(ds.d), active) * em_weight
        add_transient(value, si.t + ds.dist, ray.wavelengths, active)

    def _window_photons(self, film, w: int) -> np.ndarray:
        """(w, w, K) float32 signal photons per pulse from the evaluated fine-grid
        transient ``film`` of :meth:`_transient`: two-way transmission per fine bin
        (``exp(-sigma OPL)``, exact for any path), the pulse, the TDC bins, the gate."""
        x = np.asarray(film).reshape(w * w, self._fine_bins)
        out = np.zeros((w * w, self.n_bins), np.float32)
        rows = np.flatnonzero(x.any(axis=1))
        if len(rows):  # the same float64 arithmetic, cast once (empty pixels stay 0)
            y = self._fine_to_bins(x[rows].astype(np.float64) * self._t2_fine[None, :])
            y *= self.photons_per_exposure
            out[rows] = y
        return out.reshape(w, w, self.n_bins)

    def _truth_pass(self, sid: str, w: int, inputs: dict) -> list:
        """Per-ray values of the truth pass through the window sensor ``sid`` for the
        frame's ``inputs`` (:meth:`_frame_inputs`; Dr.Jit arrays, not evaluated; summed
        per pixel by :meth:`_window_kernels`, made maps by :meth:`_truth_maps`):
        g x g jittered rays per pixel (:meth:`grid_for_window`); the hit coverage, the
        coverage-weighted distance [m], the seen ambient radiance, and with objects and
        backscatter every surface's opacity and opacity-weighted distance.

        The rays are evaluated once (each block_sum would otherwise trace every ray
        again); the per-renderer constants enter as opaque values, so new poses, seeds or
        renderers compile nothing new."""
        mi, dr = self.mi, self._dr
        g = self.grid_for_window(w)
        with dr.suspend_grad():
            ray = self._truth_rays(sid, w, g, inputs["truth_seed"])
            si = self.scene.ray_intersect(ray, ray_flags=mi.RayFlags.Minimal, coherent=False)  # position, normal, shape
            hit = si.is_valid()
            rho = mi.Float(si.bsdf().eval_diffuse_reflectance(si, hit)[0])  # reflectance * opacity
            opacity, cover = self._hit_opacity(si, hit)
            dist, seen = self._seen_radiance(inputs, ray, si, hit, rho, opacity)
            per_ray = [cover, cover * dist, seen]
            if self.objects and self.backscatter_on:  # every surface hides the haze behind it
                per_ray += [opacity, opacity * dist]
        return per_ray

    def _truth_maps(self, sums: list, w: int):
        """Coverage (w, w), coverage-weighted range (w, w) [m] and seen ambient radiance
        (w, w) [W m^-2 sr^-1 nm^-1] (and with objects and backscatter, every surface's
        coverage and range) from the per-pixel sums of :meth:`_truth_pass`'s values."""
        n_s = self.grid_for_window(w) ** 2
        nh, sum_dist, sum_seen, *extra = (np.asarray(v, np.float64).reshape(w, w) for v in sums)
        with np.errstate(invalid="ignore", divide="ignore"):
            rng_map = np.where(nh > 0, sum_dist / nh, np.nan)
        coverage = (nh / n_s).astype(np.float32)
        radiance = sum_seen / n_s
        if not extra:
            return coverage, rng_map.astype(np.float32), radiance
        na, sum_any = extra
        with np.errstate(invalid="ignore", divide="ignore"):
            rng_any = np.where(na > 0, sum_any / na, np.nan)
        return coverage, rng_map.astype(np.float32), radiance, (na / n_s).astype(np.float32), rng_any.astype(np.float32)

    def _truth_rays(self, sid: str, w: int, g: int, seed):
        """Dr.Jit rays of the truth pass through the ``w`` x ``w`` window sensor ``sid``:
        ``g x g`` jittered-stratified rays per pixel, pixel-major (row, col, sub-row,
        sub-col), the jitter seeded by ``seed`` (opaque UInt64, :meth:`_frame_inputs`)."""
        mi, dr = self.mi, self._dr
        n_s = g * g
        sensor = self._sensors[sid]
        idx = dr.arange(mi.UInt32, w * w * n_s)  # pixel-major: (row, col, sub-row, sub-col)
        pix = idx // n_s
        sub = idx - pix * n_s
        iy = pix // w
        ix = pix - iy * w
        sy = sub // g
        sx = sub - sy * g
        pcg = mi.PCG32(size=w * w * n_s, initstate=seed, initseq=mi.UInt64(idx))
        jx, jy = pcg.next_float32(), pcg.next_float32()
        inv_g, inv_w = dr.opaque(mi.Float, 1.0 / g), dr.opaque(mi.Float, 1.0 / w)
        u = (mi.Float(ix) + (mi.Float(sx) + jx) * inv_g) * inv_w
        v = (mi.Float(iy) + (mi.Float(sy) + jy) * inv_g) * inv_w
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(u, v), mi.Point2f(0.5, 0.5))
        return ray

    def _hit_opacity(self, si, hit):
        """Opacity of the surface each truth ray hits (0 for a miss), and the coverage it
        adds: the opacity when the surface is the primary target's, else 0."""
        mi, dr = self.mi, self._dr
        opacity = mi.Float(1.0)
        for part, mesh in zip(self._all_parts, self._all_meshes):
            o = float(getattr(part, "opacity", 1.0))
            if o < 1.0:
                opacity = dr.select(si.shape == mi.ShapePtr(mesh), dr.opaque(mi.Float, o), opacity)
        opacity = dr.select(hit, opacity, 0.0)
        cover = opacity  # the truth counts the primary target's surfaces only
        if self.objects:
            mine = si.shape == mi.ShapePtr(self._meshes[0])
            for mesh in self._meshes[1:]:
                mine |= si.shape == mi.ShapePtr(mesh)
            cover = dr.select(mine, opacity, 0.0)
        return opacity, cover

    def _seen_radiance(self, inputs: dict, ray, si, hit, rho, opacity):
        """Distance from the sensor to each truth ray's hit [m] (0 for a miss) and the
        ambient radiance the ray sees [W m^-2 sr^-1 nm^-1]: the sky, or the target lit by
        the sky dome (and the sun) through the atmosphere with Koschmieder's airlight.
        The camera position, zenith and sun direction come in ``inputs``
        (:meth:`_frame_inputs`), in the frame the sensor was moved into."""
        mi, dr = self.mi, self._dr
        sun = self.sky.sun_irradiance > 0
        cam = inputs["camera_m"]
        dist = dr.select(hit, dr.norm(si.p - cam), 0.0)
        t = dr.exp(-dr.opaque(mi.Float, self.sigma_ext_per_m) * dist)  # Koschmieder airlight
        n = None
        if self.sky_distribution is None:
            l_sky = dr.opaque(mi.Float, self.sky.sky_radiance)
            l_tgt = rho * l_sky  # uniform dome over the sphere: rho / pi * (pi L_sky)
        else:  # CIE sky + ground (sim.sky), in the frame the sensor moved into (inv)
            ops = sky.drjit_ops()
            n = dr.select(dr.dot(si.n, ray.d) > 0, -si.n, si.n)  # normal towards the viewer
            dist_sky = self.sky_distribution.opaque(lambda v: dr.opaque(mi.Float, v))
            up, sun_v = inputs["up"], inputs["sun"]
            d_up = dr.dot(ray.d, up)
            hz = ray.d - d_up * up
            hz_n = dr.norm(hz)
            d_sun_hz = dr.select(hz_n > 0, dr.dot(hz, sun_v) / dr.maximum(hz_n, 1e-12), 0.0)
            l_sky = dist_sky.radiance(d_up, dr.dot(ray.d, sun_v), d_sun_hz, ops)
            l_tgt = rho / math.pi * dist_sky.tilted_irradiance(dr.clip(dr.dot(n, up), -1.0, 1.0), ops)
        if sun:
            if n is None:
                n = dr.select(dr.dot(si.n, ray.d) > 0, -si.n, si.n)  # normal towards the viewer
            s = inputs["sun"]
            cos_s = dr.maximum(dr.dot(n, s), 0.0)
            lit = hit & (cos_s > 0)
            shadowed = self.scene.ray_test(si.spawn_ray(s), lit)
            e_sun = dr.opaque(mi.Float, self.sky.sun_irradiance / math.pi)
            l_tgt += dr.select(lit & ~shadowed, rho * e_sun * cos_s, 0.0)
        # a translucent part lets (1 - opacity) of the sky behind it through
        seen = dr.select(hit, t * (l_tgt + (1 - opacity) * l_sky) + (1 - t) * l_sky, l_sky)
        return dist, seen
