"""Datasets: N sequences drawn from distributions over scenes, targets, flights, weather,
light and sensor settings (a seeded TOML spec), written resumably with a dataset card.

Spec (TOML)::

    name = "mixed-lss"
    sequences = 12           # N
    frames = 50              # frames per sequence
    seed = 0                 # seeds the draws; sequence k gets run.seed = seed * 1000 + k
    scenes = ["elf4_hover_100m", "elf4_turn_left"]   # base scenes, drawn uniformly

    [draw]                   # dotted scenario field = distribution
    "atmosphere.visibility_km" = { uniform = [3.0, 20.0] }
    "atmosphere.illuminance_lux" = { loguniform = [500.0, 50000.0] }
    "target.model" = { choice = ["elf4", "fixed-wing", "bird", "balloon"] }
    "detector.pulses_per_frame" = { integers = [100, 400] }

Distributions: ``uniform = [lo, hi]``, ``loguniform = [lo, hi]``, ``normal = [mean,
sd]``, ``integers = [lo, hi]`` (inclusive), ``choice = [...]``, ``value = x`` (fixed).
Draw k uses ``numpy.random.default_rng([seed, k])`` in the sorted order of the fields,
so adding sequences never changes earlier ones. Every drawn scenario is validated
before anything is written; a bad spec names its field.
"""
from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from . import catalog, execution
from .closed_loop import simulate_closed_loop
from .safe_output import (OutputError, WriterLock, check_replaceable, is_empty_dir, marker_kind, pending_path,
                          remove_stale, swap_dirs, write_marker)
from .scenario import Scenario, ScenarioError, with_overrides
from .simulate import simulate
from .store import StoreError, read_meta
from .summary import summary

_DISTS = ("uniform", "loguniform", "normal", "integers", "choice", "value")
_SPEC_KEYS = {"name", "description", "sequences", "frames", "seed", "scenes", "draw"}


