"""``gmapd inspect``: what a store holds, per-frame photon totals, and its integrity."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .store import StoreReader, open_group


def summary(path) -> dict:
    """A JSON-ready summary of the store at ``path``.

    Keys: path, name, status, n_frames, written, seed, software, scenario (name,
    target, sensor pixels, bins; objects [{name, role, model}] for a scene with
    ``[[objects]]``), frames (list of per-frame dicts: index, time_s,
    signal_photons_total [expected signal PE per pulse summed over pixels],
    background_pe_total [expected primary events per gate summed over pixels],
    detections_total, visible, true_range_m), problems (list of {frame, problem}).
    """
    g = open_group(path, allow_partial=True)
    meta = dict(g.attrs["gmapd"])
    reader = StoreReader(path, g)
    frames, problems, n_written = [], [], 0
    for i in range(reader.n_frames):
        # hash first (nothing is decompressed for a frame that fails), then decode
        probs = reader.frame_problems(i)
        if probs == ["not written"]:
            if meta.get("status") == "complete":
                problems.append({"frame": i, "problem": "not written"})
            continue
        n_written += 1
        if probs:
            problems.append({"frame": i, "problem": "; ".join(probs)})
            frames.append({"index": i, "error": "; ".join(probs)})
            continue
        sig, bg, inten = (reader.read(k, i) for k in ("signal_photons", "background_pe", "intensity"))
        frames.append({
            "index": i, "time_s": float(reader.read("time_s", i)),
            "signal_photons_total": float(sig.sum(dtype=np.float64)),
            "background_pe_total": float(bg.sum(dtype=np.float64)),
            "detections_total": int(inten.sum(dtype=np.float64)),
            "visible": bool(reader.read("visible", i)), "true_range_m": float(reader.read("true_range_m", i)),
        })
    scn = meta.get("scenario", {})
    out = {
        "path": str(Path(path)), "name": meta.get("name"), "status": meta.get("status"),
        "n_frames": int(meta.get("n_frames", 0)), "written": n_written, "seed": meta.get("seed"),
        "software": meta.get("software", {}), "fingerprint": meta.get("fingerprint"),
        "scenario": {"target": scn.get("target", {}).get("model") or scn.get("target", {}).get("mesh"),
                     "pixels": scn.get("sensor", {}).get("pixels"),
                     "pulses_per_frame": scn.get("detector", {}).get("pulses_per_frame")},
        "frames": frames, "problems": problems,
    }
    if scn.get("objects"):  # more objects in the scene (distractors, clutter)
        out["scenario"]["objects"] = [{"name": o.get("name", ""), "role": o.get("role", "distractor"),
                                       "model": o.get("target", {}).get("model") or o.get("target", {}).get("mesh")}
                                      for o in scn["objects"]]
    return out


def render_text(info: dict) -> str:
    """Human-readable form of :func:`summary`."""
    lines = [f"{info['path']}: sequence {info['name']!r}, {info['written']}/{info['n_frames']} frames written, "
             f"status {info['status']}, seed {info['seed']}",
             f"  target {info['scenario']['target']}, {info['scenario']['pixels']} px, "
             f"{info['scenario']['pulses_per_frame']} pulses/frame"]
    if info["scenario"].get("objects"):
        lines.append("  objects (truth is the target's): " + ", ".join(
            f"{o['name'] or o['model']} ({o['model']}, {o['role']})" for o in info["scenario"]["objects"]))
    fr = [f for f in info["frames"] if "error" not in f]
    if fr:
        sig = np.array([f["signal_photons_total"] for f in fr])
        bg = np.array([f["background_pe_total"] for f in fr])
        rng = np.array([f["true_range_m"] for f in fr])
        vis = np.mean([f["visible"] for f in fr])
        lines.append(f"  range {rng.min():.1f}-{rng.max():.1f} m; visible in {100 * vis:.0f} % of frames")
        lines.append(f"  signal PE/pulse (sum over pixels): mean {sig.mean():.4g}, min {sig.min():.4g}, max {sig.max():.4g}")
        lines.append(f"  background events/gate (sum over pixels): mean {bg.mean():.4g}")
    if info["problems"]:
        lines.append(f"  INTEGRITY: {len(info['problems'])} bad frames:")
        lines += [f"    frame {p['frame']}: {p['problem']}" for p in info["problems"][:20]]
    else:
        lines.append("  integrity: all written frames match the manifest")
    return "\n".join(lines)
