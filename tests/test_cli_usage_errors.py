"""Usage errors at the command line: exit 2, one ``error:`` line, the usage hint, no
traceback -- on the typer/click that pip resolved (typer >= 0.24 vendors its own click,
whose exceptions are not click's classes)."""
import pytest

from tests.conftest import run_cli


def _check_usage_error(r, command_path: str, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    lines = r.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1, lines
    assert lines[0] == errors[0], "the error line comes first"
    assert any(ln.startswith(f"Usage: {command_path} ") for ln in lines), lines
    assert lines[-1] == f"Try '{command_path} --help' for help.", lines
    for n in needles:
        assert n.lower() in errors[0].lower(), errors[0]
    return errors[0]


@pytest.mark.parametrize("args, command_path, needles", [
    (("simulate", "--bogus"), "gmapd simulate", ("--bogus",)),
    (("bench", "--bogus", "1"), "gmapd bench", ("--bogus",)),
    (("--bogus",), "gmapd", ("--bogus",)),
    (("simulate",), "gmapd simulate", ("Missing", "scenario")),
    (("track", "somewhere"), "gmapd track", ("Missing", "--tracker")),
    (("view", "somewhere"), "gmapd view", ("Missing", "--out")),
    (("simulate", "paper-hover", "--frames", "ten"), "gmapd simulate", ("--frames",)),
    (("bench", "--frames", "ten"), "gmapd bench", ("--frames",)),
    (("view", "x", "--out", "y.png", "--panels", "1.5"), "gmapd view", ("--panels",)),
    (("simulat",), "gmapd", ("simulat",)),
    (("simulate", "a", "b"), "gmapd simulate", ("b",)),
])
def test_usage_error_is_one_line_and_the_hint(args, command_path, needles):
    _check_usage_error(run_cli(*args), command_path, *needles)


def test_no_command_prints_the_commands_and_one_error_line():
    r = run_cli()
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "simulate" in r.stderr and "bench" in r.stderr  # the command list
    assert [ln for ln in r.stderr.splitlines() if ln.startswith("error: ")] == [
        "error: missing command (the commands are listed above)"]


def test_help_is_not_an_error():
    r = run_cli("simulate", "--help")
    assert r.returncode == 0 and "Usage: gmapd simulate" in r.stdout and r.stderr == ""