def load_spec(path) -> dict:
    """Parse and check a dataset spec; ScenarioError naming the field on any problem."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: dataset spec does not exist")
    try:
        spec = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: TOML syntax error: {exc}") from None
    where = str(path)
    unknown = set(spec) - _SPEC_KEYS
    if unknown:
        raise ScenarioError(f"{where}: {sorted(unknown)[0]}: unknown key")
    for key in ("sequences", "frames"):
        v = spec.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ScenarioError(f"{where}: {key}: must be an int >= 1, got {v!r}")
    seed = spec.setdefault("seed", 0)
    if not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{where}: seed: must be a non-negative int, got {seed!r}")
    scenes = spec.get("scenes")
    if not isinstance(scenes, list) or not scenes:
        raise ScenarioError(f"{where}: scenes: must be a non-empty list of scene names")
    for s in scenes:
        catalog.scene_path(s)
    spec.setdefault("name", path.stem)
    spec.setdefault("draw", {})
    for field, dist in spec["draw"].items():
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in _DISTS:
            raise ScenarioError(f"{where}: draw.{field}: must be one of {{{', '.join(_DISTS)} = ...}}, got {dist!r}")
        kind, arg = next(iter(dist.items()))
        if kind in ("uniform", "loguniform", "normal", "integers"):
            if not (isinstance(arg, list) and len(arg) == 2 and all(isinstance(a, (int, float)) for a in arg)):
                raise ScenarioError(f"{where}: draw.{field}.{kind}: must be [a, b], got {arg!r}")
            if kind != "normal" and arg[1] < arg[0]:
                raise ScenarioError(f"{where}: draw.{field}.{kind}: upper bound {arg[1]} below lower bound {arg[0]}")
            if kind == "loguniform" and arg[0] <= 0:
                raise ScenarioError(f"{where}: draw.{field}.loguniform: bounds must be > 0, got {arg!r}")
        if kind == "choice" and (not isinstance(arg, list) or not arg):
            raise ScenarioError(f"{where}: draw.{field}.choice: must be a non-empty list, got {arg!r}")
    return spec


def _draw_value(rng: np.random.Generator, kind: str, arg):
    if kind == "value":
        return arg
    if kind == "uniform":
        return float(rng.uniform(arg[0], arg[1]))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]))))
    if kind == "normal":
        return float(rng.normal(arg[0], arg[1]))
    if kind == "integers":
        return int(rng.integers(int(arg[0]), int(arg[1]) + 1))
    return arg[int(rng.integers(len(arg)))]


def draw(spec: dict) -> list[tuple[str, dict, Scenario]]:
    """The N drawn sequences: (sequence name, drawn values, validated scenario)."""
    out = []
    for k in range(spec["sequences"]):
        rng = np.random.default_rng([spec["seed"], k])
        scene = spec["scenes"][int(rng.integers(len(spec["scenes"])))]
        values = {f: _draw_value(rng, *next(iter(d.items()))) for f, d in sorted(spec["draw"].items())}
        name = f"seq_{k:04d}"
        base = catalog.load(scene)
        over = {**values, "run.frames": spec["frames"], "run.seed": spec["seed"] * 1000 + k, "name": name}
        try:
            scn = with_overrides(base, **over)
        except ScenarioError as exc:
            raise ScenarioError(f"dataset {spec['name']}, sequence {k} (scene {scene}, drawn {values}): {exc}") from None
        out.append((name, {"scene": scene, **values}, scn))
    return out


def make_dataset(spec_path, out, *, loop_tracker=None, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False, force: bool = False,
                 progress: bool = True) -> dict:
    """Simulate every sequence of the spec into ``out/<seq_k>`` and write the dataset card
    (``out/dataset.json`` and ``out/dataset.md``). Returns the card.

    Finished sequences are kept on ``resume``; a partial one is resumed. Without
    ``resume`` or ``force`` an existing ``out`` is an error.

    ``force`` replaces only a dataset gmapd wrote (its ``.gmapd`` marker,
    :mod:`sim.safe_output`), and atomically: the new dataset is written beside it
    (``PARENT/.NAME.gmapd-new``) and swapped in once its card is written, so a run killed
    on the way leaves the old dataset whole; ``resume`` then finishes that replacement.
    One writer per dataset (a lock the kernel drops when the process dies).

    Parameters
    ----------
    loop_tracker : callable (Scenario) -> tracker
        A fresh in-loop tracker for a ``[servo]`` sequence (the closed loop,
        :func:`sim.closed_loop.simulate_closed_loop`); the application passes
        :func:`benchmarks.simulation.loop_tracker`. Needed only when a drawn sequence has a
        ``[servo]``; it is called for each such sequence before anything is written, so a
        bad tracker name fails first.

    Raises
    ------
    ValueError
        ``workers`` or ``scheduler`` with a ``[servo]`` (closed-loop) scene among the
        drawn sequences, or such a scene and no ``loop_tracker``, before anything is
        written (such a sequence runs in-process).
    sim.safe_output.OutputError
        ``out`` exists and is not a dataset of gmapd (``force``, ``resume``), or another
        process is writing it; nothing is touched then.
    """
    spec = load_spec(spec_path)
    drawn = draw(spec)  # validates every scenario before anything is written
    trackers = {}  # sequence name -> the in-loop tracker of a closed-loop sequence
    for k, (name, values, scn) in enumerate(drawn):
        if scn.loop_tracker is None:
            continue
        if workers or scheduler:  # a closed-loop sequence cannot run on Dask: say so before writing any
            raise ValueError(f"dataset {spec['name']}, sequence {k} (scene {values['scene']}): servo: a closed-loop "
                             f"scene runs in order in one process (each frame's pointing depends on the tracker's "
                             f"output on the frames before it); drop --workers/--scheduler")
        if loop_tracker is None:
            raise ValueError(f"dataset {spec['name']}, sequence {k} (scene {values['scene']}): servo: a closed-loop "
                             f"scene needs its in-loop tracker (loop_tracker)")
        trackers[name] = loop_tracker(scn)
    out = Path(out)
    locks: list[WriterLock] = []
    try:
        target = _open_target(out, locks, resume=resume, force=force)
        card = _write(spec, drawn, trackers, target, workers=workers, scheduler=scheduler, progress=progress)
        if target != out:  # a --force replacement, complete: put it in place (the old one goes)
            swap_dirs(target, out)
    finally:
        for lock in locks:
            lock.release()
    return card


def _open_target(out: Path, locks: list, *, resume: bool, force: bool) -> Path:
    """Where the dataset is written: ``out`` itself, or beside it
    (:func:`sim.safe_output.pending_path`) when ``force`` replaces an existing dataset or
    ``resume`` continues such a replacement. The locks of ``out`` and of that directory
    are appended to ``locks``, held. Refuses (OutputError) anything at ``out`` that is
    not a dataset of gmapd, before anything is written."""
    if force or resume:
        check_replaceable(out, "dataset")  # a file, a user's folder, a store: refused, untouched
    occupied = out.exists() and not is_empty_dir(out)
    pend = pending_path(out)
    if occupied and not (resume or force):
        raise StoreError(f"{out}: already exists; pass --resume to continue it or --force to overwrite it")
    if occupied:
        locks.append(WriterLock(out).acquire())  # one writer: a second one stops here, naming the first
    if force:
        remove_stale(pend, "dataset")  # a replacement left by an earlier killed --force: ours, start again
    if force and occupied:
        target = pend
    elif resume and occupied and marker_kind(pend) == "dataset":
        target = pend  # an interrupted --force replacement: finish it
    else:
        target = out
    target.mkdir(parents=True, exist_ok=True)
    if target != out or not occupied:
        locks.append(WriterLock(target).acquire())
    if not is_empty_dir(target) and marker_kind(target) != "dataset":  # made meanwhile by another process
        raise OutputError(f"--out: {target} is not a dataset of gmapd; refusing to write into it")
    write_marker(target, "dataset")
    return target


def _write(spec: dict, drawn, trackers: dict, out: Path, *, workers, scheduler, progress: bool) -> dict:
    """Simulate (or resume) every drawn sequence into ``out``, then write the card."""
    entries = []
    with execution.dask_client(workers=workers, scheduler=scheduler) as client:
        for name, values, scn in drawn:
            path = out / name
            done = False
            if path.exists():
                try:
                    done = read_meta(path).get("status") == "complete"
                except StoreError:
                    done = False
            if not done and scn.loop_tracker is not None:
                simulate_closed_loop(scn, path, trackers[name], resume=path.exists(), progress=progress)
            elif not done:
                simulate(scn, path, resume=path.exists(), progress=progress, client=client)
            info = summary(path)
            fr = info["frames"]
            sig = np.array([f["signal_photons_total"] for f in fr])
            rng_m = np.array([f["true_range_m"] for f in fr])
            entries.append({"name": name, "drawn": values, "seed": scn.run.seed, "frames": len(fr),
                            "range_m": [float(rng_m.min()), float(rng_m.max())],
                            "visible_fraction": float(np.mean([f["visible"] for f in fr])),
                            "signal_pe_per_pulse": {"mean": float(sig.mean()), "min": float(sig.min()), "max": float(sig.max())},
                            "background_pe_per_gate_per_pixel": float(np.mean([f["background_pe_total"] for f in fr]) / scn.sensor.pixels**2),
                            "problems": len(info["problems"])})
    card = {"name": spec["name"], "description": spec.get("description", ""), "spec": spec,
            "sequences": entries}
    for fname, text in (("dataset.json", json.dumps(card, indent=1, default=str)), ("dataset.md", render_card(card))):
        tmp = out / f"{fname}.tmp"
        tmp.write_text(text)
        tmp.replace(out / fname)
    return card


def render_card(card: dict) -> str:
    """Markdown dataset card: what was drawn, ranges, photon statistics."""
    lines = [f"# Dataset {card['name']}", "", card.get("description", ""), "",
             f"{len(card['sequences'])} sequences of {card['spec']['frames']} frames, spec seed {card['spec']['seed']}.", "",
             "## Distributions", ""]
    for f, d in sorted(card["spec"]["draw"].items()):
        lines.append(f"- `{f}`: {d}")
    lines += ["", "## Sequences", "",
              "| sequence | scene | drawn | range [m] | visible | signal PE/pulse (mean) | background PE/gate/px |",
              "|---|---|---|---|---|---|---|"]
    for e in card["sequences"]:
        drawn = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in e["drawn"].items() if k != "scene")
        lines.append(f"| {e['name']} | {e['drawn']['scene']} | {drawn} | {e['range_m'][0]:.0f}-{e['range_m'][1]:.0f} | "
                     f"{100 * e['visible_fraction']:.0f} % | {e['signal_pe_per_pulse']['mean']:.3g} | "
                     f"{e['background_pe_per_gate_per_pixel']:.3g} |")
    return "\n".join(lines) + "\n"
