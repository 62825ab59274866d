"""The stored calibration file (daemon/calibration/store.py) and its world binding
(daemon/calibration/life.py): real files in a temporary directory, values written out by hand."""
import json
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Estimate, Pose
from hapticalign.daemon.calibration import store
from hapticalign.daemon.calibration.life import CalibrationLife


def _estimate():
    # 30° about z, then 0.2 m forward, 0.1 m left, 0.75 m up: a Touch on a desk in front of the user
    cov = np.diag([1e-4, 2e-4, 3e-4, 4e-6, 5e-6, 6e-6])
    return Estimate(pose=Pose(Rotation.from_euler("z", 30, degrees=True), np.array([0.2, 0.1, 0.75])),
                    method="geometric", position_std_m=np.sqrt([4e-6, 5e-6, 6e-6]),
                    rotation_std_deg=np.degrees(np.sqrt([1e-4, 2e-4, 3e-4])), covariance=cov,
                    residuals_m=np.array([0.001, np.nan, 0.002]), outliers=[1], warnings=["w"],
                    extras={"fingertip_offset_P": [0.0, 0.017, -0.036], "fingertip_offset_std_m": [0.002, 0.002, 0.004]})


def _record(**over):
    fields = dict(station="lab1", session_id="abc", mcap_path="/var/lib/x/lab1-abc.mcap", world_convention="openxr",
                  world_id="anchor-1", user="ada", unix_time_ns=1_700_000_000_000_000_000, model_sha256=None, n_presses=3)
    fields.update(over)
    return store.make_record(_estimate(), **fields)


def test_round_trip_keeps_every_field_and_leaves_no_temporary_file(tmp_path):
    path = store.save(tmp_path, _record())
    assert path == tmp_path / "calibration.json"
    assert [p.name for p in tmp_path.iterdir()] == ["calibration.json"]
    raw = json.loads(path.read_text())
    # the quaternion of 30° about z, by hand: (0, 0, sin 15°, cos 15°)
    assert np.allclose(raw["orientation"], [0, 0, np.sin(np.radians(15)), np.cos(np.radians(15))])
    assert raw["position"] == [0.2, 0.1, 0.75] and raw["residuals_m"] == [0.001, None, 0.002]
    for key, want in (("session_id", "abc"), ("mcap_path", "/var/lib/x/lab1-abc.mcap"), ("world_id", "anchor-1"),
                      ("user", "ada"), ("method", "geometric"), ("world_convention", "openxr"), ("outliers", [1])):
        assert raw[key] == want, key
    got = store.load(tmp_path, station="lab1")
    assert got.warning is None and got.record == raw
    est = store.estimate_from_record(got.record)
    assert np.allclose(est.pose.translation, [0.2, 0.1, 0.75])
    assert np.degrees(est.pose.rotation.magnitude()) == pytest.approx(30.0)
    assert np.allclose(est.covariance, np.diag([1e-4, 2e-4, 3e-4, 4e-6, 5e-6, 6e-6]))
    assert np.isnan(est.residuals_m[1]) and est.extras["fingertip_offset_P"] == [0.0, 0.017, -0.036]


def test_a_failed_write_leaves_the_old_file_whole(tmp_path, monkeypatch):
    store.save(tmp_path, _record(session_id="old"))

    def boom(*a):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        store.save(tmp_path, _record(session_id="new"))
    assert [p.name for p in tmp_path.iterdir()] == ["calibration.json"]
    assert store.load(tmp_path, station="lab1").record["session_id"] == "old"


