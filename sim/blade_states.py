"""Blade-phase states of spinning propellers within one frame (docs/physics.md#spinning-propellers).

A Gm-APD pulse sees the blades at one angle. The blade pattern of a target whose rotors
all turn at ``rpm`` with two blades repeats every half revolution, ``T = 60 / (2 rpm)`` s
(the Elf 4's four rotors are phase-locked: same speed, fixed phase offsets, so their joint
pattern has the same period). A frame's M pulses at ``t_m = t_mid + (m - (M - 1) / 2) /
f_rep`` fall at phases ``phi_m = frac(t_m / T)``; the period is cut into J equal phase
states, state j is rendered at the time nearest ``t_mid`` whose phase is ``(j + u) / J``
(u in [0, 1) a per-frame grid offset) and pulse m sees the state nearest its phase. States
that no pulse falls into are dropped. :class:`SignalStates` carries the per-state photons to the detector.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BLADES_PER_ROTOR = 2


@dataclass(frozen=True)
class BladeSchedule:
    """Render times of the blade states and the state of each pulse of one frame.

    Attributes
    ----------
    times_s : (J,) float64
        Time [s] at which state j is rendered (its phase-bin centre, nearest the frame's
        mid-time).
    pulse_state : (M,) int64
        State index 0..J-1 of each pulse; every state has at least one pulse.
    """

    times_s: np.ndarray
    pulse_state: np.ndarray


@dataclass(frozen=True)
class SignalStates:
    """The detector's input of a frame whose pulses see different blade states.

    Attributes
    ----------
    signal_photons : (J, H, W, K) float32
        Signal photons per pulse per TDC bin of each state, before PDE and fill factor.
    background_rate_hz : (J, H, W) float32
        Background photons per second of each state, before PDE and fill factor.
    pulse_state : (M,) int64
        State of each pulse.
    """

    signal_photons: np.ndarray
    background_rate_hz: np.ndarray
    pulse_state: np.ndarray

    @property
    def pulses_per_state(self) -> np.ndarray:
        """(J,) int64: how many pulses of the frame see each state."""
        return np.bincount(self.pulse_state, minlength=self.signal_photons.shape[0])


def blade_period_s(target) -> float | None:
    """Period [s] of a target's blade pattern (half a revolution of its two-blade rotors),
    or None when it has no spinning rotor (no ``propeller_rpm`` in ``target.info``, or 0)."""
    rpm = float(target.info.get("propeller_rpm", 0.0) or 0.0)
    if rpm <= 0:
        return None
    return 60.0 / (BLADES_PER_ROTOR * rpm)


def blade_schedule(period_s: float | None, t_mid_s: float, pulses: int, repetition_hz: float,
                   n_states: int, offset: float = 0.5) -> BladeSchedule:
    """The :class:`BladeSchedule` of a frame of ``pulses`` pulses at ``repetition_hz``
    [Hz] centred on ``t_mid_s`` [s], with ``n_states`` phase states over ``period_s`` [s]
    (None: the blades do not move, one state at ``t_mid_s``).

    State j is rendered at phase ``(j + offset) / J`` and a pulse takes the state whose
    phase is nearest its own (within half a state's width). ``offset`` in [0, 1) shifts
    the phase grid; the frame simulator draws it per frame from the frame's seed, so that
    the grid's angles are not the same every frame (a blade narrower than the grid step is
    then sampled without bias over frames).
    """
    if int(n_states) < 1 or int(pulses) < 1:
        raise ValueError(f"n_states, pulses: must be >= 1, got {n_states!r}, {pulses!r}")
    if not 0.0 <= offset < 1.0:
        raise ValueError(f"offset: must be in [0, 1), got {offset!r}")
    if period_s is None:
        return BladeSchedule(np.array([float(t_mid_s)]), np.zeros(int(pulses), np.int64))
    j_n = int(n_states)
    t = t_mid_s + (np.arange(pulses) - (pulses - 1) / 2) / repetition_hz
    phase = np.mod(t / period_s, 1.0)
    state = np.mod(np.floor(phase * j_n - offset + 0.5).astype(np.int64), j_n)
    used = np.flatnonzero(np.bincount(state, minlength=j_n))
    remap = np.full(j_n, -1, np.int64)
    remap[used] = np.arange(used.size)
    d = (used + offset) / j_n - math.fmod(t_mid_s / period_s, 1.0)  # phase of each state from t_mid
    d -= np.round(d)  # the nearest such time: |d| <= 1/2
    return BladeSchedule(t_mid_s + d * period_s, remap[state])
