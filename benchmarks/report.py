"""Self-contained HTML report: the leaderboard tables and the PNG figures embedded as
base64 ``data:`` URIs (no external file, script or style sheet)."""
from __future__ import annotations

import base64
import datetime as _dt
import html
import re
from pathlib import Path

from .claims import holds_cell, measured_cell, why_cell
from .leaderboard import attribute_rows, oracle_note, overall_rows, scenario_rows

_CSS = """
body { font-family: system-ui, sans-serif; margin: 24px; color: #222; max-width: 1400px; }
@media (max-width: 600px) { body { margin: 10px; } }
h1 { font-size: 1.5em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 8px 0 16px; font-size: 0.8em; }
th, td { border: 1px solid #bbb; padding: 2px 5px; text-align: left; }
th { background: #eef; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.nb { white-space: nowrap; }
.wide { overflow-x: auto; max-width: 100%; }
tr:nth-child(even) td { background: #f7f7f7; }
td.crashed { color: #b00; font-weight: bold; }
pre { background: #f4f4f4; padding: 10px; font-size: 0.8em; white-space: pre-wrap; }
figure { display: inline-block; margin: 6px; vertical-align: top; max-width: 100%; }
figure img { max-width: min(640px, 100%); height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.8em; color: #555; }
figure.paper { display: block; } figure.paper img { max-width: 100%; }
table.claims { min-width: 60em; } table.claims td { max-width: 420px; }
"""


_NUM = re.compile(r"^-?[0-9][0-9.]*( \[|/| / | \(|$)")


def _td(c) -> str:
    text = str(c)
    if text.startswith("crashed"):
        return f'<td class="crashed">{html.escape(text)}</td>'
    if _NUM.match(text) or text == "-":
        # a cell may break between the value and its interval, never inside either
        value, sep, ci = text.partition(" [")
        if sep:
            return f'<td class="num"><span class="nb">{html.escape(value)}</span> <span class="nb">[{html.escape(ci)}</span></td>'
        return f'<td class="num"><span class="nb">{html.escape(text)}</span></td>'
    return f"<td>{html.escape(text)}</td>"


def _table(head, rows, cls: str) -> str:
    out = [f'<div class="wide"><table class="{cls}"><thead><tr>']
    out += [f"<th>{html.escape(str(h))}</th>" for h in head]
    out.append("</tr></thead><tbody>")
    for r in rows:
        out.append("<tr>" + "".join(_td(c) for c in r) + "</tr>")
    out.append("</tbody></table></div>")  # a wide table scrolls in its box on a phone
    return "".join(out)


def _img(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    name = html.escape(Path(path).stem)
    return (f'<figure><img alt="{name}" src="data:image/png;base64,{data}">'
            f"<figcaption>{name}</figcaption></figure>")


def render(board: dict, *, plots=(), figures=(), claims=None) -> str:
    """The report as one HTML string; ``figures`` ((path, caption) pairs or paths) and
    ``claims`` (:func:`benchmarks.claims.evaluate`) add the paper sections."""
    when = _dt.datetime.fromtimestamp(board["created_unix"]).isoformat(timespec="seconds")
    parts = [
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">",
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">",
        f"<title>gmapd-bench leaderboard: {html.escape(board['suite'])}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>gmapd-bench leaderboard: suite <code>{html.escape(board['suite'])}</code></h1>",
        f"<p>Generated {when}; {len(board['sequences'])} sequences, "
        f"{len(board['trackers'])} trackers.</p>",
        f"<p id=\"protocol\">{html.escape(board['protocol'])}</p>",
        "<h2>Overall</h2><p>Mean over sequences with 95 % bootstrap interval. Truth box: "
        f"<b>{html.escape(board.get('truth_label', board.get('truth', 'body')))}</b>.</p>",
        _table(*overall_rows(board), "overall"),
        f"<p id=\"ranking\">{html.escape(board.get('ranking', ''))}</p>",
        f"<p id=\"tiers\">{html.escape(board.get('tiers', ''))}</p>",
        "<h2>By scenario</h2><p>Mean over seeds with 95 % bootstrap interval.</p>",
        _table(*scenario_rows(board), "scenario"),
        *([f"<p class=\"note\" id=\"oracle-gate\">{html.escape(oracle_note(board))}</p>"] if oracle_note(board) else []),
        "<h2>By attribute</h2><p>Present scored frames pooled over sequences: "
        "precision at 2 px / average overlap (frames).</p>",
    ]
    for attr, a in board["attributes"].items():
        parts += [f"<h3>{html.escape(a['title'])}</h3>",
                  _table(*attribute_rows(board, attr), f"attribute attr-{attr}")]
    if board["crashed"]:
        parts += ["<h2>Crashed runs</h2>", _table(
            ["tracker", "sequence", "frame", "error"],
            [[c["tracker"], c["sequence"], c["frame"], "crashed: " + c["error"]]
             for c in board["crashed"]], "crashed-runs")]
    parts += ["<h2>Sequences</h2>", _table(
        ["sequence", "scenario", "seed", "frames", "present", "init frame"],
        [[s["id"], s["scenario"], s["seed"], s["n_frames"], s["n_present"], s["init_frame"]]
         for s in board["sequences"]], "sequences")]
    if plots:
        parts.append("<h2>Figures</h2>")
        parts += [_img(p) for p in plots]
    parts += _paper_sections(figures, claims)
    parts += ["<h2>Metric rules</h2>", f"<pre id=\"rules\">{html.escape(board['rules'])}</pre>",
              "</body></html>"]
    return "\n".join(parts)


def write_report(board: dict, path, *, plots=(), figures=(), claims=None) -> Path:
    """Write :func:`render` to ``path`` (UTF-8) and return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(board, plots=plots, figures=figures, claims=claims), encoding="utf-8")
    return path


# ------------------------------------------------------- paper figures and claims (optional)

def _figure(path: Path, caption: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    name = html.escape(Path(path).stem)
    return (f'<figure class="paper"><img alt="{name}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _paper_sections(figures, claims) -> list[str]:
    """The "Paper claims" table and the "Paper figures" (benchmarks.claims, benchmarks.figures)."""
    parts: list[str] = []
    if claims:
        parts += ["<h2>Paper claims</h2>",
                  "<p>Each quantitative claim of the paper: its value as printed, the value "
                  "measured on the simulated sequences (mean over seeds, 95 % bootstrap "
                  "interval) and whether it holds.</p>",
                  _table(["claim", "source", "paper", "criterion", "measured", "holds", "why / note"],
                         [[e["statement"], e["source"], e["paper"], e["criterion"], measured_cell(e),
                           holds_cell(e), why_cell(e) or "-"]
                          for e in claims["claims"]], "claims")]
    if figures:
        parts.append("<h2>Paper figures</h2>")
        for f in figures:
            path, caption = f if isinstance(f, tuple) else (f, Path(f).stem)
            parts.append(_figure(path, caption))
    return parts
