"""Follow one press through the daemon, from the edge to ``base_pose``, and count what it crosses.

    .venv/bin/python tests/trace_press.py [--presses 3] [--json]

An in-process ``Daemon`` with its default configuration (geometric estimator, speculation on,
recording to a temporary folder), on real zenoh over loopback. The device is a scripted reader
(the ``reader=`` the daemon takes): a still stylus at each of a few spread-out places, pressed there;
the headset and fingertip stream over zenoh from this process, consistent with one T_W_D. Five
presses are made untraced; each later press (the 6th on, the first with a base pose) is traced.

For a traced press, the streams first run past the press time and stop, so nothing but the press
is left for the daemon to do; then the button-1 edge is handed to the daemon's listener (this
script's device thread: the daemon's reader thread), and 10 ms later the debounced event, as the
reader does; the trace ends when the daemon puts the ``base_pose`` sample (a publisher of this
script's own zenoh stand-in session records the put). ``sys.settrace`` on those two threads (the
device thread and the daemon's worker) notes, in order, the project file each runs in: the file
of the innermost frame that is project code (not this script, not the standard library or site
packages). Counted, both threads together:

- ``files``: the distinct project files entered;
- ``re_entries``: moves into a file the thread had already left (a return to it, or a new call);
- ``calls_back``: the re-entries that were a new call into such a file, not a return.

Each is given for every project file and for ``daemon/`` alone (the shell and the core; moves
into other parts count as staying in the caller's file), and again with loops counted once: a
stretch of moves repeated right after itself (a capture converting each of its samples) is one.

The figures depend only on what the code does between the edge and the put, not on its names: the
script touches the daemon only through ``Daemon(cfg, reader=..., zenoh_conf=...)``, its listener,
``start`` and ``stop``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import zenoh
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hapticalign.core import StylusState  # noqa: E402
from hapticalign.daemon.wire.config import load_config  # noqa: E402
from hapticalign.drivers.events import ButtonEdge, ButtonEvent  # noqa: E402
from hapticalign.stylus import NOMINAL_FINGERTIP_OFFSET_P  # noqa: E402
from hapticalign.zenoh_config import build_config, loopback_endpoint  # noqa: E402

STYLUS_HZ = 500.0
XR_HZ = 60.0
DEBOUNCE_S = 0.010
_SELF = str(Path(__file__).resolve())
OPAQUE = str(ROOT / "hapticalign" / "models") + os.sep   # set by --inside-estimator to None
_SKIP = (str(ROOT / ".venv"), "<")


def _project(path: str) -> bool:
    return path.startswith(str(ROOT)) and path != _SELF and not path.startswith(_SKIP)


def _rel(path: str) -> str:
    return os.path.relpath(path, ROOT)


class Tracer:
    """File-level trace of the watched threads while armed (see the module doc)."""

    def __init__(self):
        self.armed = False
        self.watched: set[int] = set()
        self._lock = threading.Lock()
        self.reset()

    def reset(self):
        self.seq: dict[int, list[tuple[str, str]]] = {}   # thread -> [(event, file)] at each change of file
        self.current: dict[int, str | None] = {}
        self.inside: dict[int, object] = {}   # thread -> the frame of an opaque file it is in

    def _nearest(self, frame) -> str | None:
        while frame is not None:
            fn = frame.f_code.co_filename
            if _project(fn):
                return fn
            frame = frame.f_back
        return None

    def _move(self, ident: int, to: str | None, how: str, start_frame) -> None:
        if ident not in self.current:
            self.current[ident] = self._nearest(start_frame)
            self.seq[ident] = [("start", self.current[ident])] if self.current[ident] else []
        if to is not None and to != self.current[ident]:
            self.seq[ident].append((how, to))
        if to is not None:
            self.current[ident] = to

    def global_trace(self, frame, event, arg):
        if not self.armed:
            return None
        ident = threading.get_ident()
        if ident not in self.watched:
            name = threading.current_thread().name
            if "worker" not in name:
                return None
            with self._lock:
                self.watched.add(ident)
        fn = frame.f_code.co_filename
        if not _project(fn) or self.inside.get(ident) is not None:
            return None
        self._move(ident, fn, "call", frame.f_back)
        frame.f_trace_lines = False
        if OPAQUE and fn.startswith(OPAQUE):
            self.inside[ident] = frame   # the estimator is one step: what it does inside is its own
        return self.local_trace

    def local_trace(self, frame, event, arg):
        if event == "return" and self.armed:
            ident = threading.get_ident()
            if self.inside.get(ident) is frame:
                self.inside[ident] = None
            self._move(ident, self._nearest(frame.f_back), "return", frame.f_back)
        return self.local_trace

    def figures(self, only: str | None = None, loops: bool = False) -> dict:
        """The counts; with ``only`` (a folder), moves to files outside it are left out (the
        caller's file stands for them); with ``loops``, a stretch of moves repeated right after
        itself (a loop calling the same helpers for each element) counts once."""
        files: set[str] = set()
        re_entries = calls_back = 0
        per_thread = {}
        for ident, seq in self.seq.items():
            if only is not None:
                kept = []
                for how, f in seq:
                    if f.startswith(only) and (not kept or kept[-1][1] != f):
                        kept.append((how, f))
                seq = kept
            if loops:
                seq = _without_repeats(seq)
            left: set[str] = set()
            prev = None
            r = c = 0
            for how, f in seq:
                files.add(f)
                if prev is not None:
                    left.add(prev)
                if how != "start" and f in left:
                    r += 1
                    c += how == "call"
                prev = f
            re_entries += r
            calls_back += c
            per_thread[ident] = {"moves": len(seq), "re_entries": r, "calls_back": c,
                                 "files": sorted({_rel(f) for _, f in seq})}
        return {"files": len(files), "re_entries": re_entries, "calls_back": calls_back,
                "file_list": sorted(_rel(f) for f in files), "threads": list(per_thread.values())}


def _without_repeats(seq: list) -> list:
    """``seq`` with every stretch (up to 8 moves) that repeats right after itself kept once."""
    seq = list(seq)
    changed = True
    while changed:
        changed = False
        for n in range(1, 9):
            i = 0
            while i + 2 * n <= len(seq):
                if seq[i:i + n] == seq[i + n:i + 2 * n]:
                    del seq[i + n:i + 2 * n]
                    changed = True
                else:
                    i += 1
    return seq


TRACER = Tracer()


class ScriptedReader:
    """The daemon's device: a still stylus at the place the script sets, states at STYLUS_HZ."""

    def __init__(self):
        self.listeners = []
        self.connected = True
        self.report_edges = False
        self._stop = threading.Event()
        self._run = threading.Event()
        self.position = np.zeros(3)
        self.rotation = Rotation.identity()
        self.buttons = 0
        self.seq = 0
        self.offset_ns = 123_456_789   # the device's clock against the host's
        self._events: list = []   # button events to hand over on this reader's thread
        self._thread = threading.Thread(target=self._loop, name="ha-reader", daemon=True)

    def add_listener(self, fn):
        self.listeners.append(fn)

    def stats(self):
        return {"states": self.seq}

    def start(self):
        self._thread.start()

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2.0)

    def state(self, host_ns: int) -> StylusState:
        self.seq += 1
        return StylusState(host_ns + self.offset_ns, host_ns, self.position.copy(), self.rotation, self.buttons, 0, self.seq)

    def _emit(self, event):
        for fn in self.listeners:
            fn(event)

    def _loop(self):
        TRACER.watched.add(threading.get_ident())   # the daemon's reader side: this thread
        period = 1.0 / STYLUS_HZ
        while not self._stop.is_set():
            while self._events:
                self._emit(self._events.pop(0))
            if self._run.is_set():
                self._emit(self.state(time.monotonic_ns()))
            time.sleep(period)

    # the script's side
    def pause(self):
        self._run.clear()
        time.sleep(2 / STYLUS_HZ)

    def resume(self):
        self._run.set()

    def send(self, event):
        """Hand ``event`` to the daemon from the reader's thread, as a reader does."""
        self._events.append(event)


