"""A finishing process: each frame's finish (:class:`sim.finish.FrameFinisher`: detector,
reconstruction, truth, and the store's encoding) in a child process, beside the render.

The render (Mitsuba, Dr.Jit) holds this process's GIL for much of a frame, so a finishing
*thread* runs at about half speed beside it and the pipeline costs what the serial chain
does. A child process has a GIL of its own: on two cores the render of frame i + 1 and the
finish of frame i then overlap.

What crosses (a socket pair, pickled): the scenario (JSON), the seed and the store's
:class:`sim.store.FrameEncoder` once; per frame the renderer's photons cut to the rendered
window (:attr:`sim.render.RenderResult.window_px`: the signal is exactly 0 outside it when
the receiver blur is off; the whole cube otherwise), the background map, the truth and the
blade states; back comes the encoded frame (:class:`sim.store.EncodedFrame`, ~0.3 MB) or,
without an encoder, its arrays. The caller keeps a few frames in flight
(:func:`sim.execution.pipelined`: one per finishing process, plus the one rendering), so
memory stays flat. The child imports NumPy modules only (no Mitsuba, no Dr.Jit) and is started with
``subprocess`` (fork + exec of a fresh interpreter: nothing of the parent's Dr.Jit threads
is inherited).

Errors in the child are raised in the parent as the same exception (type and message; the
child's traceback added as a note). The child never outlives the parent: it ends at the
end of its socket (the parent closed it or died) and, on Linux, is killed when the parent
dies (``PR_SET_PDEATHSIG``); it ignores SIGINT and SIGTERM, which the parent handles (a
Ctrl-C or ``kill`` of the process group then ends the run as in-process).

``python -m sim.finish_process FD PARENT_PID`` is the child's entry point.
"""
from __future__ import annotations

import json
import os
import pickle
import queue
import signal
import socket
import subprocess
import sys
import threading
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .blade_states import SignalStates
from .finish import FrameFinisher, RenderedFrame
from .scenario import Scenario, scenario_from_dict

HEAVY_MODULES = ("mitsuba", "drjit", "mitransient")
"""What the child must not import (its report, :attr:`FinishProcess.child_modules`, says)."""

CHILD_MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(64 << 20), "MALLOC_TRIM_THRESHOLD_": str(256 << 20)}
"""glibc malloc settings of the child: each frame's large temporaries (a 6.5 MB signal
cube, histogram buffers) come from the heap instead of fresh mmaps faulted in and unmapped
again (as the Dask workers' :data:`sim.execution.WORKER_MALLOC_ENV`); memory stays flat."""

_RESULT_FIELDS = ("background_rate_hz", "truth", "window_px", "render_time_s", "objects_center_px",
                  "objects_range_m", "backscatter")


@dataclass
class PackedFrame:
    """A :class:`sim.finish.RenderedFrame` as it crosses to the child: ``signal`` is the
    signal cube (H, W, K) float32 cut to ``crop`` = (x0, y0, x1, y1) (None: the whole
    cube), ``states_signal`` likewise each state's flux (J, H, W, K) (None: no states);
    ``fields`` the other attributes of the render result; ``shape`` the full (H, W, K)."""

    index: int
    time_s: float
    gate: object
    shape: tuple
    crop: tuple | None
    signal: np.ndarray
    states_signal: np.ndarray | None
    states_rest: tuple | None
    fields: dict


def _window(res, shape) -> tuple | None:
    x0, y0, w, h = (int(v) for v in res.window_px)
    H, W = shape[:2]
    x1, y1 = min(x0 + w, W), min(y0 + h, H)
    x0, y0 = max(x0, 0), max(y0, 0)
    return (x0, y0, max(x1, x0), max(y1, y0))


def pack(rendered: RenderedFrame, *, signal_in_window: bool) -> PackedFrame:
    """Cut ``rendered`` for the trip to the child. ``signal_in_window``: the renderer puts
    signal only inside ``window_px`` (no receiver blur), so the crop loses nothing."""
    res = rendered.result
    shape = tuple(res.signal_photons.shape)
    crop = _window(res, shape) if signal_in_window else None
    sig = res.signal_photons
    states = res.states
    st_sig = st_rest = None
    if crop is not None:
        x0, y0, x1, y1 = crop
        sig = np.ascontiguousarray(sig[y0:y1, x0:x1])
    if states is not None:
        st_sig = states.signal_photons
        if crop is not None and res.backscatter is None:  # each state's flux: signal (+ backscatter, everywhere)
            st_sig = np.ascontiguousarray(st_sig[:, y0:y1, x0:x1])
        st_rest = (states.background_rate_hz, states.pulse_state, st_sig.ndim == 4 and st_sig.shape[1:3] != shape[:2])
    return PackedFrame(rendered.index, rendered.time_s, rendered.gate, shape, crop, sig, st_sig, st_rest,
                       {k: getattr(res, k) for k in _RESULT_FIELDS})


def _paste(cut: np.ndarray, lead: tuple, shape: tuple, crop: tuple) -> np.ndarray:
    x0, y0, x1, y1 = crop
    out = np.zeros(lead + tuple(shape), cut.dtype)
    out[..., y0:y1, x0:x1, :] = cut
    return out


