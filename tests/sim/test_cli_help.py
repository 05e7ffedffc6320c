"""The CLI's help texts name what exists."""
import typer

from sim import catalog
from benchmarks.app.cli import app


def _option_help(command: str, option: str) -> str:
    cmd = typer.main.get_command(app).commands[command]
    return next(p.help for p in cmd.params if option in getattr(p, "opts", ()))


def test_bench_suite_help_lists_every_suite():
    help_text = _option_help("bench", "--suite")
    listed = help_text[help_text.index("(") + 1:help_text.index(")")].split(", ")
    assert sorted(listed) == catalog.suite_names()
