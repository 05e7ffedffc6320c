"""Leaderboard figures (matplotlib, Agg backend): PNG files.

* ``precision.png`` precision curves (CLE <= t, t = 0..10 px), the mean over the suite's
  sequences of each sequence's curve (the leaderboard's averaging), one line per
  tracker, P@2px in the legend (equal to the table's);
* ``success.png`` success curves (IoU > t), AUC in the legend (equal to the table's);
* ``size_error.png`` mean |W_est - W_true| and |H_est - H_true| [mm] against the body and
  the deployed size, per tracker that estimates a size, with the 25 mm bound;
* ``cle_<seq>.png`` CLE against frame (absent frames shaded), and
  ``trajectory_<seq>.png`` predicted centres against the true path in the image, for
  the first seed of each scenario (at most ``max_sequences`` sequences).
"""
from __future__ import annotations

import itertools
from fractions import Fraction
from pathlib import Path

import numpy as np

from sim.progress import track

from . import metrics
from .harness import prediction_arrays
from .leaderboard import frame_scores

_STYLES = ["-", "--", "-.", ":"]
CLE_PLOT_MAX_PX = 15.0


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _colour(i: int):
    import matplotlib

    return matplotlib.colormaps["tab10"](i % 10)


def _ranked(board: dict) -> list[tuple[int, str]]:
    """(colour index, name) of the trackers with curves, in leaderboard order; a tracker
    keeps its colour and line style in every figure."""
    order = [e["tracker"] for e in board["overall"]]
    return [(i, n) for i, n in enumerate(order) if n in board["curves"]["trackers"]]


