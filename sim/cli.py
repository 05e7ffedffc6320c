"""The ``gmapd`` command line (typer). Bad input exits 2 with one ``error: ...`` line."""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None, help="Gm-APD single-photon LiDAR simulator and drone-tracking benchmark.")


class InputError(Exception):
    """Bad user input detected by the CLI itself."""


def _input_errors():
    from .backend import BackendError
    from .scenario import ScenarioError
    from .store import StoreError

    return (ScenarioError, StoreError, BackendError, InputError, FileNotFoundError)


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point."""
    try:
        app(args=argv, standalone_mode=False)
    except _input_errors() as exc:
        print(f"error: {exc}", file=sys.stderr)
        return _exit(2)
    except ValueError as exc:  # validation errors raised by library functions on user input
        print(f"error: {exc}", file=sys.stderr)
        return _exit(2)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return _exit(130)
    except SystemExit as exc:
        return _exit(exc.code if isinstance(exc.code, int) else 0)
    except Exception as exc:  # click usage errors
        import click

        if isinstance(exc, click.exceptions.UsageError):
            print(f"error: {exc.format_message()}", file=sys.stderr)
            return _exit(2)
        if isinstance(exc, click.exceptions.Abort):
            return _exit(1)
        raise
    return _exit(0)


def _exit(code: int) -> int:
    return code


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
):
    """Simulate a scenario into a sequence store."""
    from . import catalog
    from .simulate import simulate as run_sim

    scn = catalog.load(scenario)
    out = out or Path("runs") / scn.name
    seq = run_sim(scn, out, frames=frames, seed=seed, workers=workers, scheduler=scheduler,
                  resume=resume, force=force, progress=not quiet)
    print(f"wrote {len(seq)} frames to {out}")


@app.command()
def inspect(directory: Path = typer.Argument(..., help="sequence store"),
            as_json: bool = typer.Option(False, "--json", help="machine-readable summary with per-frame totals")):
    """Summary of a sequence store; verifies every frame against the checksum manifest."""
    from .summary import summary

    info = summary(directory)
    if as_json:
        print(json.dumps(info, indent=1))
    else:
        from .summary import render_text

        print(render_text(info))
    if info["problems"]:
        raise typer.Exit(1)


@app.command()
def scenes():
    """List the scenarios and suites under scenes/."""
    from . import catalog

    for n in catalog.scene_names():
        print(n)
    for s in catalog.suite_names():
        print(f"suite:{s}")


@app.command()
def trackers():
    """List the trackers."""
    import tracker

    for n in tracker.names():
        print(n)


@app.command()
def demo(out: Path = typer.Option(Path("gmapd-out"), "--out", help="output directory")):
    """The main job: simulate the default suite, run every tracker, write the leaderboard,
    figures and HTML report under ./gmapd-out/, print the leaderboard."""
    from .demo import run_demo

    run_demo(out)


if __name__ == "__main__":
    sys.exit(main())
