"""The ``gmapd`` command line (typer). Bad input exits 2 with one ``error: ...`` line.

Each command imports what it runs in its body (function-local imports of the project's own
modules, kept for start-up). ``python -X importtime -c "import
benchmarks.app.cli"`` takes 0.2-0.3 s (typer); importing ``sim``, ``tracker`` and the rest
of ``benchmarks`` at the top would add 3-9 s (trimesh, zarr, scipy.special, cv2, measured
the same way on ``import benchmarks.bench``) to every command, ``gmapd --help``,
``gmapd scenes`` and ``gmapd trackers`` included.
"""
from __future__ import annotations

import json
import signal
import sys
import threading
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None, help="Gm-APD single-photon LiDAR simulator and drone-tracking benchmark.")


class InputError(Exception):
    """Bad user input detected by the CLI itself."""


class Terminated(BaseException):
    """SIGTERM, raised in the main thread where it arrives (as Ctrl-C raises
    KeyboardInterrupt): the command unwinds as when interrupted, then exits 143."""


def _importing(frame) -> bool:
    """Whether ``frame`` runs inside an import. Some libraries guard their optional
    imports with ``except BaseException`` (trimesh's do), so an interrupt raised there
    would be swallowed and the command would run on (measured: a SIGTERM 1.5 s into
    ``gmapd simulate`` gave exit 0 and the whole store)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _later(signum: int) -> None:
    """Deliver ``signum`` to this process again in 0.1 s (after the import under way)."""
    import os

    t = threading.Timer(0.1, os.kill, (os.getpid(), signum))
    t.daemon = True
    t.start()


def _on_sigterm(signum, frame) -> None:
    if _importing(frame):
        _later(signum)
        return
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
    raise Terminated


def _on_sigint(signum, frame) -> None:
    if _importing(frame):
        _later(signum)
        return
    raise KeyboardInterrupt


def _input_errors():
    from sim.backend import BackendError
    from sim.scenario import ScenarioError
    from sim.store import StoreError

    return (ScenarioError, StoreError, BackendError, InputError, FileNotFoundError)


def _click_modules() -> list:
    """The exception modules of the click that typer runs on: ``click`` itself (typer < 0.24)
    and the copy typer vendors as ``typer._click`` (later typer; its exceptions are not
    click's classes). Both are looked up so that either resolution of the pin works."""
    import importlib

    mods = []
    for name in ("typer._click.exceptions", "click.exceptions"):
        try:
            mods.append(importlib.import_module(name))
        except ImportError:
            pass
    return mods


def _usage_error(exc: BaseException) -> int | None:
    """Report a click/typer usage error (bad option, missing argument, bad value, unknown
    command) as one ``error:`` line and the usage hint on stderr; its exit status (2), or
    None when ``exc`` is no such error."""
    mods = _click_modules()
    if any(isinstance(exc, m.UsageError) for m in mods):
        print(f"error: {exc.format_message()}", file=sys.stderr)
        ctx = getattr(exc, "ctx", None)
        if ctx is not None:
            print(ctx.get_usage(), file=sys.stderr)
            if ctx.command.get_help_option(ctx) is not None:
                print(f"Try '{ctx.command_path} {ctx.help_option_names[0]}' for help.", file=sys.stderr)
        return 2
    if any(isinstance(exc, m.ClickException) for m in mods):
        print(f"error: {exc.format_message()}", file=sys.stderr)
        return exc.exit_code
    return None


def _is_abort(exc: BaseException) -> bool:
    return isinstance(exc, typer.Abort) or any(isinstance(exc, m.Abort) for m in _click_modules() if hasattr(m, "Abort"))


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point: the command's exit status. User errors exit 2 with one
    ``error: ...`` line on stderr (usage errors add the usage hint), never a traceback."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args:  # the same on every click: the help, then the error line
        group = typer.main.get_command(app)
        print(group.get_help(typer.Context(group, info_name="gmapd")), file=sys.stderr)
        print("error: missing command (the commands are listed above)", file=sys.stderr)
        return 2
    in_main = threading.current_thread() is threading.main_thread()  # where signal handlers can be set
    before = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    before_int = signal.signal(signal.SIGINT, _on_sigint) if in_main else None
    try:
        rv = app(args=args, prog_name="gmapd", standalone_mode=False)
        if rv == 130:  # typer turns a KeyboardInterrupt into exit code 130, silently
            print("error: interrupted", file=sys.stderr)
        if isinstance(rv, int) and rv:
            return rv
    except _input_errors() as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # validation errors raised by library functions on user input
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (NotADirectoryError, IsADirectoryError, PermissionError) as exc:  # an output path the user gave
        print(f"error: {exc.filename}: {exc.strerror.lower()}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("error: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 0
    except Exception as exc:  # click/typer usage errors, an abort
        code = _usage_error(exc)
        if code is not None:
            return code
        if _is_abort(exc):
            print("error: aborted", file=sys.stderr)
            return 1
        raise
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if before is None else before)
            signal.signal(signal.SIGINT, signal.default_int_handler if before_int is None else before_int)
    return 0


def _out_path(path: Path | None, option: str = "--out", *, directory: bool = False) -> Path | None:
    """``path`` if it can be written: none of its parents may be an existing file, nor
    ``path`` itself where it names a ``directory``."""
    if path is not None:
        if directory and Path(path).exists() and not Path(path).is_dir():
            raise InputError(f"{option}: {path} is a file, not a directory")
        for parent in Path(path).parents:
            if parent.exists():
                if not parent.is_dir():
                    raise InputError(f"{option}: {parent} is a file, not a directory (in {path})")
                break
    return path


@app.command()
def simulate(
    scenario: str = typer.Argument(..., help="scenario TOML file or scene name (see `gmapd scenes`)"),
    out: Optional[Path] = typer.Option(None, "--out", help="store directory (default runs/<scene>)"),
    frames: Optional[int] = typer.Option(None, "--frames", help="override run.frames"),
    seed: Optional[int] = typer.Option(None, "--seed", help="override run.seed"),
    workers: Optional[int] = typer.Option(None, "--workers", help="start a local Dask cluster of N workers"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="address of a Dask scheduler"),
    resume: bool = typer.Option(False, "--resume", help="continue an interrupted store"),
    force: bool = typer.Option(False, "--force", help="overwrite an existing store"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    yes: bool = typer.Option(False, "--yes", help="run even if the estimate says it takes over an hour"),
):
    """Simulate a scenario into a sequence store."""
    from benchmarks.simulation import simulate as run_sim
    from sim import catalog, workload
    from sim.scenario import with_overrides

    scn = catalog.load(scenario)
    out = _out_path(out or Path("runs") / scn.name, directory=True)
    over = {k: v for k, v in (("run.frames", frames), ("run.seed", seed)) if v is not None}
    workload.check([with_overrides(scn, **over) if over else scn], workers=workers, yes=yes)
    seq = run_sim(scn, out, frames=frames, seed=seed, workers=workers, scheduler=scheduler,
                  resume=resume, force=force, progress=not quiet)
    if seq.written_frames == 0:
        print(f"store complete: {len(seq)} frames verified, nothing to do")
    else:
        print(f"wrote {seq.written_frames if seq.written_frames is not None else len(seq)} frames to {out}")


@app.command()
def inspect(directory: Path = typer.Argument(..., help="sequence store"),
            as_json: bool = typer.Option(False, "--json", help="machine-readable summary with per-frame totals"),
            quiet: bool = typer.Option(False, "--quiet", help="no progress bar")):
    """Summary of a sequence store; verifies every frame against the checksum manifest.
    A damaged store is reported whole, then exits 2 with one line naming the first bad
    frame and array."""
    from sim.summary import render_text, summary

    info = summary(directory, progress=not quiet)
    print(json.dumps(info, indent=1) if as_json else render_text(info))
    if info["problems"]:
        n = len(info["problems"])
        print(f"error: {info['error']}; {n} bad frame{'s' if n > 1 else ''} in all, listed above; re-render "
              f"{'them' if n > 1 else 'it'} with `gmapd simulate ... --out {directory} --resume`", file=sys.stderr)
        raise typer.Exit(2)


@app.command()
def scenes():
    """List the scenarios and suites under scenes/."""
    from sim import catalog

    for n in catalog.scene_names():
        print(n)
    for s in catalog.suite_names():
        print(f"suite:{s}")


@app.command()
def calibrate(
    observations: Path = typer.Argument(..., help="observation file (TOML or JSON; docs/calibrate.md)"),
    out: Optional[Path] = typer.Option(None, "--out", help="write the fitted scenario fragment (TOML) here"),
):
    """Fit the unknown link parameters (pulse energy, background scale) to observed detection
    counts with the first-photon law; print the fit with 1-sigma uncertainties."""
    from sim import calibrate as cal

    obs = cal.load_observations(observations)
    result = cal.fit(obs)
    loose = [k for k, v in result.sigma.items() if not v < float("inf")]
    if loose:
        raise InputError(f"fit: the observations do not constrain {', '.join(loose)} (singular Fisher information)")
    print(cal.summary(obs, result))
    text = cal.fragment_toml(obs, result)
    if out is None:
        print(text, end="")
    else:
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(out)
        print(f"wrote {out}")


@app.command()
def trackers():
    """List the trackers."""
    import tracker

    for n in tracker.names():
        print(n)


@app.command()
def demo(out: Path = typer.Option(Path("gmapd-out"), "--out", help="output directory"),
         suite: str = typer.Option("default", "--suite", help="suite under scenes/suites/ (smoke: a CI-sized run)")):
    """The main job: simulate the default suite, run every tracker, write the leaderboard,
    figures and HTML report under ./gmapd-out/, print the leaderboard."""
    from benchmarks.app.demo import run_demo

    run_demo(_out_path(out, directory=True), suite=suite)


# --- benchmark commands (benchmarks/): bench, track, view, export -------------------------

def _int_list(text: str | None, option: str) -> list[int] | None:
    if text is None:
        return None
    try:
        vals = [int(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        raise InputError(f"{option}: expected comma-separated integers, got {text!r}") from None
    if not vals or any(v < 0 for v in vals):
        raise InputError(f"{option}: expected non-negative integers, got {text!r}")
    return vals


@app.command()
def bench(
    suite: str = typer.Option("default", "--suite", help="suite under scenes/suites/ (default, paper, paper-profile, paper-profile-fast, paper-as-stated, long-range, smoke, hard, servo)"),
    trackers: Optional[str] = typer.Option(None, "--trackers", help="comma-separated tracker names (default: all; 'oracle' = truth replayed)"),
    out: Path = typer.Option(Path("gmapd-out"), "--out", help="output directory"),
    import_dir: Optional[Path] = typer.Option(None, "--import", help="results of outside trackers (OTB or GOT-10k layout) to rank with the built-in ones"),
    seeds: Optional[str] = typer.Option(None, "--seeds", help="comma-separated seeds overriding the suite's"),
    frames: Optional[int] = typer.Option(None, "--frames", help="override the suite's frame counts"),
    data: Optional[Path] = typer.Option(None, "--data", help="where suite sequences are stored/simulated (default OUT/sequences)"),
    sequence: Optional[list[Path]] = typer.Option(None, "--sequence", help="benchmark this store instead of a suite (repeatable)"),
    tracker_module: Optional[list[str]] = typer.Option(None, "--tracker-module", help="an outside tracker with the GOT-10k interface, package.module:Class, run unmodified (repeatable)"),
    force: bool = typer.Option(False, "--force", help="run every (tracker, sequence) pair again, whatever the results cache holds"),
    jobs: Optional[int] = typer.Option(None, "--jobs", help="worker processes for the (sequence, tracker) pairs (default: the usable cores; 1: in this process); the scores are the same whatever N"),
    cache: Optional[Path] = typer.Option(None, "--cache", help="a results cache directory shared between outputs (default: OUT/results is the cache)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress lines"),
    truth: str = typer.Option("body", "--truth", help="truth box scored against and given as the first box: body (the paper's reference), deployed (with the propeller discs) or imaged (pixels returning >= half a full pixel's signal)"),
    rank_by: Optional[str] = typer.Option(None, "--rank-by", help="rank by this column first (e.g. success_auc or AUC; default: P@2px, then CLE, then size error)"),
    wide: bool = typer.Option(False, "--wide", help="print every leaderboard column (default: those that fit 100 columns; all are in the files)"),
):
    """Run trackers on a suite (simulating missing sequences); write the leaderboard,
    figures and HTML report into --out and print the leaderboard."""
    import benchmarks

    if frames is not None and frames < 2:
        raise InputError(f"--frames: must be >= 2, got {frames}")
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs: must be >= 1 (worker processes), got {jobs}")
    from benchmarks.leaderboard import rank_columns
    from sim.truth_boxes import TRUTH_BOXES

    if truth not in TRUTH_BOXES:
        raise InputError(f"--truth: must be one of {', '.join(TRUTH_BOXES)}, got {truth!r}")
    try:
        rank_columns(rank_by)
    except ValueError as exc:
        raise InputError(f"--{exc}") from None
    _out_path(out, directory=True)
    _out_path(data, "--data", directory=True)
    _out_path(cache, "--cache", directory=True)
    res = benchmarks.run(suite=suite, trackers=trackers, out=out, seeds=_int_list(seeds, "--seeds"),
                         frames=frames, sequences=sequence or None, data=data, import_dir=import_dir,
                         tracker_modules=tracker_module or None, force=force, progress=not quiet,
                         truth=truth, rank_by=rank_by, jobs=jobs, cache_dir=cache,
                         wide=wide)
    if quiet:
        from benchmarks.leaderboard import print_table

        print_table(res.board, wide=wide)
    print(f"wrote {res.files['md']}, {res.files['csv']}, {res.files['json']}"
          + (f", {res.files['report']}" if "report" in res.files else ""))
    if res.log.unreadable:  # isolated: the others are ranked, the run still fails
        print(f"error: {len(res.log.unreadable)} sequence(s) left out of the leaderboard, their stores fail "
              f"verification: " + "; ".join(why for _, why in res.log.unreadable), file=sys.stderr)
        raise typer.Exit(2)


@app.command()
def track(directory: Path = typer.Argument(..., help="sequence store"),
          tracker_name: str = typer.Option(..., "--tracker", help="tracker name ('oracle' = truth replayed)"),
          out: Optional[Path] = typer.Option(None, "--out", help="result JSON (default ./<store>-<tracker>.json); an OTB .txt is written beside it"),
          quiet: bool = typer.Option(False, "--quiet", help="no progress bars")):
    """Run one tracker over a sequence store (one pass) and write its result file."""
    from benchmarks import harness
    from benchmarks.boxes import format_boxes, format_states, result_boxes_xywh

    _out_path(out)
    spec = harness.resolve_trackers([tracker_name])[0]
    data = harness.load_sequence(directory, progress=not quiet)
    out = _out_path(out or Path(f"{data.id}-{spec.name}.json"))
    rec = harness.track_sequence(spec, data, progress=not quiet)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".txt").write_text(format_boxes(result_boxes_xywh(rec, convention="otb"), none="0,0,0,0"))
    out.with_name(f"{out.stem}_state.txt").write_text(format_states(rec))
    out.write_text(json.dumps(harness.jsonable(rec), indent=1, allow_nan=False))
    if rec["status"] != "ok":
        e = rec["error"]
        print(f"error: tracker {spec.name} crashed at frame {e['frame']}: {e['type']}: {e['message']} "
              f"(details in {out})", file=sys.stderr)
        raise typer.Exit(1)
    s = rec["summary"]
    keys = ("n_frames", "n_present", "cle_mean_px", "precision_2px", "success_auc", "average_overlap",
            "state_accuracy", "size_err_w_body_mm", "size_err_h_body_mm", "fps")
    print(f"{spec.name} on {data.id} (scored frames {rec['scored_from']}..{data.n_frames - 1}):")
    for k in keys:
        v = s[k]
        print(f"  {k:20s} {v:.4g}" if isinstance(v, float) else f"  {k:20s} {v}")
    print(f"wrote {out}")


@app.command()
def view(directory: Path = typer.Argument(..., help="sequence store"),
         out: Path = typer.Option(..., "--out", help=".png (strip of frames), .gif or .mp4"),
         tracker_name: Optional[str] = typer.Option(None, "--tracker", help="run this tracker and overlay it"),
         result: Optional[Path] = typer.Option(None, "--result", help="overlay a result JSON (from gmapd track/bench)"),
         panels: int = typer.Option(8, "--panels", help="frames in a PNG strip"),
         quiet: bool = typer.Option(False, "--quiet", help="no progress bars")):
    """Frames of a store with the truth (green) and a tracker (red) drawn over them."""
    import numpy as np

    from benchmarks import harness
    from benchmarks.plots import write_view

    if tracker_name and result:
        raise InputError("--tracker and --result: give one of them")
    if panels < 1:
        raise InputError(f"--panels: must be >= 1, got {panels}")
    _out_path(out)
    data = harness.load_sequence(directory, progress=not quiet)
    intensity = np.stack([f.intensity for f in data.frames])
    rec = None
    if tracker_name:
        rec = harness.track_sequence(harness.resolve_trackers([tracker_name])[0], data, progress=not quiet)
    elif result:
        rec = harness.read_result(result)
        if rec["sequence"]["n_frames"] != data.n_frames:
            raise InputError(f"--result: {result} has {rec['sequence']['n_frames']} frames, the store {data.n_frames}")
    path = write_view(data, intensity, out, rec=rec, panels=panels, progress=not quiet)
    print(f"wrote {path}")


@app.command()
def export(directory: Path = typer.Argument(..., help="sequence store, or a folder of stores (a dataset)"),
           fmt: str = typer.Option("otb", "--format", help="otb, got10k, vot or exr"),
           out: Path = typer.Option(..., "--out", help="output directory (new or empty)"),
           truth: str = typer.Option("body", "--truth", help="truth box written: body, deployed or imaged"),
           otb_names: bool = typer.Option(False, "--otb-names", help="name the folders by OTB-2015 sequences (the OTB toolkit loads no others); sequence_names.tsv maps them back"),
           force: bool = typer.Option(False, "--force", help="replace an export gmapd wrote there (nothing else)"),
           quiet: bool = typer.Option(False, "--quiet", help="no progress bars")):
    """Write stores as one OTB / GOT-10k dataset root (JPEG + PNG frames, ground truth,
    list.txt, labels, meta_info.ini) that the toolkits read unmodified, for outside
    trackers (rank their results with `gmapd bench --import`); or a store as OpenEXR
    frames (intensity, range, truth, transient)."""
    if fmt not in ("otb", "got10k", "vot", "exr"):
        raise InputError(f"--format: must be otb, got10k, vot or exr, got {fmt!r}")
    _out_path(out, directory=True)
    if fmt == "exr":
        from sim.export_exr import export_exr

        files = export_exr(directory, out, force=force, progress=not quiet)
        print(f"wrote {len(files)} EXR files to {out}")
        return
    from benchmarks.importer import export_dataset
    from sim.truth_boxes import TRUTH_BOXES

    if truth not in TRUTH_BOXES:
        raise InputError(f"--truth: must be one of {', '.join(TRUTH_BOXES)}, got {truth!r}")
    if not directory.exists():
        raise InputError(f"{directory}: no such store or folder")
    try:
        path = export_dataset(directory, out, fmt=fmt, truth=truth, otb_names=otb_names, force=force,
                              progress=not quiet)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {path}")


@app.command()
def dataset(spec: Path = typer.Argument(..., help="dataset spec TOML (see scenes/datasets/)"),
            out: Path = typer.Option(..., "--out", help="dataset directory"),
            workers: Optional[int] = typer.Option(None, "--workers", help="start a local Dask cluster of N workers"),
            scheduler: Optional[str] = typer.Option(None, "--scheduler", help="address of a Dask scheduler"),
            resume: bool = typer.Option(False, "--resume", help="keep finished sequences, resume a partial one"),
            force: bool = typer.Option(False, "--force", help="overwrite an existing dataset"),
            quiet: bool = typer.Option(False, "--quiet", help="no progress bars"),
            yes: bool = typer.Option(False, "--yes", help="run even if the estimate says it takes over an hour")):
    """Draw N sequences from the spec's distributions and simulate them, with a dataset card."""
    from benchmarks.simulation import loop_tracker
    from sim import workload
    from sim.dataset import draw, load_spec, make_dataset

    _out_path(out, directory=True)
    workload.check([scn for _, _, scn in draw(load_spec(spec))], workers=workers, yes=yes)

    card = make_dataset(spec, out, loop_tracker=loop_tracker, workers=workers, scheduler=scheduler,
                        resume=resume, force=force, progress=not quiet)
    print(f"wrote {len(card['sequences'])} sequences and {out / 'dataset.md'}")


@app.command()
def figures(out: Path = typer.Option(Path("gmapd-out"), "--out", help="output directory (figures/, claims.md, claims.json, report.html)"),
            suite: str = typer.Option("paper", "--suite", help="suite under scenes/suites/ (paper, default, long-range)"),
            frames: Optional[int] = typer.Option(None, "--frames", help="override every sequence's frame count (quick run)"),
            seeds: Optional[str] = typer.Option(None, "--seeds", help="comma-separated seeds overriding the suite's"),
            data: Optional[Path] = typer.Option(None, "--data", help="where suite sequences are stored/simulated (default OUT/sequences)"),
            only: Optional[str] = typer.Option(None, "--only", help="comma-separated figure names (default: all; the report then holds only these)"),
            quiet: bool = typer.Option(False, "--quiet", help="no progress lines")):
    """Redraw the paper's figures from simulated sequences (made when missing, cached), measure
    its claims (claims.md, claims.json) and write the HTML report with both."""
    from benchmarks.figures import draw_all

    if frames is not None and frames < 2:
        raise InputError(f"--frames: must be >= 2, got {frames}")
    _out_path(out, directory=True)
    _out_path(data, "--data", directory=True)
    names = [n.strip() for n in only.split(",") if n.strip()] if only else None
    res = draw_all(out, suite=suite, cache_dir=data, frames=frames, seeds=_int_list(seeds, "--seeds"),
                   only=names, progress=not quiet)
    n_hold = sum(1 for c in res.claims["claims"] if c["holds"])
    n_meas = sum(1 for c in res.claims["claims"] if c["holds"] is not None)
    for name, why in res.skipped.items():
        print(f"skipped {name}: {why}")
    print(f"wrote {len(res.figures)} figures to {Path(out) / 'figures'}, {res.files['claims_md']} "
          f"({n_hold} of {n_meas} measured claims hold)"
          + (f", {res.files['report']}" if "report" in res.files else "")
          + f" in {res.seconds:.0f} s")


@app.command()
def perf(out: Optional[Path] = typer.Option(None, "--json", "--out", help="write the goals table and every benchmark row as JSON to this file"),
         quick: bool = typer.Option(False, "--quick", help="fewer frames and repeats (a smoke run)"),
         memory: Optional[str] = typer.Option(None, "--memory", help="N1,N2: recede-sequence frame counts for peak memory (default 100,400)"),
         no_scale: bool = typer.Option(False, "--no-scale", help="skip 1 against 2 Dask workers"),
         memory_spp: Optional[int] = typer.Option(None, "--memory-spp", help="render.spp of the memory rows (cheaper long runs)"),
         no_harness: bool = typer.Option(False, "--no-harness", help="skip the harness end to end / on cached sequences"),
         harness_data: Optional[Path] = typer.Option(None, "--harness-data", help="keep the harness suite's stores in this directory (simulated when missing)")):
    """Run every performance benchmark (benchmarks/perf) and print the issue's goals as one table."""
    from benchmarks.perf import suite

    _out_path(out)
    counts = _int_list(memory, "--memory")
    if counts is not None and (len(counts) != 2 or min(counts) < 1):
        raise InputError(f"--memory: expected two positive frame counts N1,N2, got {memory!r}")
    res = suite.run_all(quick=quick, memory=tuple(counts) if counts else None, scale=not no_scale,
                        harness=not no_harness, memory_overrides={"render.spp": memory_spp} if memory_spp else None,
                        progress=lambda line: print(line, file=sys.stderr), harness_data=harness_data)
    rows = suite.goal_table(res)
    suite.print_table(rows, res["meta"][0])
    if out is not None:
        suite.write_json(out, res, rows)
        print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
