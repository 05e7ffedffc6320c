"""sim.progress.track, the one progress bar: every item once and in order, its state on
stderr (one final ``N/N`` line when stderr is not a terminal), nothing when disabled or
when there is nothing to do, closed (its last state written) by an exception."""
from __future__ import annotations

import re

import pytest

from sim.progress import track


def bar_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if "/" in ln]


def test_items_pass_through_and_the_final_state_is_written(capsys):
    with track(iter("abcd"), label="work [x]", total=4) as items:  # a label with markup characters
        got = list(items)
    out, err = capsys.readouterr()
    assert got == list("abcd") and out == ""
    lines = bar_lines(err)
    assert len(lines) == 1 and lines[0].startswith("work [x] ")
    assert re.search(r"\s4/4\s", lines[0]), lines


def test_total_from_len_and_a_resumed_start(capsys):
    with track(range(3), label="simulate s", completed=5) as items:  # 5 done earlier, 3 to do: 8
        assert list(items) == [0, 1, 2]
    assert re.search(r"\s8/8\s", capsys.readouterr().err)


@pytest.mark.parametrize("kw", [{"enabled": False}, {"completed": 2, "total": 2}])
def test_no_bar_when_disabled_or_nothing_to_do(capsys, kw):
    items = [] if "total" in kw else [1, 2]
    with track(items, label="x", **kw) as it:
        assert list(it) == items
    assert capsys.readouterr() == ("", "")


def test_an_exception_closes_the_bar_at_the_items_done(capsys):
    with pytest.raises(RuntimeError):
        with track(range(5), label="read s") as items:
            for i in items:
                if i == 2:
                    raise RuntimeError("corrupt frame 2")
    lines = bar_lines(capsys.readouterr().err)  # closed by the exception, at the items done
    assert len(lines) == 1 and re.search(r"\s2/5\s", lines[0]), lines
