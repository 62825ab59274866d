"""The hostile-input and slow faults of ``hapticalign bench soak`` (issue 15), beside the ones in
``bench/soak.py``. Each is injected during (or between) calibrations by ``inject`` and judged by
``judge``; ``accounting`` counts for every calibration what the project promises never to lose.

- ``stamps``: fingertip samples stamped 3 s ahead of the headset clock and 2.5 s behind it, 0.3 s
  before presses 2 and 4, and absurd-but-valid ones (t_ns 1e15 and -1e18, a position 99 m away);
  survived when every press was accepted and each was refused with its reason (clock, late, schema, range);
- ``huge_ints``: 5,000-digit integers on both streams and as a ``cmd/start`` query payload,
  between presses; survived when each is refused as not_json, the query got a reply with an
  error, and no press was lost;
- ``big_flood``: a hostile local peer in a process of its own, at normal priority
  (``bench/flood_peer.py``): 10,000 payloads in about 2 s, 50 of 1 MB and 20 of 10 MB among them,
  every kind of malformed and absurd one; survived when the calibration finished with 0 stylus
  frames and 0 presses lost;
- ``frozen``: the Touch's writer freezes for 1.5 s after press 3 with its pty open (a press in that
  time is lost by design: the frozen device never sends it);
  survived when status showed ``device.state == "stalled"`` (``connected: false``) within 1 s,
  then streaming again, and the session finished;
- ``record_dir``: a second daemon is started on the same station setup but with a record dir that
  is a regular file; survived when it refused to start (exit 2) naming the path and the problem,
  while the running daemon calibrated on.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

NEW_FAULTS = ("stamps", "huge_ints", "big_flood", "frozen", "record_dir")
# Every fault the soak draws from: the first five are run by bench/soak.py itself, the rest here.
FAULTS = ("unplug", "zenoh", "flood", "sigkill", "xr_restart") + NEW_FAULTS
# Faults that lose stylus frames by design (the port is gone, the process killed): not in the totals.
LOSSY_FAULTS = ("unplug", "sigkill", "frozen")
HUGE = "9" * 5000


def _tip(t_ns, pos=(0.1, 1.0, -0.4)) -> bytes:
    return json.dumps({"t_ns": int(t_ns), "tracked": True, "position": list(pos), "confidence": 0.9}).encode()


def snapshot(st: dict | None) -> dict:
    """What ``accounting`` compares before and after a calibration, from one status message."""
    st = st or {}
    stats = (st.get("device") or {}).get("stats") or {}
    return {"lost_frames": int(stats.get("lost_frames", 0)), "internal_errors": int(st.get("internal_errors", 0)),
            "received": int(((st.get("streams") or {}).get("stylus") or {}).get("received", 0)),
            "xr_seq_gaps": sum(int(((st.get("streams") or {}).get(k) or {}).get("seq_gaps", 0)) for k in ("hmd", "fingertip"))}


def accounting(before: dict, st: dict | None, scene, n_presses: int) -> dict:
    """Stylus frames lost (the daemon's sequence gaps and the simulator's own drops, the larger),
    presses lost (script presses never captured, or rejected ``stale``: their samples or stylus
    states missing; a press the scenario put too close to another is its own rejection, not a
    loss), internal errors during this calibration."""
    after = snapshot(st)
    ts = scene.touch.stats()
    dropped = int(ts.get("frames_dropped", 0))
    presses = (st or {}).get("presses") or {}
    captured = int(presses.get("accepted", 0)) + int(presses.get("rejected", 0))
    stale = sum(1 for r in (st or {}).get("rejections", []) if r.get("reason") == "stale")
    return {"frames_lost": max(after["lost_frames"] - before["lost_frames"], dropped), "sim_frames_dropped": dropped,
            "sim_max_late_ms": ts.get("max_late_ms"), "sim_write_blocked": ts.get("write_blocked"),
            "presses_lost": max(0, n_presses - captured) + stale,
            # the headset's samples that never arrived (zenoh drops a DROP publisher's samples behind
            # a BLOCK flooder's on a full link), and how late the simulated headset itself published
            "xr_seq_gaps": sum(int((((st or {}).get("streams") or {}).get(k) or {}).get("seq_gaps", 0))
                               for k in ("hmd", "fingertip")) - before.get("xr_seq_gaps", 0),
            "sim_headset_late_ms": round(float(scene.headset.counts.get("late_ms_max", 0.0)), 1),
            "internal_errors": after["internal_errors"] - before["internal_errors"]}


def _put(soak, suffix: str, payload: bytes) -> None:
    soak.xr_session.put(f"{soak.prefix}/{suffix}", payload, encoding="application/json",
                        congestion_control=soak.monitor.zenoh.CongestionControl.BLOCK)


def inject(soak, fault: str, scene, press_t: list[float]) -> dict:
    """Inject ``fault`` during the calibration whose presses are due at ``press_t`` (monotonic s)."""
    wait = soak._wait_until
    obs: dict = {}
    if fault == "stamps":
        clock = lambda: time.monotonic_ns() + scene.headset.source_offset_ns   # noqa: E731 (the headset's own clock)
        wait(press_t[1] - 0.3)
        _put(soak, "xr/fingertip", _tip(clock() + 3_000_000_000))
        wait(press_t[3] - 0.3)
        for raw in (_tip(clock() - 2_500_000_000), _tip(1e15), _tip(-1e18), _tip(clock(), (0.0, 99.0, 0.0))):
            _put(soak, "xr/fingertip", raw)
        obs["sent"] = {"clock": 2, "late": 1, "schema": 1, "range": 1}
    elif fault == "huge_ints":
        wait(press_t[1] + 0.2)
        _put(soak, "xr/hmd", ('{"t_ns": %s, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}' % HUGE).encode())
        _put(soak, "xr/fingertip", ('{"t_ns": 1, "tracked": true, "position": [%s, 0, 0]}' % HUGE).encode())
        reply = None
        try:
            for r in soak.monitor.session.get(f"{soak.prefix}/cmd/start", payload=('{"reason": %s}' % HUGE).encode(), timeout=5.0):
                reply = json.loads((r.ok or r.err).payload.to_bytes())
        except Exception as exc:
            reply = {"exception": str(exc)}
        obs.update(sent={"not_json": 3}, reply=reply)
    elif fault == "big_flood":
        wait(press_t[1] + 0.2)
        obs.update(flood_peer(soak))
    elif fault == "frozen":
        wait(press_t[2] + 0.3)
        t0 = time.monotonic()
        scene.touch.faults.stall.append(((time.monotonic_ns() - scene.touch.started_ns) / 1e9, 1.5))
        seen = soak.monitor.wait_status(lambda s: s["device"].get("state") == "stalled", 2.0, poll=0.05)
        obs["stalled_after_s"] = None if seen is None else round(time.monotonic() - t0, 3)
        obs["stalled_connected"] = None if seen is None else seen["device"]["connected"]
        back = soak.monitor.wait_status(lambda s: s["device"].get("state") == "streaming", 5.0, poll=0.05)
        obs["streaming_again"] = back is not None
    elif fault == "record_dir":
        wait(press_t[1] + 0.2)
        obs.update(refused_record_dir(soak))
    return obs


def flood_peer(soak) -> dict:
    """Run ``bench/flood_peer.py`` against the router, at normal priority, and wait for it."""
    proc = subprocess.Popen([sys.executable, "-m", "hapticalign.bench.flood_peer", f"tcp/127.0.0.1:{soak.router.port}",
                             soak.prefix, "--mode", "client"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        if json.loads(proc.stdout.readline() or "{}").get("event") != "ready":
            return {"flood": "peer did not start"}
        proc.stdin.write("go\n")
        proc.stdin.flush()
        done = json.loads(proc.stdout.readline() or "{}")
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    soak.counts["flood_sent"] += int(done.get("sent", 0))
    return {"flood_sent": done.get("sent"), "flood_wall_s": done.get("wall_s"), "flood_by_kind": done.get("by_kind")}


def refused_record_dir(soak) -> dict:
    """A second daemon with a regular file for its record dir: exit status and what it said."""
    bad = soak.workdir / "records-is-a-file"
    bad.write_text("not a directory\n")
    r = subprocess.run([sys.executable, "-m", "hapticalign", "daemon", "--device", soak.link, "--station", soak.station + "x",
                        "--connect", f"tcp/127.0.0.1:{soak.router.port}", "--record-dir", str(bad), "--insecure"],
                       capture_output=True, text=True, timeout=60, env=soak.daemon.env)
    return {"exit_status": r.returncode, "message": r.stderr.strip()[-300:]}


def judge(fault: str, out: dict, obs: dict, st: dict | None, completed: bool, malformed_delta: dict) -> bool:
    """Whether ``fault`` was survived (see the module doc); ``out`` holds this calibration's accounting."""
    no_loss = out.get("presses_lost") == 0 and out.get("internal_errors") == 0
    if fault in ("stamps", "huge_ints"):
        want = obs.get("sent", {})
        got_all = all(malformed_delta.get(k, 0) >= n for k, n in want.items())
        if fault == "huge_ints":
            r = obs.get("reply") or {}
            got_all = got_all and r.get("ok") is False and "digits" in str(r.get("error", ""))
        return bool(completed and no_loss and got_all)
    if fault == "big_flood":
        return bool(completed and no_loss and out.get("frames_lost") == 0)
    if fault == "frozen":
        return bool(completed and obs.get("stalled_after_s") is not None and obs["stalled_after_s"] <= 1.0
                    and obs.get("stalled_connected") is False and obs.get("streaming_again"))
    if fault == "record_dir":
        msg = obs.get("message", "")
        return bool(completed and obs.get("exit_status") == 2 and "records-is-a-file" in msg and "not a directory" in msg)
    return False