def unpack(p: PackedFrame) -> RenderedFrame:
    """The :class:`sim.finish.RenderedFrame` of ``p`` (dense cubes again, bit for bit)."""
    sig = p.signal if p.crop is None else _paste(p.signal, (), p.shape, p.crop)
    states = None
    if p.states_signal is not None:
        bg, pulse_state, cut = p.states_rest
        st = _paste(p.states_signal, p.states_signal.shape[:1], p.shape, p.crop) if cut else p.states_signal
        states = SignalStates(st, bg, pulse_state)
    return RenderedFrame(p.index, p.time_s, p.gate, SimpleNamespace(signal_photons=sig, states=states, **p.fields))


class FinishProcessError(RuntimeError):
    """The finishing process ended without an answer (killed, out of memory, ...)."""


def _package_root() -> str:
    return str(Path(__file__).resolve().parent.parent)


class FinishProcess:
    """A child process finishing the frames of ``scn`` (seed ``seed``), in order.

    ``submit(rendered)`` hands it a :class:`sim.finish.RenderedFrame`; ``receive()``
    returns the oldest frame not yet received: ``(index, EncodedFrame, None)`` with
    ``encoder`` (:meth:`sim.store.SequenceWriter.encoder`), else ``(index, arrays,
    events)``, as :meth:`sim.pipeline.FrameSimulator.finish` gives them. The caller keeps at
    most a few frames in flight (:func:`sim.execution.pipelined`: two per process). Use as
    a context manager; :meth:`close` ends the child. ``signal_in_window``: the renderer's
    signal is 0 outside ``window_px`` (no receiver blur: ``not Renderer.blur_on``), so only
    the window crosses.
    """

    def __init__(self, scn: Scenario, seed: int, encoder=None, *, signal_in_window: bool = False):
        self.signal_in_window = bool(signal_in_window)
        parent, child = socket.socketpair()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([_package_root()] + [p for p in [env.get("PYTHONPATH")] if p])
        env.update(CHILD_MALLOC_ENV)
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "sim.finish_process", str(child.fileno()), str(os.getpid())],
                                          pass_fds=(child.fileno(),), env=env, stdin=subprocess.DEVNULL)
        finally:
            child.close()
        self._conn = Connection(parent.detach())
        self._ready = None
        self._send(("init", json.dumps(scn.model_dump(mode="json")), int(seed), encoder))

    def _send(self, obj) -> None:
        try:
            self._conn.send_bytes(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))
        except OSError:  # the child is gone: say why
            self._raise_dead()

    def _raise_dead(self):
        try:
            rc = self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            rc = None
        raise FinishProcessError(f"the finishing process (pid {self._proc.pid}) ended without an answer "
                                 f"(exit status {rc})") from None

    def _recv(self):
        try:
            kind, payload = pickle.loads(self._conn.recv_bytes())
        except (EOFError, OSError):
            self._raise_dead()
        if kind == "error":
            exc, tb = payload
            exc.add_note(f"(in the finishing process, pid {self._proc.pid}:)\n{tb}")
            raise exc
        return kind, payload

    @property
    def child_modules(self) -> list[str]:
        """Top-level modules the child had imported once ready (it reports them)."""
        self._wait_ready()
        return self._ready

    def _wait_ready(self) -> None:
        if self._ready is None:
            kind, payload = self._recv()
            assert kind == "ready", kind
            self._ready = payload

    def submit(self, rendered: RenderedFrame) -> None:
        self._send(("frame", pack(rendered, signal_in_window=self.signal_in_window)))

    def receive(self):
        self._wait_ready()
        return self._recv()[1]

    def close(self) -> None:
        """End the child (it stops at the end of its socket) and wait for it."""
        if self._conn is None:
            return
        try:
            self._conn.close()
        finally:
            self._conn = None
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # stuck in a frame: nothing of it is needed
                self._proc.kill()
                self._proc.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _die_with_parent(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the socket's end still ends the child
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(0)


def _picklable(exc: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # an exception that does not survive pickling: its type and message
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def child_main(fd: int, parent_pid: int) -> None:
    """The child's loop: finish each frame received, send it back; end at end of input."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent(parent_pid)
    conn = Connection(fd)
    inbox: queue.Queue = queue.Queue()

    def read() -> None:  # always drain the socket: the parent never blocks sending while we send
        try:
            while True:
                inbox.put(conn.recv_bytes())
        except (EOFError, OSError):
            inbox.put(None)

    def send(kind, payload) -> None:
        conn.send_bytes(pickle.dumps((kind, payload), protocol=pickle.HIGHEST_PROTOCOL))

    threading.Thread(target=read, daemon=True).start()
    try:
        first = inbox.get()
        if first is None:
            return
        _, scenario_json, seed, encoder = pickle.loads(first)
        try:
            finisher = FrameFinisher(scenario_from_dict(json.loads(scenario_json)), seed=seed)
        except Exception as exc:
            send("error", (_picklable(exc), traceback.format_exc()))
            return
        send("ready", sorted({m.split(".")[0] for m in sys.modules}))
        while True:
            msg = inbox.get()
            if msg is None:
                return
            try:
                rendered = unpack(pickle.loads(msg)[1])
                i = rendered.index
                data, events = finisher.finish(i, rendered)
                out = (i, encoder.encode(i, data, events), None) if encoder is not None else (i, data, events)
            except Exception as exc:
                send("error", (_picklable(exc), traceback.format_exc()))
                continue
            send("frame", out)
    except (BrokenPipeError, ConnectionResetError):  # the parent went away
        return


if __name__ == "__main__":
    child_main(int(sys.argv[1]), int(sys.argv[2]))
