"""The benchmark job (``gmapd bench``, :func:`benchmarks.run`): a suite's sequence stores
(simulated when missing), every tracker on each (:func:`benchmarks.harness.evaluate`),
outside trackers' results (:mod:`benchmarks.importer`), the leaderboard, its plots and
the HTML report.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence as SequenceT

from sim import catalog
from sim.scenario import with_overrides
from sim.simulate import store_record
from sim.store import StoreError, read_meta
from sim.truth_boxes import DEFAULT_TRUTH, check_truth

from . import leaderboard, metrics
from . import plots as plots_mod
from . import harness
from .harness import RunLog, SequenceData, evaluate, load_sequence, outside_spec, resolve_trackers
from .importer import check_import_dir, import_results
from .report import write_report
from .simulation import simulate as simulate_scenario

def sequence_id(scene: str, seed: int) -> str:
    """Store / result name of a suite entry: ``<scene>-s<seed>`` (``/`` becomes ``__``)."""
    return f"{scene.replace('/', '__')}-s{seed}"


def suite_stores(suite: str, data_dir, *, seeds: SequenceT[int] | None = None,
                 frames: int | None = None, simulate: bool = True,
                 progress: bool = True) -> list[tuple[str, Path]]:
    """``(sequence id, store path)`` of every (scene, seed) of a suite, simulating any
    store that is missing or partial into ``data_dir/<id>``.

    Raises
    ------
    sim.ScenarioError
        Unknown suite or scene.
    sim.store.StoreError
        A store exists at the path but was made from another scenario, seed or frame count.
    """
    entries = catalog.load_suite(suite)["entries"]
    out = []
    for e in entries:
        scn = catalog.load(e["scene"])
        n = frames if frames is not None else e["frames"]
        for seed in (list(seeds) if seeds is not None else e["seeds"]):
            over = {"run.seed": int(seed)}
            if n is not None:
                over["run.frames"] = int(n)
            s = with_overrides(scn, **over)
            sid = sequence_id(e["scene"], int(seed))
            path = Path(data_dir) / sid
            want = store_record(s)["fingerprint"]
            ok = False
            if path.exists():
                try:
                    meta = read_meta(path)
                except StoreError:
                    meta = None
                if meta is not None and meta.get("fingerprint") != want:
                    raise StoreError(f"{path}: holds a different sequence than suite {suite!r} "
                                     f"asks for ({e['scene']}, seed {seed}, frames {s.run.frames}); "
                                     f"delete it or choose another --data directory")
                ok = meta is not None and meta.get("status") == "complete"
            if not ok:
                if not simulate:
                    raise StoreError(f"{path}: sequence is missing; run without simulate=False")
                simulate_scenario(s, path, resume=path.exists(), progress=progress)
            out.append((sid, path))
    return out


@dataclass
class BenchResult:
    """What :func:`run` produced."""

    out: Path
    log: RunLog
    board: dict
    files: dict[str, Path]

    @property
    def ran(self):
        return self.log.ran

    @property
    def skipped(self):
        return self.log.skipped


def run(suite: str | None = "default", trackers=None, out="gmapd-out", *,
        seeds: SequenceT[int] | None = None, frames: int | None = None,
        sequences: SequenceT | None = None, data=None, import_dir=None,
        tracker_modules: SequenceT[str] | None = None, force: bool = False,
        plots: bool = True, report: bool = True, progress: bool = True, console=None,
        wide: bool = False, truth: str = DEFAULT_TRUTH, rank_by: str | None = None,
        boxes: str = "rotated", jobs: int | None = None, cache_dir=None) -> BenchResult:
    """Benchmark trackers on a suite and write the leaderboard, plots and report.

    Parameters
    ----------
    suite : name of ``scenes/suites/<suite>.toml`` (``default``, ``paper``, ``long-range``);
        ignored when ``sequences`` is given.
    trackers : names (``tracker.names()`` plus ``"oracle"``), ``(name, factory)`` pairs or
        :class:`TrackerSpec`; None = every registered tracker.
    out : output directory: ``results/``, ``leaderboard.{md,csv,json}``,
        ``attributes.csv``, ``plots/*.png``, ``report.html``.
    seeds : override the suite's seeds for every entry.
    frames : override the suite's frame counts.
    sequences : store paths to benchmark instead of a suite (their directory name is the
        sequence id).
    data : where suite stores live / are simulated (default ``out/sequences``).
    import_dir : results of outside trackers in OTB or GOT-10k layout, ranked with the
        built-in ones (see :mod:`benchmarks.importer`).
    tracker_modules : outside GOT-10k trackers ``"package.module:Class"`` to run as well
        (:func:`benchmarks.harness.outside_spec`); a suite's ``tracker_module`` list is
        added to them.
    force : run every (tracker, sequence) pair, whatever the cache holds.
    plots, report : write the PNG figures and the HTML report.
    progress : progress lines on stderr and the leaderboard printed on stdout.
    wide : print every leaderboard column (default: the ones that fit 100 columns).
    truth : the truth box scored against and handed as the first box (``body``,
        ``deployed``, ``imaged``; :mod:`sim.truth_boxes`).
    rank_by : rank by this leaderboard column first (:func:`benchmarks.leaderboard.rank_columns`).
    boxes : box convention, ``rotated`` or ``axis-aligned`` (:data:`benchmarks.metrics.BOX_CONVENTIONS`).
    jobs : worker processes for the (sequence, tracker) pairs (None: the usable cores; 1:
        in this process; :func:`benchmarks.harness.evaluate`). The results are the same
        whatever ``jobs``; only the times differ.
    cache_dir : a results cache shared between outputs (default: ``out/results`` is the
        cache: a pair whose sealed result matches the store's content, the tracker's name,
        parameters and code version and the truth box is not run again).

    Returns
    -------
    BenchResult
    """
    check_truth(truth)
    metrics.check_box_convention(boxes)
    jobs = harness.check_jobs(jobs)
    leaderboard.rank_columns(rank_by)  # a bad column fails before anything runs
    out = Path(out)
    results_dir = out / "results"
    specs = resolve_trackers(trackers)  # fail on a bad name before simulating anything
    modules = list(tracker_modules or [])
    if sequences is None and suite is not None:
        modules = list(dict.fromkeys(catalog.load_suite(suite)["tracker_modules"] + modules))
    for m in modules:
        spec = outside_spec(m)
        if any(s.name == spec.name for s in specs):
            raise ValueError(f"--tracker-module {m!r}: a tracker named {spec.name!r} is already in the run")
        specs.append(spec)
    if import_dir is not None:
        check_import_dir(import_dir)  # before simulating anything
    if sequences is not None:
        stores = [(Path(p).resolve().name, Path(p)) for p in sequences]
        if not stores:
            raise ValueError("sequences: empty list")
        ids = [s for s, _ in stores]
        if len(set(ids)) != len(ids):
            raise ValueError(f"sequences: two stores share a directory name: {ids}")
        label = "custom"
    else:
        if suite is None:
            raise ValueError("suite: give a suite name or a list of sequences")
        stores = suite_stores(suite, Path(data) if data else out / "sequences", seeds=seeds,
                              frames=frames, progress=progress)
        label = suite
    if import_dir is not None:  # before running any built-in tracker
        check_import_dir(import_dir, [sid for sid, _ in stores])
    log = RunLog()
    light: list[SequenceData] = []
    for sid, path in stores:  # truth and attributes: the cache keys, the leaderboard
        try:
            light.append(load_sequence(path, seq_id=sid, truth=truth, images=False))
        except StoreError as exc:  # a corrupt store: isolate the sequence, rank the others
            log.unreadable.append((sid, str(exc)))
            if progress:
                print(f"bench: {sid}: left out, the store fails verification: {exc}", file=sys.stderr)
    evaluate(light, specs, results_dir, force=force, progress=progress, log=log, jobs=jobs,
             cache_dir=cache_dir)  # reads the frames where a tracker must run
    loaded = log.sequences
    if not loaded and log.unreadable:
        raise StoreError(log.unreadable[0][1])
    if import_dir is not None:
        log.results.extend(import_results(import_dir, loaded,
                                          taken={s.name for s in specs}))
    board = leaderboard.build(log.results, loaded, suite=label, rank_by=rank_by, boxes=boxes)
    files = leaderboard.write(board, out)
    figures: dict[str, Path] = {}
    if plots:
        figures = plots_mod.write_all(board, log.results, loaded, out / "plots")
        files.update(figures)
    if report:
        files["report"] = write_report(board, out / "report.html", plots=list(figures.values()))
    if progress:
        leaderboard.print_table(board, console=console, wide=wide)
    return BenchResult(out=out, log=log, board=board, files=files)
