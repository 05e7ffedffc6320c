"""The frozen window kernels (dr.freeze, the renderer's default) against tracing every frame:
the same bytes through refusals, other renderers, window sizes, gates, seeds and a store."""
import gc

import numpy as np
import pytest

import sim
from sim.pose import pose_matrix

pytest.importorskip("mitsuba")
from sim.backend import BackendError, set_variant  # noqa: E402

try:
    set_variant("llvm_ad_mono")
except BackendError as exc:  # pragma: no cover - depends on the machine
    pytest.skip(f"no Mitsuba LLVM backend: {exc}", allow_module_level=True)

from sim.render import FREEZE_ENV, Renderer, freeze_enabled  # noqa: E402

SCENE = "scenes/elf4_hover_100m.toml"


def scenario(**over):
    return sim.load_scenario(SCENE, **{"render.spp": 4, "detector.gate_mode": "fixed", **over})


def pose(i: int) -> np.ndarray:
    """Frame i of a flight away from the sensor: the window shrinks from 32 to 24 px at i ~ 12."""
    return pose_matrix((0.02 * i, 51.0 + 1.2 * i, 50.0 - 0.01 * i), (-90.0 + 3.0 * i, 1.0, -2.0 * i))


def frames(r: Renderer, idx) -> list:
    return [r.render(pose(i), seed=i, gate_start_m=45.0 + 1.2 * i) for i in idx]


def assert_same(a, b):
    assert a.window_px == b.window_px
    for x, y in [(a.signal_photons, b.signal_photons), (a.background_rate_hz, b.background_rate_hz),
                 (a.truth.coverage, b.truth.coverage), (a.truth.range_map_m, b.truth.range_map_m)]:
        np.testing.assert_array_equal(x, y)


@pytest.fixture(scope="module")
def traced():
    """The reference: 20 frames traced every frame (no dr.freeze)."""
    r = Renderer(scenario())
    r._freeze = False
    out = frames(r, range(20))
    assert {res.window_px[2] for res in out} == {24, 32}  # the flight crosses a window size
    return out


def test_freeze_is_the_default_and_the_environment_turns_it_off(monkeypatch):
    monkeypatch.delenv(FREEZE_ENV, raising=False)
    assert freeze_enabled()
    monkeypatch.setenv(FREEZE_ENV, "0")
    assert not freeze_enabled()
    monkeypatch.setenv(FREEZE_ENV, "1")
    assert freeze_enabled()


def test_replays_through_window_sizes_gates_and_seeds_equal_tracing(traced):
    r = Renderer(scenario())
    assert r._freeze
    out = frames(r, range(20))
    for a, b in zip(out, traced):
        assert_same(a, b)
    assert set(r._kernels) == {24, 32} and all(f.n_recordings == 1 for f in r._kernels.values())
    assert r.freeze_fallbacks == 0
    assert gc.isenabled()  # paused during each frozen call only


def test_other_renderers_made_and_freed_between_replays(traced):
    """Record with A, build renderer B (its Mitsuba objects join Dr.Jit's registry, which
    a frozen call traverses: A records again), free B (A's first recording fits again)."""
    gc.collect()  # the renderers of earlier tests are gone: the registry holds A's objects only
    a = Renderer(scenario())
    out = frames(a, range(3))
    rec = a._kernels[32].n_recordings
    b = Renderer(scenario())
    assert_same(b.render(pose(3), seed=3, gate_start_m=45.0 + 1.2 * 3), traced[3])
    out += frames(a, range(3, 6))
    assert a._kernels[32].n_recordings == rec + 1
    del b
    gc.collect()  # a renderer is freed by the cyclic collector (its kernels hold it)
    out += frames(a, range(6, 9))
    assert a._kernels[32].n_recordings == rec + 1  # replayed its first recording
    for x, y in zip(out, traced):
        assert_same(x, y)
    assert a.freeze_fallbacks == 0


class StrayBsdfRenderer(Renderer):
    """A renderer that makes a Mitsuba BSDF outside any scene while its kernels are traced
    (while ``stray`` is set): Dr.Jit's registry then holds an object that the frozen
    call's inputs do not reach, and Dr.Jit refuses to record."""

    stray: list | None = None

    def _transient(self, sid, w, inputs):
        if self.stray is not None:
            self.stray.append(self.mi.load_dict({"type": "diffuse"}))
        return super()._transient(sid, w, inputs)


