"""The paper's figures redrawn from simulated sequences, and the registry that draws them all.

Each figure is a function ``draw(data, path, *, results=None, **options) -> Path`` in the
module named after it, registered there with :func:`figure` (:mod:`.registry`): ``data`` is a sequence (a
store path, an open :class:`sim.sequence.Sequence` or a
:class:`benchmarks.harness.SequenceData`), ``path`` the PNG to write, ``results`` tracker
result records to reuse (the figure runs the trackers it needs itself when missing).

=========================  =====================  ===========================================
figure (file stem)         scene                  what it shows (paper)
=========================  =====================  ===========================================
fig04_centers_frame        elf4_hover_100m        five centre methods on one frame (Fig. 4)
fig12_centers_100frames    elf4_hover_100m        the same over 100 frames vs truth (Fig. 12)
fig13_fov_edge             elf4_fov_edge          frames 40-60 near the FOV edge (Fig. 13)
fig14_cle                  elf4_hover_100m        CLE: weighted centroid, max, centroid (Fig. 14)
fig15_rectangle_left       elf4_turn_left         rectangle steps, flying left (Fig. 15)
fig16_rectangle_right      elf4_turn_right        rectangle steps, flying right (Fig. 16)
fig17_tracking_montage     elf4_hover_100m        improved Mean-Shift over the flight (Fig. 17)
fig18_trajectories         elf4_hover_100m        Kalman, CamShift+Kalman, improved (Fig. 18)
fig19_first_frame          elf4_hover_100m        first-frame detection flow (Fig. 19)
fig20_range                elf4_hover_100m        first-frame range image, ~51 m (Fig. 20)
table1_box                 elf4_hover_100m        first-frame box and size (Table 1)
fig22_789m                 elf4_long_range        image at ~789 m (Fig. 22)
fig23_949m                 elf4_long_range        image at ~949 m (Fig. 23)
fig24_beyond_1200m         elf4_long_range        image beyond 1.2 km (Fig. 24)
fig25_long_montage         elf4_long_range        long-range tracking up to the loss (Fig. 25)
=========================  =====================  ===========================================

A figure whose scenes are all missing from the suite is skipped (and said so); the long
range figures fall back to ``elf4_recede_100m_1500m``.

:func:`draw_all` (``gmapd figures``) simulates the suite's missing sequences into the
harness's data directory (``OUT/sequences`` unless given), runs every tracker through
:func:`benchmarks.bench.run` (result files cached under ``OUT/results``, shared with
``gmapd bench``), draws every figure of the scenes the suite holds into ``OUT/figures/``
(first seed of each scene), measures the paper's claims over every seed
(:mod:`benchmarks.claims`: ``OUT/claims.md``, ``OUT/claims.json``) and writes the HTML
report ``OUT/report.html`` with the leaderboard, the figures and the claims.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sim import catalog
from sim.store import read_meta

from .. import claims as claims_mod
from ..analysis import as_data
from ..bench import run as bench_run
from ..bench import sequence_id, suite_stores
from ..report import write_report
# registration: importing the modules registers their figures, in this order
from . import fig04_12_centers, fig13_fov_edge, fig14_cle  # noqa: F401
from . import fig15_16_rectangle, fig17_montage, fig18_trajectories  # noqa: F401
from . import fig19_first_frame, fig20_range, table1_box  # noqa: F401
from . import fig22_24_long_range, fig25_long_montage  # noqa: F401
from .registry import FIGURES, Figure, figure, names

__all__ = ["Figure", "FIGURES", "figure", "names", "draw_all", "FiguresRun"]


@dataclass
class FiguresRun:
    """What :func:`draw_all` produced."""

    out: Path
    figures: dict[str, Path]
    skipped: dict[str, str]
    claims: dict
    files: dict[str, Path]
    seconds: float


def _log(progress: bool, msg: str) -> None:
    if progress:
        print(f"figures: {msg}", file=sys.stderr, flush=True)


def draw_all(out="gmapd-out", suite: str = "paper", cache_dir=None, *, frames: int | None = None,
             seeds=None, only=None, progress: bool = True, report: bool = True) -> FiguresRun:
    """Draw every registered figure from the suite's sequences, measure the claims, write
    the report.

    Parameters
    ----------
    out : output directory: ``figures/*.png``, ``claims.md``, ``claims.json``,
        ``report.html``, and what :func:`benchmarks.bench.run` writes (``results/``,
        ``leaderboard.*``, ``plots/``).
    suite : suite name under ``scenes/suites/`` (``paper``, ``default``, ``long-range``).
    cache_dir : where the suite's sequences are stored or simulated when missing
        (default ``out/sequences``, as ``gmapd bench``).
    frames : override every sequence's frame count (a quick run); figures whose frames
        the sequences do not reach draw what there is and say so in their titles.
    seeds : override the suite's seeds.
    only : names of the figures to draw (default all).
    progress, report : progress lines on stderr; write ``report.html``.

    Raises
    ------
    sim.ScenarioError
        Unknown suite.
    ValueError
        ``frames`` below 2, or an unknown figure name in ``only``.
    """
    t0 = time.perf_counter()
    if frames is not None and frames < 2:
        raise ValueError(f"frames: must be >= 2, got {frames}")
    wanted = names() if only is None else list(only)
    unknown = [n for n in wanted if n not in FIGURES]
    if unknown:
        raise ValueError(f"only: unknown figure {unknown[0]!r}; known: {', '.join(names())}")
    out = Path(out)
    cache = Path(cache_dir) if cache_dir is not None else out / "sequences"
    bench = bench_run(suite=suite, out=out, data=cache, frames=frames, seeds=seeds,
                      report=False, progress=progress)
    stores = suite_stores(suite, cache, seeds=seeds, frames=frames, simulate=False, progress=False)
    # keyed by the suite's scene name ("paper_profile/elf4_long_range_fast"): a store records
    # only its file's stem, which a profile scene shares with the paper scene it stands for
    suite_scene = {sequence_id(e["scene"], int(seed)): e["scene"] for e in catalog.load_suite(suite)["entries"]
                   for seed in (list(seeds) if seeds is not None else e["seeds"])}
    by_scene: dict[str, list[tuple[str, Path]]] = {}
    for sid, path in stores:
        by_scene.setdefault(suite_scene.get(sid) or read_meta(path)["name"], []).append((sid, path))
    results = bench.log.results

    drawn: dict[str, Path] = {}
    skipped: dict[str, str] = {}
    plan: dict[str, list[Figure]] = {}
    for n in wanted:
        fig = FIGURES[n]
        scene = next((s for s in fig.scenes if s in by_scene), None)
        if scene is None:
            skipped[n] = f"suite {suite!r} holds none of {', '.join(fig.scenes)}"
            _log(progress, f"{n}: skipped ({skipped[n]})")
            continue
        plan.setdefault(scene, []).append(fig)
    for scene, figs in plan.items():  # one scene's images in memory at a time
        sid, path = by_scene[scene][0]
        data = as_data(path)
        data.id = sid
        recs = [r for r in results if r["sequence"]["id"] == sid]
        for fig in figs:
            t1 = time.perf_counter()
            try:
                drawn[fig.name] = fig.draw(data, out / "figures" / f"{fig.name}.png", results=recs,
                                           **fig.options)
            except ValueError as exc:  # the sequence lacks what the figure shows (e.g. too short)
                skipped[fig.name] = f"{sid}: {exc}"
                _log(progress, f"{fig.name}: skipped ({skipped[fig.name]})")
                continue
            _log(progress, f"{fig.name} from {sid} ({time.perf_counter() - t1:.1f} s)")
        del data

    t1 = time.perf_counter()
    claims = claims_mod.evaluate(by_scene, results=results)
    files = dict(claims_mod.write(claims, out))
    _log(progress, f"claims measured over {sum(len(v) for v in by_scene.values())} sequences "
                   f"({time.perf_counter() - t1:.1f} s): {files['claims_md']}")
    files.update({f"figure_{k}": v for k, v in drawn.items()})
    if report:
        figs = [(drawn[n], FIGURES[n].caption) for n in wanted if n in drawn]
        files["report"] = write_report(bench.board, out / "report.html",
                                       plots=[p for k, p in bench.files.items()
                                              if Path(p).suffix == ".png"],
                                       figures=figs, claims=claims)
    return FiguresRun(out=out, figures=drawn, skipped=skipped, claims=claims, files=files,
                      seconds=time.perf_counter() - t0)
