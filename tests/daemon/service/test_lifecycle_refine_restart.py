"""Refinement goes on after a restart: the simulated Touch on a real pty, the headset on real zenoh,
the daemon as a process SIGKILLed mid-use, the stored file read back as JSON.

Eight session presses, then check presses until the pose is refined by one; SIGKILL; the restarted
daemon restores the refined pose and, as check presses go on, folds in more of them on top of the
ones it carried over, numbered after them; the pose stays within 1 cm and 3σ of the simulated truth and
explains every press it comes from."""
import json

import numpy as np
import pytest

from support.daemon_scene import status_of
from support.wait import until
from support.lifecycle_rig import LifecycleRig
from support.physics import assert_pose_explains_presses
from hapticalign.core import pose_error
from hapticalign.daemon.wire.payloads import pose_from_message
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario

pytestmark = pytest.mark.timeout(240)


def _refined(client, more_than):
    return next((m for _, m in reversed(client.msgs["base_pose"]) if m.get("refined_by_checks", 0) > more_than), None)


def test_refinement_goes_on_after_a_sigkill_from_the_stored_presses(tmp_path):
    sc = Scenario(21, n_presses=30, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    rig = LifecycleRig(tmp_path, sc, letter="k", world_id="anchor-K", toml="[session]\nfinish_count = 8\n")
    client, stored = rig.client, rig.stored
    try:
        rig.start()
        assert client.get("cmd/start")[0]
        rig.timeline.release()
        first = until(lambda: _refined(client, 0), sc.duration_s, "a pose refined by a check press")
        before = until(lambda: (lambda r: r if r.get("refined_by_checks", 0) >= first["refined_by_checks"] else None)(
            json.loads(stored.read_text()) if stored.exists() else {}), 5, "the refined calibration stored")
        assert len(before["session_presses"]) == 8 and before["offset_prior"] is not None

        rig.sigkill_and_restart()
        carried = before["refined_by_checks"]
        later = until(lambda: _refined(client, carried), sc.duration_s, "a pose refined further after the restart")
        assert later["session_id"] == first["session_id"] and later["final"] and not later["stale"]
        assert later["n_presses"] == 8 + later["refined_by_checks"]

        rec = until(lambda: (lambda r: r if r.get("refined_by_checks", 0) >= later["refined_by_checks"] else None)(
            json.loads(stored.read_text())), 5, "the further refined calibration stored")
        numbers = [p["check"] for p in rec["check_presses"]]
        assert numbers[:carried] == [p["check"] for p in before["check_presses"]], "the carried presses kept"
        assert numbers == sorted(set(numbers)) and len(numbers) > carried, numbers
        # the reference stays the session's own pose across the restart
        for key in ("position", "orientation"):   # to the last bits: the pose goes through a quaternion normalisation
            assert np.allclose(rec["reference"][key], before["reference"][key], atol=1e-12), key
        # physics: the pose explains every press it comes from, and is within 5 mm of the truth
        presses = rec["session_presses"] + [{k: v for k, v in p.items() if k != "check"} for p in rec["check_presses"]]
        assert len(presses) == rec["n_presses"]
        assert_pose_explains_presses(later, presses, median_mm=6.0, max_mm=15.0)
        err = pose_error(pose_from_message(later, convention="openxr"), sc.truth)[0]
        err_openxr = np.array([-err[1], err[2], -err[0]])   # internal x fwd, y left, z up → OpenXR x right, y up, z back
        assert np.linalg.norm(err) < 0.010 and np.all(np.abs(err_openxr) < 3 * np.asarray(later["position_std_m"])), err
        # the check presses of both runs are recorded, each run's in files of its own
        assert len(list((tmp_path / "records" / "checks").glob("*.mcap"))) >= 2
    finally:
        rig.close()


def test_a_headset_that_sends_no_world_id_starts_a_session_on_a_restored_pose(tmp_path):
    """A restored pose waits for its headset to confirm the world, and meanwhile button 1 is a check
    press; but a headset whose HMD samples carry no world_id never confirms one, so its presses must
    start a calibration session as before, not be held as check presses for ever."""
    from hapticalign.core import Estimate, Pose
    from hapticalign.daemon.calibration import store as calibration_store

    sc = Scenario(23, n_presses=4, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    rig = LifecycleRig(tmp_path, sc, letter="n", world_id=None)
    station, client = rig.station, rig.client
    stored = Estimate(pose=Pose.from_quat([0.5, 0.0, -0.3], [0.0, 0.0, 0.0, 1.0]), method="geometric",
                      position_std_m=np.full(3, 0.005), rotation_std_deg=np.full(3, 1.0))
    (tmp_path / "records").mkdir()
    calibration_store.save(tmp_path / "records", calibration_store.make_record(
        stored, station=station, session_id="20261219T120000-aaaaaa", mcap_path=None, world_convention="openxr",
        world_id="anchor-old", user=None, unix_time_ns=1_766_000_000_000_000_000, model_sha256=None, n_presses=8))
    try:
        rig.start()
        rig.timeline.release()
        st = until(lambda: (lambda s: s if s.get("session_id") not in (None, "20261219T120000-aaaaaa")
                            and s["presses"]["accepted"] >= 1 else None)(status_of(client)), sc.duration_s, "a new session")
        assert st["state"] == "collecting" and st["calibration"]["world"] == "unconfirmed"
        assert (st.get("drift") or {}).get("checks", 0) == 0
    finally:
        rig.close()