def test_refused_frozen_calls_are_traced_with_the_same_bytes(traced, monkeypatch):
    """Dr.Jit refuses the recordings (a real refusal: its registry holds a BSDF that no
    input reaches); those frames are traced, the same bytes; once the stray BSDF is
    gone and the back-off is over, the window is frozen again and replays."""
    import sim.render as render

    monkeypatch.setattr(render, "REFUSAL_BACKOFF_FRAMES", 3)
    gc.collect()
    r = StrayBsdfRenderer(scenario())
    r.stray = []
    out = frames(r, range(2))
    assert r.freeze_fallbacks == 1 and not r._kernels  # refused, then traced (back-off)
    assert "virtual function call" in str(r.last_refusal.__cause__ or r.last_refusal.__context__)
    out += frames(r, range(2, 4))  # the back-off over: refused again (the BSDF lives)
    assert r.freeze_fallbacks == 2
    r.stray = None  # the stray BSDF is freed
    gc.collect()
    out += frames(r, range(4, 10))
    assert r.freeze_fallbacks == 2 and r._kernels[32].n_recordings == 1  # frozen, replayed
    for a, b in zip(out, traced):
        assert_same(a, b)


def test_dr_jit_work_on_another_thread_leaves_the_frames_alone(traced):
    """Dr.Jit array work (no Mitsuba objects) on another thread while frames record and
    replay their kernels (the pipelined finish stage's case): no refusal, the same bytes."""
    import threading

    import drjit as dr

    r = Renderer(scenario())
    stop, done = threading.Event(), [0]

    def work():
        rng = np.random.default_rng(0)
        while not stop.is_set():
            x = r.mi.Float(rng.random(4096).astype(np.float32))
            dr.eval(dr.sum(dr.exp(-x) * x + 1.0))
            done[0] += 1

    t = threading.Thread(target=work, daemon=True)
    t.start()
    try:
        out = frames(r, range(20))  # records the 32 and 24 px kernels, replays them
    finally:
        stop.set()
        t.join()
    assert done[0] > 100 and r.freeze_fallbacks == 0
    for a, b in zip(out, traced):
        assert_same(a, b)


def test_vertex_writes_are_traced_and_equal(traced):
    """Blades moving relative to the body write vertices every frame: traced, same bytes."""
    from sim.targets import from_config

    scn = scenario()
    blades = from_config(scn.target.model_copy(update={"propeller_blur": "blades"}))
    outs = []
    for freeze in (True, False):
        r = Renderer(scn, blades)
        r._freeze = freeze
        outs.append([r.render(pose(0), t_s=1e-3 * i, seed=i) for i in range(3)])
        assert not r._kernels  # nothing recorded
    for a, b in zip(*outs):
        assert_same(a, b)


def test_store_is_the_same_with_and_without_freeze(tmp_path, monkeypatch):
    """Same seed, same bytes: a store simulated with dr.freeze on and off."""
    from sim.simulate import simulate
    from sim.store import manifest

    scn = sim.load_scenario(SCENE)
    paths = {}
    for flag in ("1", "0"):
        monkeypatch.setenv(FREEZE_ENV, flag)
        paths[flag] = simulate(scn, tmp_path / f"freeze{flag}", frames=4, progress=False).path
    assert manifest(paths["1"]) == manifest(paths["0"])


def test_an_interrupt_inside_a_frozen_call_is_not_taken_for_a_refusal():
    """Dr.Jit reports an exception raised inside a frozen call as a RuntimeError caused by
    it: a Ctrl-C there must stop the run, not be traced again as a refused replay."""
    from sim.render import _interrupt_in

    def wrapped(inner):
        try:
            try:
                raise inner
            except BaseException as e:
                raise RuntimeError("drjit.freeze: the function raised") from e
        except RuntimeError as outer:
            return outer

    ki = KeyboardInterrupt()
    assert _interrupt_in(wrapped(ki)) is ki
    assert _interrupt_in(wrapped(ValueError("registry"))) is None
    assert _interrupt_in(RuntimeError("The number of registry entries did not match")) is None
