"""``hapticalign bench soak``: simulated lab use with faults injected, counted.

Topology, all on loopback: a zenoh router process; ``hapticalign daemon`` as its own process
(peer, connects to the router; reads the simulated Touch through a pty link); the simulated headset
and a monitor as zenoh clients of the router. For ``--minutes`` it repeats calibrations (one seeded
7-press Scenario each, finish at 7 accepted presses or on the end tap with at least 6) and injects
one fault per calibration, drawn at random (``--faults``):

- ``unplug``: the Touch's pty vanishes for 0.2–0.5 s between two presses; survived when status
  showed the device gone with the session still collecting and the same session then finished.
  The world is the headset's, so a calibration made before stays valid through it and the drift
  watch stays on (``pose_valid_after_replug``, ``drift_kept``: None when there was none yet);
- ``zenoh``: the router is SIGKILLed and restarted between calibrations; survived when the next
  calibration finishes with the same daemon process (no restart);
- ``flood``: 10,000 malformed payloads (not JSON, wrong schema, NaN, oversize) during a calibration;
  survived when the calibration finishes and the daemon counted the refused payloads;
- ``sigkill``: the daemon is SIGKILLed mid-session and started again; survived when the new process
  comes up and the next calibration finishes. The killed session's file is repaired at restart;
  the last final calibration comes back from the state directory (``restored_after_sigkill``) and
  is valid again once the headset's samples confirm its world (``restored_valid_after_sigkill``);
- ``xr_restart``: the XR app (one without a spatial anchor) restarts between calibrations: its
  clock starts a new epoch (the source timestamps jump by 1–60 minutes, forwards or backwards) and
  its HMD samples carry a new ``world_id``; survived when the calibration made before turned
  ``stale`` (status, and one base_pose with ``"stale": true``), the calibration then finishes with
  no press rejected as stale, bound to the new world, and the daemon's status counts the jump
  (``streams.*.clock_resets``: the offset estimate started afresh).

The simulated headset is one app throughout: each calibration's scene sends the same clock epoch
and the same per-launch ``world_id`` until an ``xr_restart``.

At the end the daemon gets SIGTERM (the stop time is measured), every MCAP file in the records
directory is read back with the mcap reader (``allow_truncated=False``: whole files only), and
one JSON object reports sessions completed, faults injected and survived, messages rejected, MCAP
files whole, and the daemon's RSS (after its first calibration, and at the end).
"""
from __future__ import annotations

import json
import random
import sys
import tempfile
import time
import uuid
from pathlib import Path

from hapticalign.bench import soak_faults
from hapticalign.bench.soak_faults import FAULTS, LOSSY_FAULTS, NEW_FAULTS
from hapticalign.bench.soak_procs import DaemonProc, Monitor, Router, free_port, process_rss, rss_split, rss_summary
from hapticalign.errors import InputError, RecordingError
from hapticalign.recording.reader import read_recording
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.scene import Scene
from hapticalign.zenoh_config import build_config


def add_arguments(parser) -> None:
    parser.add_argument("--minutes", type=float, default=30.0, help="how long to run (min)")
    parser.add_argument("--faults", default=",".join(FAULTS), help=f"faults to draw from (comma list of {', '.join(FAULTS)}; 'none' for none)")
    parser.add_argument("--schedule", default="", help="fixed fault per calibration instead of random draws, e.g. none,unplug,zenoh,flood,sigkill,none")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--touch-hz", type=float, default=250.0, help="simulated Touch rate (Hz); 1000 on an idle machine")
    parser.add_argument("--workdir", help="keep the records, logs and results here (default: a temp dir, removed)")
    parser.add_argument("--json", action="store_true", help="print only the JSON result")


def _scenario(seed: int):
    return Scenario(seed, n_presses=8, noise=NoiseProfile.low(), move_s=(0.45, 0.65), hold_s=0.4,
                    lead_in_s=0.5, end_tap_delay_s=0.8)


