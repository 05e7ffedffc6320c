"""``range-gated``: a tracker that uses the Gm-APD histogram the paper's tracker throws away.

The paper's tracker (``improved-meanshift``) works on the intensity image, the detections
per pixel summed over the whole range gate. At long range the gate-integrated background
(~1 event per pulse and pixel in daylight) buries a target that returns a few photons per
frame. Every return also has a *time*, and the target's photons sit in a few TDC bins at
its range while the background spreads over all K. This tracker keeps only the bins near
the target's predicted range, filters in (x, y, range), accumulates weak evidence over
frames and tests it against the Poisson background before it says "target".

Per frame, with a usable histogram (``frame.histogram`` (H, W, K), ``pulses`` M,
``gate_start_m``, ``bin_width_m`` of the :class:`tracker.base.SensorFrame` contract; see
*Fallback*):

1. **Prediction**: constant-velocity filter in (x, y, R): :class:`tracker.kalman.ConstantVelocityKF`
   for the image position [px, px/frame] and :class:`RangeFilter` for the range [m,
   m/frame]. Azimuth and elevation are kept in pixel units (one pixel = ``ifov_deg``; the
   small-angle map is linear over the 1.8 deg field), so the filter is one 6-state
   constant-velocity filter whose process and measurement noise are block-diagonal per
   axis, run as its independent blocks.
2. **Range gate**: in an aperture around the predicted position (the last target extent
   plus 1 px, at least 3 x 3 px) the photon counts of the aperture pixels are summed per
   bin, the background per bin is ``h_b * r_k * A_k`` (``A_k`` the armed-pulse exposure of
   bin k, ``sum_pixels (M - detections before k)``; ``r_k`` the frame's relative
   background hazard per bin, common to all pixels, :func:`background_profile`; ``h_b``
   the pixel's hazard level from its counts outside the search interval, as
   :func:`sim.reconstruct.detect_returns` does: exact under pile-up), and the window of
   ``2 g + 1`` bins (``g = gate_halfwidth_m``) with the most significant excess within
   ``max(range_search_m, 3 sigma_R)`` of the predicted range becomes the gate when that
   excess is significant (Poisson test, ``alpha`` over the candidate windows); otherwise
   the gate stays at the predicted range. The range *measurement* comes after the
   detection (step 6): the excess-weighted mean bin of the detected region's profile
   within the gate, whenever the target was detected in it (that detection is the
   significance test; on a weak target the profile's own test rarely passes, and a filter
   fed only by it drifts off in range), with std ``range_measurement_noise_m`` after a
   detection by the current frame alone and ``gate_halfwidth_m / sqrt(3)`` (a uniform
   position in the gate) after one that needed the accumulation.
3. **Gated image**: per pixel of an observation window around the prediction, the counts
   ``G`` in the gate and the expected background ``mu0 = h_b sum_gate r_k A_k``, with
   ``h_b`` from the pixel's own counts outside the gate and a guard band (``guard_m``)
   around it. Why ``r_k``: crosstalk (a neighbour's detection fires the pixel in the same
   pulse, and the neighbours run out of armed pulses along the gate) makes the background
   hazard fall by ~5 % across the simulator's 400-bin gate at 1 event per gate; a flat
   model then sees an excess at the start of the gate, false alarms on the real
   ``elf4_long_range`` frames that the profile removes. Both
   are linear in the histogram and are one matrix product (:func:`gate_maps`). ``G``
   against ``mu0`` is the "gated intensity": background reduced by ~K / (2 g + 1) (20x for
   the default 400-bin gate).
4. **Accumulation** (track-before-detect in spirit): ``S = lambda * shift(S, v) + G``,
   ``B = lambda * shift(B, v) + mu0`` with ``lambda = decay`` and ``v`` the filter's
   velocity (bilinear shift, :func:`cv2.warpAffine`): the evidence is summed along the
   predicted motion. ``decay = 0`` disables it.
   *Effective counts*: ``S`` is a weighted sum of Poisson counts and ``B`` an estimate
   (the hazard comes from a finite number ``c_out`` of counts outside the gate, relative
   variance ``1 / (c_out + 1)``), so ``S - B`` has variance ``D + V`` with
   ``D = sum lambda^2j mu0_j`` and ``V = sum lambda^2j mu0_j^2 / (c_out,j + 1)``. The
   scale ``f = B / (D + V)`` makes ``f S`` an "effective" Poisson count of mean ``f B``
   (variance equal to the mean, :func:`effective_counts`), which the tests below use:
   ``f = 1`` for one frame with a well-known background, ``(1 + lambda)`` in the
   accumulated steady state, and ~0 on a hot pixel that fires early on every pulse and
   leaves no counts outside the gate to estimate its background from.
5. **Detection test**: in a search window around the prediction (``search_radius_px``,
   or 3 sigma of the predicted position, or the target's half extent + 2 px, at most
   ``max_search_px``), the most significant pixel and 3 x 3 sum of effective counts,
   ``p = P(Poisson(f B) >= f S)`` (regularised incomplete gamma), is a detection when
   ``p`` times the number of tests (2 scales x window pixels x range candidates) is below
   ``alpha``. The current frame alone is tested first; if it fails, the accumulated maps
   are (so a strong target uses no accumulation and has no lag). Before the accumulated
   test a consistency check resets the accumulation when the current frame's aperture
   counts are too few for the target strength the track has seen (``P(Poisson(mu0 + s/2)
   <= c) < alpha``): a bright target that has vanished leaves no stale evidence behind.
6. **Measurement**: the region is the 8-connected component of pixels whose per-pixel
   score (signed root of the Poisson likelihood ratio, ~N(0, 1) for background) exceeds
   ``k`` next to the detection (or the detection's best pixel alone). When the target spans
   ``min_resolved_px`` pixels or more (*resolved*), **Mean-Shift** on the positive gated
   excess (:func:`tracker.meanshift.mean_shift`, from the prediction, bandwidth half the
   last box + ``pad_px``) picks the component, and the target is measured as
   ``improved-meanshift`` measures it, on the intensity image: the strongest significant
   intensity region touching the window at the gated centroid, its weighted centroid
   (paper Eq. 9) and the Canny + PCA rectangle
   (:meth:`tracker.improved_meanshift.ImprovedMeanShift.rectangle`); the reported centre
   is this measurement. (Choice, measured: on ``elf4_hover_100m`` the excess-weighted
   centroid of the whole gated region, which also holds the faint arms and propellers
   that the intensity threshold leaves out, is 0.9 px from the reference centre against
   0.5 px for Eq. 9 on the intensity region.) When the intensity holds no significant
   region overlapping the gated one, the gated excess is measured the same way (its
   centroid and rectangle). Unresolved, the centroid is taken over the
   region grown by one pixel (sub-pixel position of a target smaller than a pixel), the
   box is the region's pixel extent, and the reported centre is the filter's estimate
   after the update (it averages the noisy centroids). A measurement whose Mahalanobis
   distance to the prediction exceeds ``gate_chi2`` is not used.
7. **Size**: Eq. 28 (:func:`tracker.size.size_from_extent`) with the box sides and the
   filtered range ``L`` from the histogram (not the per-pixel range image, which is NaN on
   a weak target).
8. **Coasting and loss**: without a detection the track coasts on the prediction (box of
   the last extent, ``score`` 0) for up to ``max_misses`` frames (``max_misses_unresolved`` for a sub-pixel target); then, or when the
   prediction leaves the image, it is lost and the whole frame is searched again in the
   same frame.

**Acquisition / re-acquisition** (no box needed): a search over the whole frame and the
whole gate. The histogram is summed in blocks of ``g`` bins; windows of two blocks
(~ the gate) at every block, with per-pixel background from the counts outside a guard
band around each window, are tested at 1 x 1 and 3 x 3 pixels, on the current frame and
on an exponentially weighted (``decay``) stationary accumulation of the search cubes
(realigned in range when ``gate_start_m`` moves), with the look-elsewhere factor of all
(pixel, window, scale, map) tests. The most significant cell, if below ``alpha``, gives
the range (refined as in step 2) and the first position (step 6); the filters start
there with zero velocity. ``init(frame, box)`` restricts the first search to the box's
pixels (manual start); later searches cover the whole frame.

**Fallback**: a frame without a usable histogram (none; not (H, W, K) with enough bins
for a gate, a guard band and background on both sides; not summing to the intensity
image; no ``pulses``, ``gate_start_m`` or ``bin_width_m``) is handed to an internal
:class:`~tracker.improved_meanshift.ImprovedMeanShift`, whose state is reported unchanged:
on intensity-only frames this tracker *is* ``improved-meanshift``. Its detections also
update the position filter, so a mixed sequence keeps one track.

``score``: ``1 - p * n_tests`` of the detection (the look-elsewhere-corrected p-value;
above ``1 - alpha`` for every detection), 0 while coasting or lost.

Robustness: an empty frame, an all-noise frame (no false alarm in seeded noise histograms,
tests/tracker/test_range_gated.py), NaN ranges, saturated or dead pixels, inconsistent
histograms: lost or fallback, never an exception.

Modules, one concept each: :mod:`~tracker.range_gated.gating` (the histogram, its
background profile, the gated maps, the range search), :mod:`~tracker.range_gated.poisson`
(the significance tests), :mod:`~tracker.range_gated.accumulation` (track-before-detect
maps, effective counts), :mod:`~tracker.range_gated.detection` (detection test and region
measurement), :mod:`~tracker.range_gated.search` (acquisition over the whole frame and
gate), :mod:`~tracker.range_gated.filter` (the (x, y, R) constant-velocity filter),
:mod:`~tracker.range_gated.windows` (pixel windows) and
:mod:`~tracker.range_gated.tracker` (:class:`RangeGatedTracker`, registered as
``range-gated``, which composes them).
"""
from .accumulation import AccumulatedMaps, effective_counts
from .filter import RangeFilter
from .gating import GatedHistogram, background_profile, gate_maps, range_search
from .poisson import best_cell, poisson_sf, poisson_z
from .tracker import RangeGatedTracker

__all__ = ["RangeGatedTracker", "RangeFilter", "GatedHistogram", "gate_maps", "background_profile",
           "range_search", "AccumulatedMaps", "effective_counts", "best_cell", "poisson_z", "poisson_sf"]