@pytest.mark.parametrize("mangle, words", [
    (lambda t: t[: len(t) // 2], "not JSON"),
    (lambda t: t.replace('"position": [\n  0.2', '"position": [\n  0.3'), "sha256 does not match"),
    (lambda t: "[1, 2, 3]", "not a calibration record"),
    (lambda t: json.dumps({"format": "easy_handeye", "version": 1}), "foreign file"),
    (lambda t: "\xff\xfe" + t, "not JSON"),
])
def test_a_damaged_or_foreign_file_is_refused_with_a_warning(tmp_path, mangle, words):
    path = store.save(tmp_path, _record())
    path.write_text(mangle(path.read_text()), encoding="latin-1")
    got = store.load(tmp_path, station="lab1")
    assert got.record is None and words in got.warning and str(path) in got.warning


def test_a_file_of_another_frame_contract_is_refused(tmp_path):
    rec = _record()
    body = {k: v for k, v in rec.items() if k != "sha256"}
    body["frame_contract"] = 1          # made by a daemon before the frame contract's version 2
    store.save(tmp_path, {**body, "sha256": store._digest(body)})
    got = store.load(tmp_path, station="lab1")
    assert got.record is None and "frame contract 1" in got.warning


def test_another_stations_file_is_foreign(tmp_path):
    store.save(tmp_path, _record(station="lab2"))
    got = store.load(tmp_path, station="lab1")
    assert got.record is None and "station 'lab2'" in got.warning


def test_no_file_is_no_warning(tmp_path):
    assert store.load(tmp_path, station="lab1") == store.Loaded(None, None)


def test_world_binding(tmp_path):
    life = CalibrationLife(tmp_path, "lab1")
    assert life.world_state() == "none" and not life.usable()
    life.observe_world("anchor-1")
    life.finished(_estimate(), station="lab1", session_id="s", mcap_path=None, world_convention="openxr",
                  user=None, unix_time_ns=10**18, model_sha256=None, n_presses=9)
    life.save()
    assert life.bound_world_id == "anchor-1" and life.world_state() == "valid"
    assert life.observe_world(None) is False and life.usable()          # a sample without one changes nothing
    assert life.observe_world("app-session-2") is True and life.world_state() == "stale"
    assert "recalibrate" in life.guidance() and "anchor" in life.guidance()
    assert life.observe_world("anchor-1") is True and life.usable()     # the app restored its anchor
    # restored in a new process: unconfirmed until the headset says which world it is in
    again = CalibrationLife(tmp_path, "lab1")
    assert again.restore() is not None and again.restored
    assert again.world_state() == "unconfirmed" and not again.usable()
    assert again.age_s(10**18 + 2_500_000_000) == 2.5
    again.observe_world("anchor-1")
    assert again.usable() and again.status_json(10**18)["restored"]
    # made without a world_id: never stale, and status says why
    life.observe_world("x")
    unbound = CalibrationLife(tmp_path / "u", "lab1")
    unbound.finished(_estimate(), station="lab1", session_id="s", mcap_path=None, world_convention="openxr",
                     user=None, unix_time_ns=10**18, model_sha256=None, n_presses=9)
    unbound.observe_world("anything")
    assert unbound.world_state() == "unbound" and unbound.usable() and "no world_id" in unbound.guidance()
    # reset: nothing current and nothing to restore, the file kept aside
    again.forget()
    assert again.world_state() == "none" and CalibrationLife(tmp_path, "lab1").restore() is None
    assert (tmp_path / "calibration.reset.json").exists()


def test_an_hmd_sample_carries_its_world_id_into_the_record():
    from hapticalign.daemon.wire import payloads

    raw = json.dumps({"t_ns": 5, "position": [0, 1.6, 0], "orientation": [0, 0, 0, 1], "world_id": "anchor-1"}).encode()
    ws = payloads.parse_hmd(raw, convention="openxr", host_time_ns=9, max_bytes=4096)
    assert ws.world_id == "anchor-1" and ws.to_json()["world_id"] == "anchor-1"
    plain = payloads.parse_hmd(json.dumps({"t_ns": 5, "position": [0, 1.6, 0], "orientation": [0, 0, 0, 1]}).encode(),
                               convention="openxr", host_time_ns=9, max_bytes=4096)
    assert plain.world_id is None and "world_id" not in plain.to_json()
    with pytest.raises(payloads.PayloadError, match="world_id"):
        payloads.parse_hmd(json.dumps({"t_ns": 5, "position": [0, 1.6, 0], "orientation": [0, 0, 0, 1], "world_id": ""}).encode(),
                           convention="openxr", host_time_ns=9, max_bytes=4096)