class Soak:
    """The run; ``result()`` is the report. Tests drive ``calibration(fault)`` themselves."""
    # check_presses off: every calibration here starts by a button-1 press after the last one finished
    DAEMON_TOML = "[session]\nfinish_count = 8\ncheck_presses = false\n[recording]\npre_roll_s = 1.0\n"

    def __init__(self, workdir: Path, *, seed: int = 1, touch_hz: float = 250.0, log=print):
        import zenoh


        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.rng = random.Random(seed)
        self.seed = seed
        self.touch_hz = touch_hz
        self.say = log
        self.station = "soak" + uuid.uuid4().hex[:6]
        self.prefix = f"hapticalign/{self.station}"
        self.link = str(self.workdir / "touch")
        self.router = Router(free_port())
        self.router.start()
        self.daemon = DaemonProc(self.workdir, link=self.link, router_port=self.router.port, station=self.station,
                                 toml=self.DAEMON_TOML)
        self.xr_session = zenoh.open(build_config(connect=[f"tcp/127.0.0.1:{self.router.port}"], mode="client"))
        self.monitor = Monitor(self.router.port, self.prefix)
        self.counts = {"calibrations": 0, "sessions_completed": 0, "sessions_killed": 0,
                       "faults_injected": {f: 0 for f in FAULTS}, "faults_survived": {f: 0 for f in FAULTS},
                       "messages_rejected": 0, "flood_sent": 0, "failures": [],
                       "frames_lost": 0, "presses_lost": 0, "internal_errors": 0,
                       "restored_after_sigkill": 0, "restored_valid_after_sigkill": 0, "stale_after_xr_restart": 0}
        self.rss_max_kb = 0
        self._rejected_by_process = 0
        self.rss: list[dict] = []          # per daemon process: process_rss() entries
        self.stop_s: float | None = None
        self.stop_status: int | None = None
        self._n = 0
        self._pending_kill = False
        self._xr_offset_ns: int | None = None   # the headset's clock epoch; xr_restart moves it
        self._xr_world: str | None = None       # the app's per-launch world_id; xr_restart gives a new one
        self.history: list[dict] = []      # per calibration: n, fault, completed, pid, rss_kb
        self.daemon.start()
        self._await_daemon(first=True)

    # ------------------------------------------------------------------ helpers
    def _await_daemon(self, *, first: bool = False, timeout: float = 60.0) -> dict:
        st = self.monitor.wait_status(lambda s: True, timeout)
        if st is None:
            raise RuntimeError("daemon never answered status:\n" + self.daemon.log_text()[-3000:])
        self.rss.append({"pid": self.daemon.pid, "start_kb": None, "end_kb": None, "start": None, "end": None,
                         "calibrations": 0, "floods": []})
        return st

    def _sample_end(self) -> None:
        split = rss_split(self.daemon.pid)
        self.rss[-1]["end"] = split
        self.rss[-1]["end_kb"] = split and split.get("rss")

    def _xr_clock_resets(self) -> int:
        """Clock resets the daemon counted on its HMD and fingertip streams (status), 0 if unknown."""
        streams = (self.monitor.status() or {}).get("streams", {})
        return sum(int((streams.get(k) or {}).get("clock_resets", 0)) for k in ("hmd", "fingertip"))

    def _note_rejected(self, st: dict | None) -> None:
        if st is not None:
            self._rejected_by_process = max(self._rejected_by_process, int(st.get("malformed", {}).get("total", 0)))

    def _bank_rejected(self) -> None:
        self.counts["messages_rejected"] += self._rejected_by_process
        self._rejected_by_process = 0

    def _fail(self, what: str) -> None:
        self.counts["failures"].append(what)
        self.say(f"soak: FAILED: {what}")

    # ------------------------------------------------------------------ one calibration
    def calibration(self, fault: str | None = None) -> dict:
        """One scripted calibration with ``fault`` injected; returns what happened."""
        self._n += 1
        self.counts["calibrations"] += 1
        if fault:
            self.counts["faults_injected"][fault] += 1
        out = {"n": self._n, "fault": fault, "completed": False, "survived": None}
        pid_before = self.daemon.pid
        if fault == "zenoh":
            # Between calibrations: a restart mid-session starves the captures of XR samples by design.
            self.router.kill()
            time.sleep(self.rng.uniform(0.3, 1.0))
            self.router.start()
            self.router.restarts += 1
        # A new scenario each time, but one headset: the same app clock throughout (seed fixed).
        sc = _scenario(self.seed * 1000 + self._n)
        finals_before = len(self.monitor.finals())
        scene = Scene(sc, self.xr_session, prefix=self.prefix, link=self.link, publish_truth=False,
                      touch_rate_hz=self.touch_hz, seed=self.seed)
        if self._xr_offset_ns is None:
            self._xr_offset_ns, self._xr_world = scene.headset.source_offset_ns, scene.headset.world_id
        resets_before = None
        scene.headset.source_offset_ns, scene.headset.launch_id = self._xr_offset_ns, self._xr_world
        stale_before = None
        if fault == "xr_restart":
            resets_before = self._xr_clock_resets()
            stale_before = self.monitor.status() or {}
            n_poses = len(self.monitor.base_poses)
            scene.headset.restart_app(int(self.rng.uniform(60, 3600) * 1e9) * self.rng.choice((-1, 1)))
            self._xr_offset_ns, self._xr_world = scene.headset.source_offset_ns, scene.headset.world_id
        scene.start()
        if fault == "xr_restart":
            out.update(self._stale_after_restart(stale_before, n_poses))
        try:
            st = self.monitor.status()
            if st is not None and st.get("state") == "collecting":
                # presses left over from a killed or starved calibration opened a session: end it
                self.monitor.command("cancel")
            ready = self.monitor.wait_status(lambda s: s["device"]["connected"] and s["state"] != "collecting"
                                             and (s["streams"]["hmd"]["age_ms"] or 1e9) < 500
                                             and (s["streams"]["fingertip"]["age_ms"] or 1e9) < 500, 30.0)
            if ready is None:
                self._fail(f"calibration {self._n}: daemon not ready with the device (fault {fault})")
                return out
            acct_before = soak_faults.snapshot(ready)
            scene.release()
            t_rel = time.monotonic()
            press_t = [t_rel + t for t in sc.press_times_s]
            observed = {}
            if fault in NEW_FAULTS:
                observed = soak_faults.inject(self, fault, scene, press_t)
            elif fault == "unplug":
                observed = self._unplug_between(scene, press_t)
            elif fault == "flood":
                self._wait_until(press_t[1] + 0.2)
                before = (self.monitor.status() or {}).get("malformed", {}).get("total", 0)
                self.counts["flood_sent"] += self.monitor.flood()
                observed["malformed_before"] = before
            elif fault == "sigkill":
                self._wait_until(press_t[2] + 0.4)
                st = self.monitor.status()
                self._note_rejected(st)
                self._sample_end()
                self.daemon.kill()
                self._bank_rejected()
                self.counts["sessions_killed"] += 1
                had = bool((st or {}).get("calibrated"))
                self.daemon.start()
                back = self._await_daemon()
                # the calibration before the kill (if any) is back from the state directory, and valid
                # again once the headset's samples (the same app, the same world) confirm its world
                # ... and it is the last final one: the session killed mid-way left none
                last_final = (self.monitor.finals() or [{}])[-1].get("session_id")
                restored = (had and bool((back.get("calibration") or {}).get("restored"))
                            and back["calibration"].get("session_id") == last_final)
                self.counts["restored_after_sigkill"] += restored
                if restored:
                    valid = self.monitor.wait_status(lambda s: (s.get("calibration") or {}).get("world") == "valid", 5.0)
                    out["restored_world"] = (valid or back).get("calibration", {}).get("world")
                    self.counts["restored_valid_after_sigkill"] += valid is not None
            deadline = t_rel + sc.duration_s + 8.0
            while time.monotonic() < deadline and len(self.monitor.finals()) == finals_before:
                time.sleep(0.1)
            st = self.monitor.status()
            self._note_rejected(st)
            completed = len(self.monitor.finals()) > finals_before
            out["completed"] = completed
            split = rss_split(self.daemon.pid)
            proc = self.rss[-1]
            proc["calibrations"] += 1
            if fault in ("flood", "big_flood") and split:
                proc["floods"].append({"n": self._n, **split})
            if completed:
                self.counts["sessions_completed"] += 1
                if proc["start_kb"] is None:     # warm-up: the process's first finished calibration
                    proc["start"], proc["start_kb"] = split, split and split.get("rss")
            elif fault != "sigkill":
                self._fail(f"calibration {self._n} (fault {fault}) did not finish: "
                           f"{st and {k: st[k] for k in ('state', 'presses', 'device', 'last_error')}}")
            out["pid"], out["rss_kb"] = self.daemon.pid, split and split.get("rss")
            self.rss_max_kb = max(self.rss_max_kb, (split or {}).get("rss") or 0)
            if fault != "sigkill":   # a killed process's counters start again: nothing to compare
                out.update(soak_faults.accounting(acct_before, st, scene, len(sc.press_times_s)))
                if fault not in LOSSY_FAULTS:
                    for k in ("frames_lost", "presses_lost", "internal_errors"):
                        self.counts[k] += out[k]
            if fault in NEW_FAULTS:
                mal = {k: (st or {}).get("malformed", {}).get("by_reason", {}).get(k, 0)
                       - ready.get("malformed", {}).get("by_reason", {}).get(k, 0) for k in ("clock", "late", "schema", "range", "not_json")}
                out.update(observed, malformed=mal)
                out["survived"] = soak_faults.judge(fault, out, observed, st, completed, mal)
            elif fault == "unplug":
                out["survived"] = bool(completed and observed.get("saw_gone") and observed.get("same_session")
                                       and observed.get("pose_valid_after_replug") is not False and observed.get("drift_kept") is not False)
                out.update(observed)
            elif fault == "flood":
                after = (st or {}).get("malformed", {}).get("total", 0)
                # good samples refused for their timing (over 1 s late, or ahead of a clock estimate a
                # load spike left behind) count as late / clock: not the flood's, which has no stamps
                timing = sum((st or {}).get("malformed", {}).get("by_reason", {}).get(k, 0)
                             - (ready or {}).get("malformed", {}).get("by_reason", {}).get(k, 0) for k in ("late", "clock"))
                out["refused_for_timing"] = timing
                out["rejected"] = after - observed["malformed_before"] - timing
                out["survived"] = bool(completed and out["rejected"] > 0)
            elif fault == "zenoh":
                out["survived"] = bool(completed and self.daemon.pid == pid_before and self.daemon.alive())
            elif fault == "sigkill":
                out["survived"] = None      # judged by the next calibration, on the new process
            elif fault == "xr_restart":
                stale = [r for r in (st or {}).get("rejections", []) if r.get("reason") == "stale"]
                out["clock_resets"] = self._xr_clock_resets() - resets_before
                out["stale_rejections"] = len(stale)
                final = (self.monitor.finals() or [{}])[-1] if completed else {}
                out["new_world_bound"] = final.get("world_id") == self._xr_world and final.get("stale") is False
                # with no calibration before it there was nothing to turn stale
                went_stale = out.get("stale_seen") is not False
                out["survived"] = bool(completed and out["clock_resets"] > 0 and not stale and went_stale
                                       and out["new_world_bound"])
            if fault != "sigkill" and self._pending_kill:
                self._pending_kill = False
                if completed:
                    self.counts["faults_survived"]["sigkill"] += 1
                else:
                    self._fail(f"calibration {self._n}: no calibration finished after the SIGKILL restart")
            if fault == "sigkill":
                self._pending_kill = True
            elif fault and out["survived"]:
                self.counts["faults_survived"][fault] += 1
            elif fault and out["survived"] is False:
                self._fail(f"calibration {self._n}: fault {fault} not survived: {out}")
        finally:
            scene.stop()
            self.history.append({k: out.get(k) for k in ("n", "fault", "completed", "survived", "pid", "rss_kb", "frames_lost",
                                                         "presses_lost", "internal_errors", "sim_max_late_ms",
                                                         "sim_write_blocked", "xr_seq_gaps", "sim_headset_late_ms")})
            if out.get("rss_kb") is not None:
                self.history[-1]["shmem_kb"] = (split or {}).get("shmem")
        return out

    def _wait_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)

    def _stale_after_restart(self, before: dict, n_poses: int) -> dict:
        """After an app restart in a new world: the calibration made before (if any) turns stale in
        status, and one base_pose withdraws it with ``"stale": true``."""
        if not before.get("calibrated"):
            return {"stale_seen": None}
        st = self.monitor.wait_status(lambda s: (s.get("calibration") or {}).get("stale")
                                      and s["calibration"].get("current_world_id") == self._xr_world, 5.0, poll=0.05)
        end = time.monotonic() + 2.0
        while time.monotonic() < end and not any(m.get("stale") for m in self.monitor.base_poses[n_poses:]):
            time.sleep(0.05)
        withdrawn = any(m.get("stale") for m in self.monitor.base_poses[n_poses:])
        seen = bool(st is not None and withdrawn)
        self.counts["stale_after_xr_restart"] += seen
        return {"stale_seen": seen, "stale_status": st is not None, "stale_base_pose": withdrawn,
                "world_before": (before.get("calibration") or {}).get("world_id"), "world_after": self._xr_world}

    def _unplug_between(self, scene, press_t: list[float]) -> dict:
        """Unplug after press 3 was captured, replug before press 4; watch status meanwhile."""
        self._wait_until(press_t[2] + 0.3)
        before = self.monitor.status() or {}
        scene.touch.unplug()
        t_un = time.monotonic()
        seen = self.monitor.wait_status(lambda s: not s["device"]["connected"], 1.5, poll=0.05)
        self._wait_until(t_un + self.rng.uniform(0.2, 0.5))
        scene.touch.replug()
        back = self.monitor.wait_status(lambda s: s["device"]["connected"], 5.0, poll=0.05)
        had = bool(before.get("calibrated")) and (before.get("calibration") or {}).get("world") == "valid"
        cal = (back or {}).get("calibration") or {}
        return {"saw_gone": seen is not None, "gone_reason": seen and seen["device"].get("reason"),
                "pose_valid_after_replug": None if not had else bool(back and back.get("calibrated") and cal.get("world") == "valid"
                                                                     and cal.get("session_id") == before["calibration"].get("session_id")),
                "drift_kept": None if not had else bool(back and back.get("drift") is not None),
                "same_session": bool(seen and before.get("session_id") and seen["session_id"] == before["session_id"]
                                     and seen["state"] == "collecting"),
                "reconnected": back is not None}

    # ------------------------------------------------------------------ the run
    def run(self, minutes: float, faults: list[str], schedule: list[str] | None = None) -> None:
        end = time.monotonic() + minutes * 60
        k = 0
        while True:
            if schedule is not None:
                if k >= len(schedule):
                    break
                f = schedule[k]
            else:
                if time.monotonic() >= end:
                    break
                # every other calibration clean, so a fault's aftermath is seen by a clean session
                f = self.rng.choice(faults) if faults and k % 2 else None
            res = self.calibration(None if f in (None, "none") else f)
            h = self.history[-1]
            self.say(f"soak: calibration {res['n']}: fault={res['fault']} completed={res['completed']} survived={res['survived']}"
                     f" pid={h.get('pid')} rss_kb={h.get('rss_kb')} shmem_kb={h.get('shmem_kb')}")
            k += 1

    def finish(self) -> dict:
        st = self.monitor.status()
        self._note_rejected(st)
        self._sample_end()
        self.stop_status, self.stop_s = self.daemon.terminate()
        self._bank_rejected()
        files = sorted((self.workdir / "records").glob("*.mcap"))
        whole, bad, repaired = 0, [], 0
        for f in files:
            try:
                rec = read_recording(f, allow_truncated=False)
                whole += 1
                repaired += "hapticalign.repair" in rec.metadata
            except RecordingError as exc:
                bad.append(f"{f.name}: {exc}")
        self.monitor.close()
        self.xr_session.close()
        self.router.stop()
        for r in self.rss:
            process_rss(r)
        longest = max((r for r in self.rss if r["start_kb"] and r["end_kb"]), key=lambda r: r["end_kb"], default=None)
        growth = None if longest is None else longest["growth_pct"]
        c = self.counts
        return {
            "station": self.station,
            "calibrations": c["calibrations"],
            "sessions_completed": c["sessions_completed"],
            "sessions_killed": c["sessions_killed"],
            "restored_after_sigkill": c["restored_after_sigkill"],
            "restored_valid_after_sigkill": c["restored_valid_after_sigkill"],
            "stale_after_xr_restart": c["stale_after_xr_restart"],
            "faults_injected": c["faults_injected"],
            "faults_survived": c["faults_survived"],
            "messages_rejected": c["messages_rejected"],
            "frames_lost": c["frames_lost"],
            "presses_lost": c["presses_lost"],
            "internal_errors": c["internal_errors"],
            "rss_start_max_end_kb": [next((r["start_kb"] for r in self.rss if r.get("start_kb")), None),
                                     max(self.rss_max_kb, max((r.get("end_kb") or 0 for r in self.rss), default=0)),
                                     self.rss[-1].get("end_kb") if self.rss else None],
            "flood_sent": c["flood_sent"],
            "router_restarts": self.router.restarts,
            "daemon_starts": self.daemon.starts,
            "mcap_files": len(files),
            "mcap_whole": whole,
            "mcap_repaired": repaired,
            "mcap_not_whole": bad,
            "rss_kb": self.rss,
            "rss_growth_pct": growth,
            "rss_summary": rss_summary(self.rss),
            "sigterm_exit_status": self.stop_status,
            "sigterm_stop_s": None if self.stop_s is None else round(self.stop_s, 3),
            "failures": c["failures"],
            "per_calibration": self.history,
        }