def _colour_index(board: dict) -> dict[str, int]:
    return {e["tracker"]: i for i, e in enumerate(board["overall"])}


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def precision_plot(board: dict, path) -> Path:
    plt = _plt()
    cur = board["curves"]
    t = np.asarray(cur["precision_thresholds_px"])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for i, name in _ranked(board):
        c = cur["trackers"][name]
        p = np.asarray(c["precision"], dtype=float)
        p2 = np.interp(metrics.PRECISION_BOUND_PX, t, p)
        ax.plot(t, p, _STYLES[i % 4], color=_colour(i), lw=1.8, label=f"{name} [{p2:.3f}]")
    ax.axvline(metrics.PRECISION_BOUND_PX, color="0.5", lw=0.8, ls=":")
    ax.set(xlabel="centre location error threshold [px]", ylabel="precision (fraction of frames)",
           title=f"Precision (suite {board['suite']}, truth {board.get('truth', 'body')}); legend: P@2px", xlim=(0, t[-1]), ylim=(0, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, Path(path))


def success_plot(board: dict, path) -> Path:
    plt = _plt()
    cur = board["curves"]
    t = np.asarray(cur["success_thresholds"])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for i, name in _ranked(board):
        c = cur["trackers"][name]
        s = np.asarray(c["success"], dtype=float)
        ax.plot(t, s, _STYLES[i % 4], color=_colour(i), lw=1.8, label=f"{name} [{s.mean():.3f}]")
    ax.set(xlabel="overlap threshold (IoU > t)", ylabel="success rate",
           title=f"Success (suite {board['suite']}, truth {board.get('truth', 'body')}); legend: AUC", xlim=(0, 1), ylim=(0, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    return _save(fig, Path(path))


def size_error_plot(board: dict, path) -> Path | None:
    plt = _plt()
    rows = [e for e in board["overall"] if e.get("size_err_w_body_mm")]
    if not rows:
        return None
    keys = [("size_err_w_body_mm", "W vs body"), ("size_err_h_body_mm", "H vs body"),
            ("size_err_w_deployed_mm", "W vs deployed"), ("size_err_h_deployed_mm", "H vs deployed")]
    fig, ax = plt.subplots(figsize=(max(6.4, 1.6 * len(rows) + 2), 4.4))
    width = 0.8 / len(keys)
    x = np.arange(len(rows))
    for j, (k, lab) in enumerate(keys):
        m = np.array([e[k]["mean"] if e.get(k) else np.nan for e in rows])
        lo = np.array([e[k]["low"] if e.get(k) else np.nan for e in rows])
        hi = np.array([e[k]["high"] if e.get(k) else np.nan for e in rows])
        ax.bar(x + (j - 1.5) * width, m, width, yerr=np.vstack([m - lo, hi - m]), capsize=2,
               color=_colour(j), label=lab)
    ax.axhline(metrics.SIZE_BOUND_MM, color="k", lw=1, ls="--", label=f"{metrics.SIZE_BOUND_MM:g} mm bound")
    ax.set_xticks(x, [e["tracker"] for e in rows], rotation=20, ha="right")
    ax.set(ylabel="mean absolute size error [mm]", title="Size error (mean over sequences, 95 % CI)")
    ax.set_yscale("symlog", linthresh=10)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, Path(path))


def _absent_spans(present: np.ndarray):
    spans, start = [], None
    for i, p in enumerate(present):
        if not p and start is None:
            start = i
        if p and start is not None:
            spans.append((start, i))
            start = None
    if start is not None:
        spans.append((start, len(present)))
    return spans


def cle_plot(seq_id: str, data, recs: list[dict], path, *, colours: dict | None = None) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for a, b in _absent_spans(data.present):
        ax.axvspan(a - 0.5, b - 0.5, color="0.85", lw=0)
    frames = np.arange(data.n_frames)
    lost = []
    top = 2.5
    colours = colours or {r["tracker"]: i for i, r in enumerate(recs)}
    for r in recs:
        i = colours[r["tracker"]]
        fs = frame_scores(r, data)
        cle = np.where(fs["scored"], fs["cle"], np.nan)
        ax.plot(frames, cle, _STYLES[i % 4], color=_colour(i), lw=1.2, label=r["tracker"])
        if np.isfinite(cle).any():
            top = max(top, float(np.nanmax(cle)))
        lost.append((i, fs["scored"] & fs["present"] & ~fs["reported"]))
    top = min(top * 1.08, CLE_PLOT_MAX_PX)
    for row, (i, miss) in enumerate(lost):  # present frames without a prediction: ticks at the top
        if miss.any():
            ax.plot(frames[miss], np.full(miss.sum(), top * (0.97 - 0.035 * row)), "|",
                    color=_colour(i), ms=6)
    ax.axhline(metrics.PRECISION_BOUND_PX, color="0.4", lw=0.8, ls=":")
    ax.set(xlabel="frame", ylabel="CLE [px]",
           title=f"Centre error on {seq_id}\n(grey: target absent; ticks at the top: no prediction; "
                 f"axis clipped at {CLE_PLOT_MAX_PX:g} px)",
           xlim=(-0.5, data.n_frames - 0.5))
    ax.set_ylim(0, top)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, Path(path))


def trajectory_plot(seq_id: str, data, recs: list[dict], path, *, colours: dict | None = None) -> Path:
    plt = _plt()
    h, w = data.shape
    fig, ax = plt.subplots(figsize=(5.2, 5.2))
    tc = np.where(data.present[:, None], data.center_px, np.nan)
    ax.plot(tc[:, 0], tc[:, 1], "k-", lw=2.4, label="truth", zorder=1)
    colours = colours or {r["tracker"]: i for i, r in enumerate(recs)}
    for r in recs:
        i = colours[r["tracker"]]
        c = prediction_arrays(r)["center_px"]
        ax.plot(c[:, 0], c[:, 1], _STYLES[i % 4], color=_colour(i), lw=1.1, marker=".",
                ms=2, label=r["tracker"], zorder=2)
    lo, hi = np.array([-0.5, -0.5]), np.array([w - 0.5, h - 0.5])
    if np.isfinite(tc).any():  # zoom on the true path (with a margin), inside the frame
        a, b = np.nanmin(tc, axis=0), np.nanmax(tc, axis=0)
        pad = max(6.0, 0.15 * float(np.max(b - a)))
        half = max(float(np.max(b - a)) / 2 + pad, 8.0)
        mid = (a + b) / 2
        lo, hi = np.maximum(mid - half, lo), np.minimum(mid + half, hi)
    ax.set(xlim=(lo[0], hi[0]), ylim=(hi[1], lo[1]), aspect="equal", xlabel="x [px]",
           ylabel="y [px]", title=f"Trajectories on {seq_id} (image coordinates)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return _save(fig, Path(path))


def write_all(board: dict, results: list[dict], sequences, out, *, max_sequences: int = 6) -> dict[str, Path]:
    """Write every figure into ``out``; returns their paths by name."""
    out = Path(out)
    files: dict[str, Path] = {}
    if board["curves"]["trackers"]:
        files["precision"] = precision_plot(board, out / "precision.png")
        files["success"] = success_plot(board, out / "success.png")
    p = size_error_plot(board, out / "size_error.png")
    if p:
        files["size_error"] = p
    seen, picked = set(), []
    for d in sequences:
        if d.scenario not in seen:
            seen.add(d.scenario)
            picked.append(d)
    colours = _colour_index(board)
    for d in picked[:max_sequences]:
        recs = sorted((r for r in results if r["sequence"]["id"] == d.id and r["status"] == "ok"
                       and r["tracker"] in colours), key=lambda r: colours[r["tracker"]])
        if not recs:
            continue
        files[f"cle_{d.id}"] = cle_plot(d.id, d, recs, out / f"cle_{d.id}.png", colours=colours)
        files[f"trajectory_{d.id}"] = trajectory_plot(d.id, d, recs, out / f"trajectory_{d.id}.png",
                                                      colours=colours)
    return files


# ------------------------------------------------------------------ gmapd view

def _overlay_arrays(data, rec: dict | None):
    pred = prediction_arrays(rec) if rec is not None else None
    return data.corners_px, data.center_px, data.present, pred


def _strip(frames_idx, data, intensity, rec, path: Path, title: str) -> Path:
    plt = _plt()
    from matplotlib.patches import Polygon

    k = len(frames_idx)
    cols = min(k, 8)
    rows_n = int(np.ceil(k / cols))
    fig, axes = plt.subplots(rows_n, cols, figsize=(2.3 * cols, 2.5 * rows_n + 0.3), squeeze=False)
    vmax = max(float(np.nanmax(intensity)), 1.0)
    truth_k, truth_c, present, pred = _overlay_arrays(data, rec)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, i in zip(axes.ravel(), frames_idx):
        ax.imshow(intensity[i], cmap="gray", vmin=0, vmax=vmax, interpolation="nearest")
        if present[i] and np.isfinite(truth_k[i]).all():
            ax.add_patch(Polygon(truth_k[i], closed=True, fill=False, ec="lime", lw=1.2))
            ax.plot(*truth_c[i], "+", color="lime", ms=7)
        if pred is not None and not pred["lost"][i]:
            if np.isfinite(pred["corners_px"][i]).all():
                ax.add_patch(Polygon(pred["corners_px"][i], closed=True, fill=False, ec="red",
                                     lw=1.2, ls="--"))
            if np.isfinite(pred["center_px"][i]).all():
                ax.plot(*pred["center_px"][i], "x", color="red", ms=6)
        ax.set_title(f"frame {i}" + ("" if present[i] else " (absent)"), fontsize=8)
        ax.set_xlim(-0.5, intensity.shape[2] - 0.5)
        ax.set_ylim(intensity.shape[1] - 0.5, -0.5)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def _raster_frames(frames_idx, data, intensity, rec, scale: int = 6):
    """RGB PIL images of ``frames_idx``, drawn one by one as they are asked for (a generator)."""
    from PIL import Image, ImageDraw

    vmax = max(float(np.nanmax(intensity)), 1.0)
    truth_k, truth_c, present, pred = _overlay_arrays(data, rec)
    to_px = lambda pts: [((x + 0.5) * scale, (y + 0.5) * scale) for x, y in pts]  # noqa: E731
    for i in frames_idx:
        g = np.clip(np.nan_to_num(intensity[i]) / vmax * 255, 0, 255).astype(np.uint8)
        im = Image.fromarray(g).resize((g.shape[1] * scale, g.shape[0] * scale), Image.NEAREST).convert("RGB")
        dr = ImageDraw.Draw(im)
        if present[i] and np.isfinite(truth_k[i]).all():
            dr.polygon(to_px(truth_k[i]), outline=(0, 255, 0))
            (cx, cy), = to_px([truth_c[i]])
            dr.line([(cx - 4, cy), (cx + 4, cy)], fill=(0, 255, 0))
            dr.line([(cx, cy - 4), (cx, cy + 4)], fill=(0, 255, 0))
        if pred is not None and not pred["lost"][i]:
            if np.isfinite(pred["corners_px"][i]).all():
                dr.polygon(to_px(pred["corners_px"][i]), outline=(255, 40, 40))
            if np.isfinite(pred["center_px"][i]).all():
                (cx, cy), = to_px([pred["center_px"][i]])
                dr.line([(cx - 3, cy - 3), (cx + 3, cy + 3)], fill=(255, 40, 40))
                dr.line([(cx - 3, cy + 3), (cx + 3, cy - 3)], fill=(255, 40, 40))
        dr.text((4, 2), f"{i}" + ("" if present[i] else " absent"), fill=(255, 255, 0))
        yield im


def _write_h264(images, out: Path, fps: float) -> Path:
    """Encode RGB ``images`` (PIL, all one size; an iterable, consumed as it is encoded) as
    H.264 in MP4 with PyAV (libx264): yuv420p (what browsers decode), even dimensions (4:2:0
    needs them; odd ones are padded by one black row/column), the index at the front (``+faststart``, plays while loading)."""
    import av

    images = iter(images)
    first = next(images)
    w, h = first.size
    W, H = w + w % 2, h + h % 2
    out.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(out), mode="w", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        stream.options = {"crf": "18", "preset": "medium"}
        for im in itertools.chain([first], images):
            a = np.zeros((H, W, 3), np.uint8)
            a[:h, :w] = np.asarray(im.convert("RGB"))
            for packet in stream.encode(av.VideoFrame.from_ndarray(a, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return out


def write_view(data, intensity, out, *, rec: dict | None = None, panels: int = 8,
               max_frames: int = 400, fps: float = 12.0, progress: bool = False) -> Path:
    """Frames of a sequence with truth (green) and tracker (red, dashed) overlays.

    The format follows ``out``'s suffix: ``.png`` a strip of ``panels`` evenly spaced
    frames, ``.gif`` an animation (Pillow), ``.mp4`` an H.264 video that browsers play
    (:func:`_write_h264`).

    Parameters
    ----------
    data : SequenceData (truth); intensity : (N, H, W) detections; rec : a result record
    progress : a bar on stderr over the frames drawn into a GIF or MP4
        (:func:`sim.progress.track`)
    """
    out = Path(out)
    suffix = out.suffix.lower()
    n = data.n_frames
    label = f"{data.id}" + (f" - {rec['tracker']}" if rec else "") + " (green: truth, red: tracker)"
    if suffix == ".png":
        idx = np.unique(np.linspace(0, n - 1, min(panels, n)).round().astype(int))
        return _strip(idx.tolist(), data, intensity, rec, out, label)
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"--out: {out}: suffix must be .png (strip), .gif or .mp4, got {suffix or 'none'!r}")
    with track(range(min(n, max_frames)), label=f"view {out.name}", enabled=progress) as idx:
        ims = _raster_frames(idx, data, intensity, rec)  # drawn as they are asked for
        if suffix == ".mp4":
            return _write_h264(ims, out, fps)
        ims = list(ims)
        out.parent.mkdir(parents=True, exist_ok=True)
        ims[0].save(out, save_all=True, append_images=ims[1:], duration=int(1000 / fps), loop=0)
        return out
