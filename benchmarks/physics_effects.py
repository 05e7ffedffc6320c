"""Size of each added physical effect (docs/physics_added.md) on the paper's near-range
scene: a static DJI Elf 4 side-on at 51 m and 98 m (``scenes/elf4_hover_100m.toml``
without its flight), each effect alone and all together, at the default 53 nJ and at
0.5 mJ ("10 W" read as average power).

Per configuration: detections per frame on the target (pixels covered >= 0.5), per sky
pixel, the contrast ``z = (mean target pixel - mean sky pixel) / std sky pixel`` and the
improved-meanshift W x H estimate (mean over the frames it reports one, frame 0 not scored).

Run: ``python -m benchmarks.physics_effects [--frames 20] [--out DIR]`` (24 stores of
20 frames: about 25 minutes on 2 busy cores).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

import sim
from sim.scenario import scenario_from_dict, with_overrides
from sim.simulate import simulate

from . import harness

CONFIGS = [
    ("off", {}),
    ("backscatter", {"atmosphere.backscatter": True}),
    ("cie", {"atmosphere.sky_distribution": "cie"}),
    ("filter0.7", {"sensor.filter_transmission": 0.7}),
    ("focus-inf", {"sensor.focus_distance_m": math.inf}),
    ("all", {"atmosphere.backscatter": True, "atmosphere.sky_distribution": "cie", "sensor.filter_transmission": 0.7,
             "sensor.focus_distance_m": math.inf, "sensor.diffraction": True}),
]
SCENE = Path(__file__).resolve().parents[1] / "scenes" / "elf4_hover_100m.toml"


def measure(out: Path, frames: int = 20, *, energies=(None, 0.5e-3), ranges=(51.0, 98.0), configs=CONFIGS):
    """Yield one row dict per (energy [J] or None: the default, range [m], configuration)."""
    data = sim.load_scenario(SCENE).model_dump(mode="python")
    data.pop("flight")
    spec = harness.resolve_trackers(["improved-meanshift"])[0]
    for energy in energies:
        for rng in ranges:
            for name, ov in configs:
                ov = {**ov, "target.position_m": [0.0, rng, 50.0], "sensor.look_at_m": [0.0, rng, 50.0],
                      "run.frames": frames}
                if energy is not None:
                    ov["laser.pulse_energy_j"] = energy
                scn = with_overrides(scenario_from_dict(data, source="physics-effects"), **ov)
                tag = f"{'53nJ' if energy is None else f'{energy * 1e3:g}mJ'}_{int(rng)}m_{name}"
                simulate(scn, out / tag, force=True, progress=False)
                seq = harness.load_sequence(out / tag)
                rec = harness.track_sequence(spec, seq)
                sizes = np.array([s for s in rec["frames"]["size_m"][1:] if s is not None and np.all(np.isfinite(s))], float)
                cov = np.stack([f.truth.coverage for f in seq.frames])
                inten = np.stack([f.intensity for f in seq.frames]).astype(float)
                t, s = cov >= 0.5, cov == 0
                z = [(inten[i][t[i]].mean() - inten[i][s[i]].mean()) / inten[i][s[i]].std() for i in range(len(inten))]
                yield {"energy": tag.split("_")[0], "range_m": rng, "effect": name,
                       "target_det": float(np.mean([inten[i][t[i]].sum() for i in range(len(inten))])),
                       "sky_det": float(np.mean([inten[i][s[i]].mean() for i in range(len(inten))])),
                       "z": float(np.mean(z)),
                       "w_mm": float(sizes[:, 0].mean() * 1e3) if len(sizes) else math.nan,
                       "h_mm": float(sizes[:, 1].mean() * 1e3) if len(sizes) else math.nan,
                       "sized_frames": int(len(sizes))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path("runs/physics-effects"))
    a = ap.parse_args(argv)
    print("| energy | range | effect | target det/frame | sky det/px/frame | z | W x H [mm] (frames sized) |")
    print("|---|---|---|---|---|---|---|")
    for r in measure(a.out, a.frames):
        print(f"| {r['energy']} | {r['range_m']:g} m | {r['effect']} | {r['target_det']:.0f} | {r['sky_det']:.1f} | "
              f"{r['z']:.2f} | {r['w_mm']:.0f} x {r['h_mm']:.0f} ({r['sized_frames']}) |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
