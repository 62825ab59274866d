"""``hapticalign demo`` (= ``make demo``): the whole product end to end on one machine, in under a minute.

Three processes meet over zenoh on loopback: the simulated scene (``hapticalign sim scene``: the
Touch on a real pty, the headset on zenoh, one seeded world), the daemon (``hapticalign daemon``,
reading the pty through the driver layer and the headset streams through zenoh), and this process,
an independent zenoh subscriber waiting for the final ``<prefix>/base_pose``. The scripted user
presses 8 times and taps button 2 to finish; with ``--checks N`` it then makes N check presses
for the drift watch (``demo/checks.py``). Then the daemon is stopped with SIGTERM (its MCAP is
finished), the session file is read back with the mcap reader, the accepted presses in it are
re-estimated with every other available method, and a summary is printed: truth vs estimate (mm,
deg), σ, per-press residuals and rejections, the MCAP path.

Exit status 0 when every part worked (both processes started and stopped cleanly, a final base
pose arrived over zenoh, the recording reads back complete), 1 otherwise, with the reason.
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from hapticalign.conventions import axis_map
from hapticalign.core import Pose, pose_error, press_from_json
from hapticalign.daemon.wire import payloads
from hapticalign.recording.reader import read_recording
from hapticalign.demo import checks as demo_checks
from hapticalign.demo.restart import restart_check
from hapticalign.demo.summary import format_summary, starvation
from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import get_estimator
from hapticalign.models.estimators.closed_form import kabsch
from hapticalign.sim_devices.scene_args import open_session
from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.sim_devices.scene_args import DEFAULT_NOISE, NOISE_PROFILES

DEFAULT_STATION = "demo"
DEFAULT_METHOD = "geometric"
DEFAULT_TIMEOUT_S = 55.0
METHODS = ("geometric", "deterministic", "network")
CONVENTION = "openxr"
# The demo's XR app keeps a spatial anchor (docs/daemon.md, "the anchor pattern"): its HMD samples
# carry this world_id at every launch, so the restarted daemon's stored pose is valid at once.
ANCHOR_ID = "demo-anchor"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=1, help="scenario seed: device placement, user, press script (default 1)")
    parser.add_argument("--method", default=None, help=f"the daemon's estimator (default: the daemon's, {DEFAULT_METHOD})")
    parser.add_argument("--record-dir", default=None, metavar="DIR", help="where the session MCAP goes (default: a new temporary folder)")
    parser.add_argument("--listen", default=None, metavar="ENDPOINT",
                        help="zenoh endpoint the scene listens on and the others connect to (default tcp/127.0.0.1:<free port>)")
    parser.add_argument("--station", default=DEFAULT_STATION, help=f"station name (default {DEFAULT_STATION})")
    parser.add_argument("--noise", choices=NOISE_PROFILES, default=DEFAULT_NOISE,
                        help=f"the scene's measurement noise profile (default {DEFAULT_NOISE}: the measured hand-tracking "
                             "error structure, what a real headset gives; low: 1 mm white jitter only)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help=f"give up after this many seconds (default {DEFAULT_TIMEOUT_S:g})")
    parser.add_argument("--json", action="store_true", help="print one JSON object (truth, estimate, mcap, ...) instead of the text summary")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (pty link, process logs)")
    parser.add_argument("--restart", action="store_true",
                        help="then start the daemon again: it must publish the stored calibration (restored: true) at once")
    demo_checks.add_arguments(parser)


class DemoFailure(Exception):
    """A part of the demo that did not work; the message says which and why."""


class _Lines:
    """Reads a child's stdout JSON lines on a thread."""

    def __init__(self, stream):
        self.q: queue.Queue = queue.Queue()
        self.last_stats: dict | None = None   # the scene's latest ``stats`` line (not queued)
        self._t = threading.Thread(target=self._pump, args=(stream,), daemon=True)
        self._t.start()

    def _pump(self, stream) -> None:
        for line in stream:
            line = line.strip()
            if line.startswith("{"):
                try:
                    event = json.loads(line)
                except ValueError:
                    continue
                if event.get("event") == "stats":
                    self.last_stats = event
                else:
                    self.q.put(event)
        self.q.put(None)

    def next_event(self, timeout: float) -> dict | None:
        try:
            return self.q.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None