class Headset:
    """HMD and fingertip samples on zenoh, the fingertip where T_W_D puts the stylus's fingertip."""

    def __init__(self, session, prefix: str, T_W_D: tuple[Rotation, np.ndarray], reader: ScriptedReader):
        self.hmd = session.declare_publisher(f"{prefix}/xr/hmd")
        self.tip = session.declare_publisher(f"{prefix}/xr/fingertip")
        self.R, self.t = T_W_D
        self.reader = reader
        self._run = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        while not self._stop.is_set():
            if self._run.is_set():
                now = time.monotonic_ns()
                r = self.reader
                tip = self.R.apply(r.position + r.rotation.apply(NOMINAL_FINGERTIP_OFFSET_P)) + self.t
                q = (self.R * r.rotation).as_quat().tolist()
                self.hmd.put(json.dumps({"t_ns": now, "position": [0.0, 1.6, 0.3], "orientation": [0, 0, 0, 1]}))
                self.tip.put(json.dumps({"t_ns": now, "position": tip.tolist(), "orientation": q, "tracked": True}))
            time.sleep(1.0 / XR_HZ)

    def pause(self):
        self._run.clear()
        time.sleep(2 / XR_HZ)

    def resume(self):
        self._run.set()

    def stop(self):
        self._stop.set()


class PutWatch:
    """zenoh.open for the daemon: its session, whose ``base_pose`` publisher ends a trace at its put."""

    def __init__(self):
        self.puts = 0
        self.done = threading.Event()
        self._open = zenoh.open

    def open(self, conf):
        return _Session(self._open(conf), self)


