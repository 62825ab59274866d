"""Record the golden sessions: the unmodified daemon against the simulated scene, in real time.

    .venv/bin/python tests/sessions/record_sessions.py [NAME ...]      # (re)records the .mcap files
    .venv/bin/hapticalign replay --regenerate tests/sessions            # rebuilds the .expected.json

Like gpsd's checked-in logs, the recordings are made once and kept: re-recording changes the
world (real-time jitter), so do it only when the recording format itself changes, then
regenerate the expected outputs and review the diff. Each session is the daemon's own MCAP file,
written while ``hapticalign.sim_devices.scene.Scene`` (simulated Touch on a pty + simulated
headset on zenoh, one seeded Scenario) plays the user's presses, with the daemon's default
configuration. The Touch runs at 200 Hz instead of 1 kHz so each file stays well under 1 MB.

The sessions with check presses (``CHECK_SESSIONS``) script more presses than the session takes
(``session.finish_count`` = the session's presses, no button-2 tap): the rest are check presses
after the calibration, judged by the daemon's drift watch and folded into its pose. Their check
recordings go to ``checks/NAME-check-<k>.mcap`` beside ``NAME.mcap``, where ``hapticalign replay``
finds them (by the session id in their metadata). ``bump`` moves the Touch rigidly (the headset's
fingertips land ``shift`` off for the same stylus motion) halfway before check ``at_check``. Their
check files are written with ``recording.pre_roll_s`` = 2 s (the capture needs under 0.3 s) to keep
them small; everything else is the default configuration.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
TOUCH_RATE_HZ = 200.0
MOVE_S = (0.5, 0.8)
SESSION_PRESSES = 9   # the default session.finish_count: the golden check replays with the defaults
CHECK_PRE_ROLL_S = 2.0
ANCHOR_ID = "golden-anchor"
# name -> (session presses, check presses, bump: (check number, shift m in internal {W}) or None)
CHECK_SESSIONS = {
    "refined": (SESSION_PRESSES, 9, None),
    "bumped": (SESSION_PRESSES, 12, (6, (0.0, 0.03, 0.0))),
}


def scenarios() -> dict:
    """Session name -> (Scenario kwargs, what it covers)."""
    from hapticalign.sim_devices.physical import NoiseProfile

    low = NoiseProfile.low()
    return {
        "clean": (dict(seed=11, n_presses=8, noise=low), "a clean calibration: 8 good presses"),
        "moving": (dict(seed=12, n_presses=8, noise=low, moving_press_indices=(2, 5)), "two presses made while moving the stylus"),
        "untracked": (dict(seed=13, n_presses=8, noise=low, untracked_press_indices=(3,)), "the hand is occluded at one press"),
        "gross": (dict(seed=14, n_presses=9, noise=NoiseProfile.default(), gross_press_indices=(1, 6)), "gross hand-tracking errors at two presses"),
        "too_few": (dict(seed=15, n_presses=5, noise=low), "only 5 presses: no estimate, finishing refused"),
        "clustered": (dict(seed=18, n_presses=9, noise=low, cluster_radius_m=0.07, min_separation_m=0.0), "presses clustered within 7 cm: too_close rejections, a poorly spread fit"),
        "refined": (dict(seed=21, n_presses=sum(CHECK_SESSIONS["refined"][:2]), noise=low, end_tap=False),
                    "9 session presses, then 9 check presses that refine the pose"),
        "bumped": (dict(seed=22, n_presses=sum(CHECK_SESSIONS["bumped"][:2]), noise=low, end_tap=False),
                   "9 session presses, 12 check presses, the Touch moved 3 cm before check 6: the drift alarm"),
    }


def record(name: str, kwargs: dict, out_dir: Path) -> Path:
    import zenoh

    from hapticalign.daemon.wire.config import load_config
    from hapticalign.daemon.service.daemon import Daemon
    from hapticalign.zenoh_config import build_config, loopback_endpoint
    from hapticalign.sim_devices.physical import Scenario
    from hapticalign.sim_devices.scene import Scene

    sc = Scenario(move_s=MOVE_S, **kwargs)
    checked = CHECK_SESSIONS.get(name)
    with tempfile.TemporaryDirectory() as tmp:
        ep, link = loopback_endpoint(), str(Path(tmp) / "touch")
        flags = {"station": "golden" + uuid.uuid4().hex[:6], "device": {"url": link},
                 "zenoh": {"listen": [ep]}, "recording": {"dir": str(Path(tmp) / "records")}}
        bump, scene_kw = None, {}
        if checked is not None:
            n_session, _, bumped = checked
            flags["session"] = {"finish_count": n_session, "state_dir": str(Path(tmp) / "state")}
            flags["recording"]["pre_roll_s"] = CHECK_PRE_ROLL_S
            scene_kw["anchor_id"] = ANCHOR_ID
            if bumped is not None:   # halfway between the press before check k and check k
                i = n_session + bumped[0] - 1
                t = 0.5 * (float(sc.press_times_s[i - 1]) + float(sc.press_times_s[i]))
                bump = (t, np.asarray(bumped[1], dtype=float))
        cfg = load_config(environ={}, flags=flags)
        daemon = Daemon(cfg).start()
        xr = zenoh.open(build_config(connect=[ep]))
        scene = Scene(sc, xr, prefix=cfg.prefix, link=link, publish_truth=True, touch_rate_hz=TOUCH_RATE_HZ,
                      device_bump=bump, **scene_kw).start()
        try:
            end = time.monotonic() + 5
            while not (daemon.status()["device"]["connected"] and daemon.device.stylus_states > 10) and time.monotonic() < end:
                time.sleep(0.02)
            time.sleep(1.0)  # a second of pre-roll: clocks settle before the first press
            scene.release()
            end = time.monotonic() + sc.duration_s + 5
            while time.monotonic() < end and not scene.finished(1.0):
                time.sleep(0.05)
            if checked is not None:
                time.sleep(1.5)   # the last check press judged, its file closed
        finally:
            scene.stop()
            xr.close()
            daemon.stop()
        from hapticalign.recording.reader import read_recording

        files = sorted((Path(tmp) / "records").glob("*.mcap"))
        if checked is not None and checked[2] is not None:
            # after the drift alarm the next button-1 press starts a new session (docs/daemon.md): its file is
            # not part of this golden session; the calibration checked is the first one
            files = sorted(files, key=lambda f: read_recording(f).session.get("started_unix_ns", 0))[:1]
        if len(files) != 1:
            raise SystemExit(f"{name}: expected one session file, the daemon wrote {len(files)}")
        dest = out_dir / f"{name}.mcap"
        shutil.copyfile(files[0], dest)
        if checked is not None:
            # in the order the daemon wrote them: their names' random suffix breaks ties within a second
            checks = sorted((Path(tmp) / "records" / "checks").glob("*.mcap"),
                            key=lambda c: int(read_recording(c).session.get("first_check") or 0))
            alarms = [m.message["index"] for c in checks for m in read_recording(c).messages("/capture")
                      if (m.message.get("drift") or {}).get("alarm")]
            if checked[2] is None and (len(checks) != checked[1] or alarms):
                raise SystemExit(f"{name}: expected {checked[1]} check recordings and no alarm, the daemon wrote "
                                 f"{len(checks)}, alarm at {alarms[:1]}")
            if checked[2] is not None and not alarms:
                raise SystemExit(f"{name}: the Touch was moved before check {checked[2][0]}, and no drift alarm came")
            (out_dir / "checks").mkdir(exist_ok=True)
            for old in (out_dir / "checks").glob(f"{name}-check-*.mcap"):
                old.unlink()
            for k, c in enumerate(checks, 1):   # named in order: replay finds them by their metadata
                shutil.copyfile(c, out_dir / "checks" / f"{name}-check-{k:02d}.mcap")
    return dest


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*", help="sessions to record (default: all)")
    p.add_argument("--out", default=str(HERE), help="directory (default: tests/sessions)")
    args = p.parse_args(argv)
    table = scenarios()
    names = args.names or list(table)
    unknown = [n for n in names if n not in table]
    if unknown:
        p.error(f"unknown session(s) {unknown}; known: {', '.join(table)}")
    for name in names:
        path = record(name, table[name][0], Path(args.out))
        print(f"{path}: {path.stat().st_size / 1024:.0f} KiB ({table[name][1]})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
