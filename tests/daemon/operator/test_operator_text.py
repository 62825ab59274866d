"""What `hapticalign status` shows a person at the station, from status messages written by hand
(the fields of hapticalign/schemas/status.json)."""
from hapticalign.daemon.operator.station_link import press_events, summary


def _status(**kw):
    st = {"t_ns": 50_000_000_000, "station": "lab1", "state": "collecting", "session_id": "S1", "calibrated": False,
          "presses": {"accepted": 2, "rejected": 1, "needed": 4, "finish_count": 9},
          "rejections": [{"index": 1, "reason": "moving", "detail": "stylus at 0.09 m/s"}],
          "guidance": {"next": "press closer to you", "hints": [{"code": "roll", "text": "roll the stylus"}]},
          "estimate": None, "device": {"connected": True, "url": "unix:///run/hapticalign/lab1/touch.sock",
                                       "stats": {"rate_hz": 1000.0, "gaps": 0, "crc_failures": 0}},
          "streams": {"hmd": {"rate_hz": 60.0, "age_ms": 5.0}, "fingertip": {"rate_hz": 30.0, "age_ms": 12.0}},
          "recording": {"enabled": True, "ok": True}, "zenoh": {"authenticated": True, "access_control": True, "how": "usrpwd"}}
    st.update(kw)
    return st


def test_summary_names_state_presses_guidance_pose_device_streams():
    est = {"t_ns": 47_500_000_000, "position": [0.1, -0.2, 0.3], "position_std_m": [0.004, 0.005, 0.006],
           "convention": "openxr", "n_presses": 6, "final": False}
    text = summary(_status(estimate=est))
    assert "station lab1: collecting, session S1" in text
    assert "2 accepted, 1 rejected (4 more before an estimate, finish at 9)" in text
    assert "rejected press 1: moving: stylus at 0.09 m/s" in text
    assert "next: press closer to you" in text and "hint: roll the stylus" in text
    assert "position [0.1000, -0.2000, 0.3000] m (openxr), σ [4.0, 5.0, 6.0] mm, 6 presses, provisional, 2.5 s ago" in text
    assert "device: connected unix:///run/hapticalign/lab1/touch.sock: 1000.0 Hz" in text
    assert "hmd 60.0 Hz, last 5.0 ms ago; fingertip 30.0 Hz, last 12.0 ms ago" in text
    assert "authenticated (usrpwd), access control on" in text


def test_summary_says_loudly_what_is_wrong():
    text = summary(_status(device={"connected": False, "url": "unix:///x.sock", "reason": "no such device"},
                           recording={"enabled": True, "ok": False, "error": "disk full"},
                           zenoh={"authenticated": False, "access_control": False, "how": "none"}))
    assert "device: NOT CONNECTED unix:///x.sock (no such device)" in text
    assert "RECORDING FAILED: disk full" in text and "UNAUTHENTICATED" in text


def test_watch_prints_one_line_per_press_and_session_change():
    a = _status()
    b = _status(presses={"accepted": 3, "rejected": 2, "needed": 3, "finish_count": 9},
                rejections=a["rejections"] + [{"index": 4, "reason": "too_close", "detail": "2.1 cm from press 2"}])
    lines = press_events(a, b)
    assert sum(" press accepted (3 of 9)" in ln for ln in lines) == 1
    assert sum(" press REJECTED: too_close: 2.1 cm from press 2" in ln for ln in lines) == 1
    assert press_events(b, b) == []                               # nothing new: nothing printed
    c = _status(state="finished", presses=b["presses"], rejections=b["rejections"], finish_reason="button 2")
    assert any("session S1 finished (button 2)" in ln for ln in press_events(b, c))
    d = _status(session_id="S2", presses={"accepted": 0, "rejected": 0, "needed": 6, "finish_count": 9}, rejections=[])
    assert any("session S2 collecting" in ln for ln in press_events(c, d))
    e = _status(device={"connected": False, "reason": "stalled"})
    assert any("device GONE (stalled)" in ln for ln in press_events(a, e))
