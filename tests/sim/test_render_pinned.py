"""Pinned digests of rendered frames: the renderer's outputs (signal cube, background,
coverage, range map, boxes, window, visible; backscatter and objects where present) of
frames 0, 10, ..., 40 of four scenes, as the code gave them before the per-frame work
outside the kernels was made cheaper (issue 16), frozen and traced alike. A change that
alters one byte of a rendered frame shows here (re-pin only for a change of physics or
sampling, and say why)."""
import hashlib

import numpy as np
import pytest

import sim

pytest.importorskip("mitsuba")
from sim.backend import BackendError, set_variant  # noqa: E402

try:
    set_variant("llvm_ad_mono")
except BackendError as exc:  # pragma: no cover - depends on the machine
    pytest.skip(f"no Mitsuba LLVM backend: {exc}", allow_module_level=True)

from sim.pipeline import FrameSimulator  # noqa: E402

CASES = {
    "hover": ("scenes/elf4_hover_100m.toml", {}),
    "clear_cie_bs": ("scenes/elf4_hover_100m.toml", {"atmosphere.sky": "clear", "atmosphere.illuminance_lux": 50000.0,
                                                     "atmosphere.sky_distribution": "cie",
                                                     "atmosphere.backscatter": True}),
    "blades": ("scenes/elf4_hover_100m.toml", {"target.propeller_blur": "blades"}),
    "bird": ("scenes/hard/elf4_with_bird.toml", {}),
}
PINNED = {
    'hover': ['899dd02b262557af', '917fd8f888a543bb', 'bedaaeb565fd049f', '7017abd80e2ecd13', '2d2a4506a6fd8873'],
    'clear_cie_bs': ['979ef707c53322ed', 'fee9f3d2de6d775a', 'acd95d31c275a33e', 'c24e1dba231d633e', '1588811bb2ca54ed'],
    'blades': ['a54c141db4a28e08', '0502e1f216d11ffa', 'd07d59e4ec6c4cd7', '190f2a08d6aada71', 'dd02cad7fcefaaea'],
    'bird': ['ab53110245691154', 'e1e6d1533c8a1e0c', '7f4ce2f6f2d7939e', '8b92e78c1a88fb4d', 'd55c4583a33093b8'],
}


def digest(res) -> str:
    """sha256 (first 16 hex digits) of a RenderResult's arrays, window and visible flag."""
    h = hashlib.sha256()
    arrs = [res.signal_photons, res.background_rate_hz, res.truth.coverage, res.truth.range_map_m,
            np.float64(res.truth.center_px), np.float64(res.truth.corners_px)]
    if res.backscatter is not None:
        arrs.append(res.backscatter.dense())
    if res.objects_center_px is not None:
        arrs += [res.objects_center_px, res.objects_range_m]
    for a in arrs:
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr(tuple(int(v) for v in res.window_px)).encode())
    h.update(repr(bool(res.truth.visible)).encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("case", sorted(CASES))
def test_rendered_frames_match_their_pinned_digests(case):
    scene, over = CASES[case]
    fs = FrameSimulator(sim.load_scenario(scene, **over))
    assert fs.renderer._freeze  # the default path
    assert [digest(fs.render(i).result) for i in range(0, 50, 10)] == PINNED[case]