class _Session:
    def __init__(self, zs, watch):
        self._zs, self._watch = zs, watch

    def declare_publisher(self, key, **kw):
        pub = self._zs.declare_publisher(key, **kw)
        return _Publisher(pub, self._watch) if str(key).endswith("/base_pose") else pub

    def __getattr__(self, name):
        return getattr(self._zs, name)


class _Publisher:
    def __init__(self, pub, watch):
        self._pub, self._watch = pub, watch

    def put(self, payload, **kw):
        self._pub.put(payload, **kw)
        if TRACER.armed:
            TRACER.armed = False
            self._watch.done.set()
        self._watch.puts += 1

    def undeclare(self):
        self._pub.undeclare()


def places(n: int, rng) -> list[tuple[np.ndarray, Rotation]]:
    """``n`` stylus poses T_D_P ≥ 6 cm apart, turned about all three axes."""
    out = []
    while len(out) < n:
        p = rng.uniform([-0.08, -0.05, -0.06], [0.08, 0.07, 0.06])
        if all(np.linalg.norm(p - q) > 0.06 for q, _ in out):
            out.append((p, Rotation.from_rotvec(rng.uniform(-0.6, 0.6, 3))))
    return out


def run(n_traced: int) -> list[dict]:
    rng = np.random.default_rng(7)
    ep = loopback_endpoint()
    station = "trace" + uuid.uuid4().hex[:6]
    records = tempfile.mkdtemp(prefix="trace-press-")
    cfg = load_config(environ={}, flags={"station": station, "zenoh": {"listen": [ep]},
                                         "recording": {"dir": records}, "session": {"state_dir": records}})
    from hapticalign.daemon.service import daemon as service
    watch = PutWatch()
    zenoh.open = watch.open   # undone below
    reader = ScriptedReader()
    threading.settrace(TRACER.global_trace)
    daemon = service.Daemon(cfg, reader=reader, zenoh_conf=build_config(listen=[ep], shared_memory=False))
    figures = []
    try:
        daemon.start()
        xr = watch._open(build_config(connect=[ep]))
        headset = Headset(xr, cfg.prefix, (Rotation.from_euler("xyz", [10, -80, 5], degrees=True), np.array([0.1, 0.9, -0.4])), reader)
        reader.resume()
        headset.resume()
        time.sleep(1.5)   # zenoh connected, clock offsets learnt
        for i, (p, R) in enumerate(places(5 + n_traced, rng)):
            reader.position, reader.rotation = p, R
            time.sleep(0.4)   # still, with samples, for the windows before the press
            traced = i >= 5
            host = time.monotonic_ns()
            reader.buttons = 1
            press_state = reader.state(host)
            time.sleep(0.03)
            if traced:
                reader.pause()
                headset.pause()
                time.sleep(0.02)
                TRACER.reset()
                watch.done.clear()
                TRACER.armed = True
            reader.send(ButtonEdge(1, True, press_state.device_time_ns, host, press_state))
            time.sleep(DEBOUNCE_S)
            reader.send(ButtonEvent(1, True, press_state.device_time_ns, host + int(DEBOUNCE_S * 1e9), press_state))
            if traced:
                if not watch.done.wait(5.0):
                    TRACER.armed = False
                    raise SystemExit(f"press {i + 1}: no base_pose put within 5 s")
                daemon_dir = str(ROOT / "hapticalign" / "daemon") + os.sep
                figures.append({"all": TRACER.figures(), "daemon": TRACER.figures(daemon_dir),
                                "all_loops_once": TRACER.figures(loops=True),
                                "daemon_loops_once": TRACER.figures(daemon_dir, loops=True)})
                reader.resume()
                headset.resume()
            time.sleep(0.1)
            reader.buttons = 0
            time.sleep(0.15)
        headset.stop()
        xr.close()
    finally:
        threading.settrace(None)
        daemon.stop()
        reader.stop()
        zenoh.open = watch._open
    return figures


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presses", type=int, default=3, help="traced presses (the 6th on) [3]")
    ap.add_argument("--json", action="store_true", help="print every traced press's figures as JSON")
    ap.add_argument("--inside-estimator", action="store_true",
                    help="follow the estimator's own calls too (by default a call into models/ is one step)")
    args = ap.parse_args(argv)
    global OPAQUE
    if args.inside_estimator:
        OPAQUE = None
    figures = run(args.presses)
    if args.json:
        print(json.dumps(figures, indent=1))
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    for k, f in enumerate(figures):
        print(f"press {6 + k}:")
        for name, what in (("all", "every project file"), ("daemon", "daemon/ alone"),
                           ("all_loops_once", "every project file, loops once"), ("daemon_loops_once", "daemon/ alone, loops once")):
            x = f[name]
            print(f"  {what}: {x['files']} files, {x['re_entries']} re-entries ({x['calls_back']} calls back)")
    print(f"files of press 6: {', '.join(figures[0]['all']['file_list'])}")
    print(f"({stamp})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