def run(args) -> int:
    faults = [] if args.faults.strip() in ("", "none") else [f.strip() for f in args.faults.split(",")]
    unknown = [f for f in faults if f not in FAULTS]
    schedule = [s.strip() for s in args.schedule.split(",")] if args.schedule else None
    unknown += [s for s in schedule or [] if s not in FAULTS and s != "none"]
    if unknown:
        raise InputError(f"unknown fault(s) {unknown}; expected {', '.join(FAULTS)} or none")
    say = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    tmp = None
    workdir = Path(args.workdir) if args.workdir else Path(tmp := tempfile.mkdtemp(prefix="hapticalign-soak-"))
    soak = Soak(workdir, seed=args.seed, touch_hz=args.touch_hz, log=say)
    t0 = time.monotonic()
    try:
        soak.run(args.minutes, faults, schedule)
    finally:
        result = soak.finish()
        result["wall_s"] = round(time.monotonic() - t0, 1)
        if tmp:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
        else:
            (workdir / "soak-result.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=None if args.json else 2))
    ok = (not result["failures"] and result["mcap_whole"] == result["mcap_files"]
          and result["sigterm_exit_status"] == 0 and result["sigterm_stop_s"] is not None and result["sigterm_stop_s"] <= 2.0)
    return 0 if ok else 1
