"""Simulating a scenario, open or closed loop: the place that knows both the simulator and
the trackers.

An open-loop scenario goes to :func:`sim.simulate`. A ``[servo]`` scenario's frames depend
on its in-loop tracker: :func:`loop_tracker` creates the one ``servo.tracker`` names, and
:func:`sim.closed_loop.simulate_closed_loop` runs the loop with it (a ``--resume`` replays
that tracker over the stored frames, bit for bit).
"""
from __future__ import annotations

import tracker
from sim.closed_loop import simulate_closed_loop
from sim.scenario import Scenario, ScenarioError
from sim.sequence import Sequence
from sim.simulate import simulate as simulate_open_loop


def check_loop_tracker(scn: Scenario) -> None:
    """Raise :class:`sim.ScenarioError` naming ``servo.tracker`` when ``scn`` has a
    ``[servo]`` whose tracker is not registered (``tracker.names()``)."""
    if scn.servo is not None and scn.servo.tracker not in tracker.names():
        raise ScenarioError(f"{scn.name}: servo.tracker: unknown tracker {scn.servo.tracker!r}; "
                            f"known: {', '.join(tracker.names())}")


def loop_tracker(scn: Scenario):
    """A fresh in-loop tracker of the ``[servo]`` scenario ``scn`` (``servo.tracker``).

    Raises
    ------
    sim.ScenarioError
        The name is not a registered tracker (the field named).
    """
    if scn.servo is None:
        raise ValueError(f"{scn.name}: servo: the scenario has no [servo] section")
    check_loop_tracker(scn)
    return tracker.create(scn.servo.tracker)


def simulate(scn: Scenario, out, *, frames: int | None = None, seed: int | None = None,
             workers: int | None = None, scheduler: str | None = None, resume: bool = False,
             force: bool = False, progress: bool = True, client=None) -> Sequence:
    """:func:`sim.simulate` (same parameters) for an open-loop scenario; a ``[servo]`` one
    is simulated in closed loop with :func:`loop_tracker`'s tracker. The tracker name is
    checked before anything is written."""
    if scn.servo is None:
        return simulate_open_loop(scn, out, frames=frames, seed=seed, workers=workers, scheduler=scheduler,
                                  resume=resume, force=force, progress=progress, client=client)
    return simulate_closed_loop(scn, out, loop_tracker(scn), frames=frames, seed=seed, workers=workers,
                                scheduler=scheduler, client=client, resume=resume, force=force,
                                progress=progress)
