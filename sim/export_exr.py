"""Export a sequence as OpenEXR frames, for image tools outside this project.

``DIR/frame_NNNN.exr``: float32 channels ``intensity`` (detections), ``range_m`` (NaN:
no return), ``signal_pe`` (expected signal PE per pulse, truth), ``background_pe``,
``coverage`` (truth). ``DIR/transient_NNNN.exr`` (``transient=True``): the TDC histogram,
one float32 channel per bin named ``tNNNN`` (bin k spans range gate_start_m + k
bin_width_m, written in the header attributes ``gate_start_m`` and ``bin_width_m``).
Each file is written to a temporary name and renamed, so no half-written frame remains.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .safe_output import replacing
from .sequence import open_sequence


def _write(path: Path, channels: dict[str, np.ndarray], attrs: dict) -> None:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **attrs}
    tmp = path.with_name(path.name + ".tmp.exr")
    with OpenEXR.File(header, {k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}) as f:
        f.write(str(tmp))
    os.replace(tmp, path)


def export_exr(store, out, *, transient: bool = True, frames: range | None = None, force: bool = False) -> list[Path]:
    """Write the frames of the store ``store`` under ``out``; returns the files written.

    The directory is written beside ``out`` and put in place when complete
    (:func:`sim.safe_output.replacing`); ``force`` replaces an export gmapd wrote, nothing
    else. Every frame is verified against the store's manifest as it is read."""
    seq = open_sequence(store)
    out = Path(out)
    with replacing(out, "export", force=force) as tmp:
        written = _write_frames(seq, tmp, transient, frames)
    return [out / p.relative_to(tmp) for p in written]


def _write_frames(seq, out: Path, transient: bool, frames) -> list[Path]:
    written = []
    for i in frames if frames is not None else range(len(seq)):
        f = seq[i]
        attrs = {"gmapd_frame": int(i), "time_s": float(f.time_s), "gate_start_m": float(f.gate_start_m),
                 "bin_width_m": float(f.bin_width_m), "pulses": int(f.pulses)}
        p = out / f"frame_{i:04d}.exr"
        _write(p, {"intensity": f.intensity, "range_m": f.range_m, "signal_pe": f.signal_photons,
                   "background_pe": f.background_pe, "coverage": f.truth.coverage}, attrs)
        written.append(p)
        if transient:
            h = np.asarray(f.histogram, np.float32)
            p = out / f"transient_{i:04d}.exr"
            _write(p, {f"t{k:04d}": h[:, :, k] for k in range(h.shape[2])}, attrs)
            written.append(p)
    return written
