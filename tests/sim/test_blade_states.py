"""Spinning propellers seen pulse by pulse (sim/blade_states.py, propeller_model =
"mixture"; docs/physics.md#spinning-propellers): the phase schedule, and on the rendered
Elf 4 at 51 m that averaging the blades before the detector overstates the detections on
the propeller pixels once they saturate. The detector's state sampling against a per-pulse
reference is in test_detector.py."""
import numpy as np
import pytest

from sim.blade_states import SignalStates, blade_period_s, blade_schedule
from sim.scenario import ScenarioError, load_scenario
from sim import targets

HOVER = "scenes/elf4_hover_100m.toml"


@pytest.mark.parametrize("offset", [0.0, 0.3, 0.5, 0.99])
def test_schedule_gives_each_pulse_the_nearest_state(offset):
    period, m, f_rep, j_n = 60 / (2 * 5500.0), 200, 20_000.0, 16
    t_mid = 0.1234
    s = blade_schedule(period, t_mid, m, f_rep, j_n, offset)
    t = t_mid + (np.arange(m) - (m - 1) / 2) / f_rep
    d = np.mod((t - s.times_s[s.pulse_state]) / period + 0.5, 1.0) - 0.5  # phase error of each pulse
    assert np.abs(d).max() <= 0.5 / j_n + 1e-9
    assert np.all(np.abs(s.times_s - t_mid) <= period / 2 + 1e-12)
    assert np.all(np.bincount(s.pulse_state) > 0) and s.times_s.size == j_n  # 1.8 periods: every state used
    phases = np.mod(s.times_s / period * j_n - offset, 1.0)
    assert np.all(np.minimum(phases, 1 - phases) < 1e-6)  # rendered on the grid (j + offset) / J


def test_schedule_without_spin_is_one_state():
    s = blade_schedule(None, 0.5, 200, 20_000.0, 16)
    assert s.times_s.tolist() == [0.5] and not s.pulse_state.any()
    assert blade_period_s(targets.create("elf4", propeller_rpm=0.0)) is None
    assert blade_period_s(targets.create("plate")) is None
    assert blade_period_s(targets.create("elf4")) == pytest.approx(60 / (2 * 5500.0))
    with pytest.raises(ValueError, match="offset"):
        blade_schedule(1e-3, 0.0, 10, 1e4, 4, 1.0)


def test_propeller_model_field_is_checked():
    with pytest.raises(ScenarioError, match="propeller_model"):
        load_scenario(HOVER, **{"target.propeller_model": "average"})
    with pytest.raises(ScenarioError, match="propeller_states"):
        load_scenario(HOVER, **{"target.propeller_states": 0})
    # the default leaves the scenario's dump (a store's fingerprint) as it was
    assert "propeller_model" not in load_scenario(HOVER).model_dump()["target"]


@pytest.fixture(scope="module")
def hover_51m():
    """Frame 0 of the hover scene (51 m, side view) rendered both ways at 10 W peak:
    (time-averaged RenderResult, mixture RenderResult, detector)."""
    from sim.pipeline import FrameSimulator

    avg = FrameSimulator(load_scenario(HOVER))
    mix = FrameSimulator(load_scenario(HOVER, **{"target.propeller_model": "mixture", "target.propeller_states": 8}))
    return avg.render(0).result, mix.render(0).result, mix.detector


def test_mixture_at_51m_agrees_at_low_flux_and_time_average_overstates_at_high_flux(hover_51m):
    """Detections per frame expected on the propeller pixels (whose signal changes by more
    than a factor 2 with the blade angle), above those of the background alone: at 1/10 of
    53 nJ the law of the states' mean flux is the mixture's to first order; at 1 uJ (x 18.8)
    the mean flux overstates them, and the time-averaged disc (whose rim is uniformly
    opaque out to the tips) more so."""
    avg, mix, det = hover_51m
    st = mix.states
    tot = st.signal_photons.astype(np.float64).sum(-1)
    prop = (tot.min(0) < 0.5 * tot.max(0)) & (tot.max(0) > 0)
    assert prop.sum() >= 20  # the rotors' rims above the body and beyond its ends
    m = det.pulses
    bg = m * (1 - det.first_detection_law(0 * mix.signal_photons, mix.background_rate_hz)[1])[prop].sum()

    def detections(scale):
        scaled = SignalStates((st.signal_photons * scale).astype(np.float32), st.background_rate_hz, st.pulse_state)
        mixture = m * (1 - det.states_law(scaled)[1])[prop].sum()
        mean_flux = m * (1 - det.first_detection_law(mix.signal_photons * scale, mix.background_rate_hz)[1])[prop].sum()
        disc = m * (1 - det.first_detection_law(avg.signal_photons * scale, avg.background_rate_hz)[1])[prop].sum()
        return mixture - bg, mean_flux - bg, disc - bg

    low, high = detections(0.1), detections(1e-6 / 53.2e-9)
    assert low[0] > 0 and abs(low[1] / low[0] - 1) < 0.05
    assert high[1] > 1.1 * high[0]
    assert high[2] > 1.4 * high[0]
    # the mean over the states is the frame's mean flux, and its truth is the time average
    w = st.pulses_per_state / m
    assert np.allclose(np.tensordot(w, st.signal_photons.astype(np.float64), 1), mix.signal_photons, rtol=1e-5, atol=1e-9)
    assert mix.truth.visible and np.allclose(mix.truth.corners_px, avg.truth.corners_px, atol=0.05)