class _Observer:
    """The independent zenoh subscriber: base_pose and status as the XR app would see them."""

    def __init__(self, session, prefix: str):
        self.final = threading.Event()
        self.base_poses: list[dict] = []
        self.last_status: dict | None = None
        self.first_arrival_ns: int | None = None
        self._lock = threading.Lock()
        self._subs = [
            session.declare_subscriber(f"{prefix}/base_pose", self._on_pose),
            session.declare_subscriber(f"{prefix}/status", self._on_status),
        ]

    def _on_pose(self, sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.base_poses.append(msg)
        if msg.get("final"):
            self.final.set()

    def _on_status(self, sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.last_status = msg

    def final_pose(self, first: bool = False) -> dict | None:
        """The last final pose (a refined one once check presses refined it), or the session's (``first``)."""
        with self._lock:
            finals = [m for m in self.base_poses if m.get("final")]
            return (finals[0] if first else finals[-1]) if finals else None


def _python_cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "hapticalign", *args]


def _stop(proc: subprocess.Popen | None, timeout: float = 10.0) -> int | None:
    if proc is None:
        return None
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    return proc.returncode


def _tail(path: Path, n: int = 15) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join("    " + line for line in lines[-n:])


def _finite(v, scale: float = 1.0, nd: int = 3) -> float | None:
    """A rounded float, or None for missing / NaN / inf (the JSON output stays strict JSON)."""
    if v is None or not np.isfinite(float(v)):
        return None
    return round(float(v) * scale, nd)


def _mm(values) -> list[float | None]:
    return [_finite(v, 1e3, 2) for v in values]


def _std_to_internal(std_ext) -> list:
    """Per-axis σ published in the CONVENTION's axes -> internal {W} axes (a signed permutation)."""
    values = [np.nan if v is None else float(v) for v in std_ext]
    return [None if not np.isfinite(v) else float(v) for v in np.abs(axis_map(CONVENTION)) @ np.array(values)]


def _pose_json(pose: Pose) -> dict:
    return {"position_m": [round(float(v), 6) for v in pose.translation],
            "orientation_xyzw": [round(float(v), 6) for v in pose.quat_xyzw]}


def _error_json(est: Pose, truth: Pose) -> dict:
    dpos, angle = pose_error(est, truth)
    return {"position_error_mm": round(float(np.linalg.norm(dpos)) * 1e3, 2),
            "position_error_xyz_mm": _mm(dpos), "rotation_error_deg": round(angle, 3)}


def _reestimate(presses_json: list[dict], methods, truth: Pose) -> dict:
    """Each method on the captured presses (internal {W}); failures are reported, not raised."""
    presses = [press_from_json(p, i) for i, p in enumerate(presses_json)]
    out = {}
    for name in methods:
        t0 = time.perf_counter()
        try:
            est = get_estimator(name).estimate(presses)
        except Exception as exc:  # an unavailable model or a degenerate set is a result to report
            out[name] = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            continue
        out[name] = {"ok": True, **_error_json(est.pose, truth),
                     "position_std_mm": _mm(est.position_std_m),
                     "rotation_std_deg": [_finite(v) for v in est.rotation_std_deg],
                     "estimate_ms": round((time.perf_counter() - t0) * 1e3, 2)}
    return out


def _oracle(presses_json: list[dict], fingertip_offset_P, truth: Pose) -> dict | None:
    """What no method could beat on these presses: the rigid fit (Kabsch) of the captured
    fingertips to the stylus points with the user's true fingertip offset (bench/oracle.py's
    oracle), its error to the truth."""
    if fingertip_offset_P is None or len(presses_json) < 3:
        return None
    o = np.asarray(fingertip_offset_P, dtype=float)
    presses = [press_from_json(p, i) for i, p in enumerate(presses_json)]
    a = np.array([p.pen_position + p.pen_orientation.apply(o) for p in presses])
    b = np.array([p.fingertip_position for p in presses])
    return _error_json(kabsch(a, b), truth)


def _read_session(path: Path) -> dict:
    rec = read_recording(path)
    captures = [m.message for m in rec.messages("/capture")]
    return {
        "path": str(path),
        "complete": rec.complete,
        "warnings": rec.warnings,
        "messages": rec.message_count,
        "topics": {t: i.count for t, i in sorted(rec.topics.items())},
        "captures": captures,
        "base_poses": [m.message for m in rec.messages("/base_pose")],
    }


def run_demo(args) -> dict:
    """Run the demo; returns the result object (``ok`` False with ``error`` when a part failed)."""
    t_start = time.monotonic()
    deadline = t_start + args.timeout + demo_checks.SECONDS_PER_PRESS * max(0, args.checks)
    work = Path(tempfile.mkdtemp(prefix="hapticalign-demo-"))
    record_dir = Path(args.record_dir) if args.record_dir else work / "records"
    record_dir.mkdir(parents=True, exist_ok=True)
    endpoint = args.listen or loopback_endpoint()
    prefix = f"hapticalign/{args.station}"
    link = work / "touch"
    scene_log, daemon_log = work / "scene.log", work / "daemon.log"
    result: dict = {"ok": False, "seed": args.seed, "noise": args.noise, "station": args.station, "endpoint": endpoint,
                    "record_dir": str(record_dir), "work_dir": str(work), "bump_at_check": args.bump_at_check}
    scene = daemon = lines = None
    try:
        if demo_checks.check_arguments(args):
            raise DemoFailure(demo_checks.check_arguments(args))
        with open_session(build_config(connect=[endpoint], listen=[])) as session:
            # The scene listens; it holds its world still until the daemon's liveliness token appears.
            with open(scene_log, "w") as slog:
                scene = subprocess.Popen(
                    _python_cli("sim", "scene", "--seed", str(args.seed), "--noise", args.noise, "--link", str(link),
                                "--station", args.station, "--listen", endpoint, "--convention", CONVENTION,
                                "--anchor-id", ANCHOR_ID,
                                "--wait-for-daemon", str(max(5.0, args.timeout - 10)), "--settle", "1.0",
                                "--linger", "3.0", *demo_checks.scene_arguments(args)),
                    stdout=subprocess.PIPE, stderr=slog, text=True)
            lines = _Lines(scene.stdout)
            ready = lines.next_event(min(20.0, deadline - time.monotonic()))
            if not ready or ready.get("event") != "ready":
                raise DemoFailure(f"the scene did not start (log {scene_log}):\n{_tail(scene_log)}")
            truth = payloads.pose_from_message(ready["truth"], convention=CONVENTION)
            result.update(truth={"convention": "internal", **_pose_json(truth)},
                          truth_openxr=ready["truth"], press_times_s=ready["press_times_s"])

            observer = _Observer(session, prefix)
            env = dict(os.environ, HAPTICALIGN_SESSION_FINISH_COUNT=str(
                demo_checks.finish_count(args, len(ready["press_times_s"]))))
            env.pop("HAPTICALIGN_CONFIG", None)
            # a state directory of its own: a calibration stored by an earlier demo is not restored into this one
            env["HAPTICALIGN_SESSION_STATE_DIR"] = str(work / "state")
            daemon_args = ["daemon", "--device", str(link), "--station", args.station, "--connect", endpoint,
                           "--record-dir", str(record_dir), "--convention", CONVENTION,
                           "--insecure"]   # the demo's own daemon, on a private loopback endpoint
            if args.method:
                daemon_args += ["--method", args.method]
            with open(daemon_log, "w") as dlog:
                daemon = subprocess.Popen(_python_cli(*daemon_args), stdout=dlog, stderr=subprocess.STDOUT,
                                          text=True, env=env)

            released = None
            while released is None:
                if daemon.poll() is not None:
                    raise DemoFailure(f"the daemon exited early with status {daemon.returncode}:\n{_tail(daemon_log)}")
                if time.monotonic() > deadline:
                    raise DemoFailure(f"the scene never saw the daemon come up; daemon log {daemon_log}:\n{_tail(daemon_log)}")
                released = lines.next_event(0.1) if scene.poll() is None or not lines.q.empty() else {}
            if released.get("event") != "released":
                raise DemoFailure(f"the scene stopped before the script started ({released.get('reason', 'exited')}); "
                                  f"scene log {scene_log}:\n{_tail(scene_log)}")
            while not observer.final.wait(0.1):
                if daemon.poll() is not None:
                    raise DemoFailure(f"the daemon exited early with status {daemon.returncode}:\n{_tail(daemon_log)}")
                if time.monotonic() > deadline:
                    st = observer.last_status or {}
                    starved = starvation(lines.last_stats)
                    raise DemoFailure(
                        (f"{starved}; so " if starved else "") +
                        f"no final base pose within {args.timeout:g} s (state {st.get('state')}, presses "
                        f"{st.get('presses')}, rejections {st.get('rejections')}); daemon log {daemon_log}:\n"
                        f"{_tail(daemon_log)}")
            if args.checks and not demo_checks.wait_for_script(scene, deadline):
                raise DemoFailure(f"the scene's check presses did not end within the timeout; scene log {scene_log}")
            final, last_final = observer.final_pose(first=True), observer.final_pose()
            # the daemon publishes its closing status right after the final pose
            settle = time.monotonic() + 1.0
            while time.monotonic() < settle and (observer.last_status or {}).get("state") == "collecting":
                time.sleep(0.05)
            status = observer.last_status or {}
        # The session file is finished when the session ends; SIGTERM closes the daemon cleanly.
        daemon_rc = _stop(daemon)
        scene_rc = _stop(scene)
        daemon = scene = None
        result.update(daemon_exit=daemon_rc, scene_exit=scene_rc)
        done = None
        while (event := lines.next_event(1.0)) is not None:
            done = event if event.get("event") == "done" else done
        device_stats = (status.get("device") or {}).get("stats") or {}
        result["links"] = {
            "touch_frames_written": ((done or {}).get("touch") or {}).get("frames_written"),
            "touch_frames_dropped": ((done or {}).get("touch") or {}).get("frames_dropped"),
            "daemon_frames": device_stats.get("frames"),
            "daemon_lost_frames": device_stats.get("lost_frames"),
            "hmd_published": ((done or {}).get("headset") or {}).get("hmd"),
            "fingertip_published": ((done or {}).get("headset") or {}).get("fingertip"),
            "touch_ticks_skipped": ((done or {}).get("touch") or {}).get("ticks_skipped"),
            "touch_max_late_ms": ((done or {}).get("touch") or {}).get("max_late_ms"),
            "headset_dropped_late": ((done or {}).get("headset") or {}).get("dropped_late"),
        }
        result["starved"] = starvation(done)
        if daemon_rc != 0:
            raise DemoFailure(f"the daemon did not stop cleanly (exit {daemon_rc}):\n{_tail(daemon_log)}")
        if scene_rc not in (0, None):
            raise DemoFailure(f"the scene did not stop cleanly (exit {scene_rc}):\n{_tail(scene_log)}")
        if args.restart:
            result["restart"] = restart_check(daemon_args, env, prefix, last_final, work / "daemon-restart.log",
                                              max(10.0, deadline - time.monotonic()))
            if not result["restart"]["ok"]:
                raise DemoFailure(f"restart: {result['restart'].get('error')}")

        est_pose = payloads.pose_from_message(final, convention=CONVENTION)
        method = final["method"]
        result["estimate"] = {
            "method": method, "convention": "internal", **_pose_json(est_pose), **_error_json(est_pose, truth),
            "n_presses": final["n_presses"], "session_id": final["session_id"],
            # published per axis of the openxr world; relabelled to internal {W} axes like everything here
            "position_std_mm": _mm(_std_to_internal(final["position_std_m"])),
            "rotation_std_deg": [_finite(v) for v in _std_to_internal(final["rotation_std_deg"])],
            "outliers": final.get("outliers", []), "warnings": final.get("warnings", []),
            "received_over_zenoh": True,
        }
        files = sorted(record_dir.glob(f"{args.station}-*.mcap"), key=lambda p: p.stat().st_mtime)
        wanted = [p for p in files if final["session_id"] and final["session_id"] in p.name] or files
        if not wanted:
            raise DemoFailure(f"no session recording in {record_dir}")
        mcap = _read_session(wanted[-1])
        result["mcap"] = mcap["path"]
        result["recording"] = {k: mcap[k] for k in ("complete", "warnings", "messages", "topics")}
        if not mcap["complete"]:
            raise DemoFailure(f"the recording {mcap['path']} is not complete: {mcap['warnings']}")

        residuals = final.get("residuals_m") or []
        presses, accepted_json, k = [], [], 0
        for cap in mcap["captures"]:
            row = {"index": cap.get("index"), "accepted": bool(cap.get("accepted")),
                   "reason": cap.get("reason") or "", "detail": cap.get("detail") or ""}
            if row["accepted"] and "press" in cap:
                row["residual_mm"] = (None if k >= len(residuals) or residuals[k] is None
                                      else round(residuals[k] * 1e3, 2))
                row["outlier"] = k in set(final.get("outliers", []))
                accepted_json.append(cap["press"])
                k += 1
            presses.append(row)
        result["presses"] = presses
        result["rejections"] = [p for p in presses if not p["accepted"]]
        if args.checks:
            result["checks"] = demo_checks.read_checks(record_dir, final["session_id"], truth, CONVENTION)
        others = [m for m in METHODS if m != method]
        result["methods"] = _reestimate(accepted_json, [method, *others], truth)
        result["oracle"] = _oracle(accepted_json, ready.get("fingertip_offset_P"), truth)
        recording_status = status.get("recording") or {}
        result["status"] = {"state": status.get("state"), "finish_reason": status.get("finish_reason"),
                            "malformed": (status.get("malformed") or {}).get("total"),
                            "recording_ok": recording_status.get("ok"), "recording_error": recording_status.get("error"),
                            "internal_errors": status.get("internal_errors"), "last_error": status.get("last_error")}
        if recording_status.get("ok") is False:
            raise DemoFailure(f"the daemon reported a recording error: {recording_status.get('error')}")
        result["ok"] = True
    except DemoFailure as exc:
        result["error"] = str(exc)
    except HapticAlignError as exc:
        result["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        _stop(daemon)
        _stop(scene)
        if lines is not None and "links" not in result:
            # a failed run: the scene's own counters say whether the Touch or the reader fell behind
            while (event := lines.next_event(1.0)) is not None:
                if event.get("event") == "done":
                    result["scene_stats"] = {k: event.get(k) for k in ("touch", "headset")}
        result["elapsed_s"] = round(time.monotonic() - t_start, 2)
        if not args.keep and result.get("ok"):
            if args.record_dir:
                shutil.rmtree(work, ignore_errors=True)
                result.pop("work_dir", None)
            else:  # the recording lives inside the work folder: keep it, drop the rest
                for log in (scene_log, daemon_log):
                    log.unlink(missing_ok=True)
    return result


def run(args) -> int:
    result = run_demo(args)
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(format_summary(result))
    return 0 if result.get("ok") else 1
