"""``hapticalign status``'s text shows the calibration's life and the drift watch (daemon/operator/station_link.py
``summary``), on status messages written here by hand as docs/zenoh-api.md describes them."""
from hapticalign.daemon.operator.station_link import summary


def _status(**kw):
    return {"station": "lab1", "state": "finished", "calibrated": True, "presses": {}, "t_ns": 0, **kw}


def test_a_restored_refined_calibration_and_a_quiet_watch():
    text = summary(_status(calibration={"world": "valid", "restored": True, "age_s": 86400.4, "world_id": "anchor-A",
                                        "user": "ada", "refined_by_checks": 3, "guidance": ""},
                           drift={"checks": 7, "alarm": False, "cusum": 0.25}))
    assert "calibration: valid, restored from the state directory, 86400 s old, world_id anchor-A, user ada, " \
           "refined by 3 check presses" in text
    assert "drift watch: 7 check presses, no alarm (level 0.25 of 1)" in text


def test_a_stale_calibration_and_an_alarm_say_what_to_do():
    text = summary(_status(calibration={"world": "stale", "restored": False, "age_s": 5.0, "world_id": "anchor-A",
                                        "guidance": "the headset's world changed: recalibrate"},
                           drift={"checks": 9, "alarm": True, "alarm_at_check": 8, "guidance": "device moved: recalibrate"}))
    assert "calibration: stale, 5 s old, world_id anchor-A" in text and "    the headset's world changed: recalibrate" in text
    assert "ALARM at check 8: device moved: recalibrate" in text
    assert "calibration:" not in summary(_status(calibration={"world": "none"})) and "drift" not in summary(_status())
