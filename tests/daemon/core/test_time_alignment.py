"""Time alignment end to end: the simulated hand drifts through every press and hand tracking shows
it 90 ms late (not the daemon's default 40 ms), so the hand-lag setting matters. A wrong setting
costs accuracy against the simulated truth; the lag measured from the streams themselves
(support.hand_lag) recovers it.

The streams are the simulated world's, stamped on the host clock as the daemon's buffers hold them
(stylus 200 Hz, fingertip 30 Hz, HMD 90 Hz); captures go through the daemon's own Capturer with
``align = centred`` (the lag picks the fingertip samples) and ``before`` (the lag picks the stylus
state paired with them), estimates through the geometric estimator.
"""
import dataclasses

import numpy as np
import pytest

from hapticalign.core import StylusState
from hapticalign.daemon.core.capture import Capturer, PressTrigger
from hapticalign.daemon.wire.config import DaemonConfig
from support.hand_lag import measure_hand_lag_ms
from hapticalign.daemon.wire.payloads import WorldSample
from hapticalign.models.estimators import get_estimator
from hapticalign.sim_devices.physical import NoiseProfile, Scenario
from hapticalign.sim_devices.physical.user import sample_user
from support.paths import TESTS

TRUE_LAG_S = 0.090          # differs from the daemon's default hand_lag_ms (40)
DRIFT_M_S = 0.04            # through each press, under the 5 cm/s "moving" limit
HOST0 = 10**12
SEEDS = (11, 12, 13)


def _noise():
    kw = {"latency_s": TRUE_LAG_S}
    if "latency_std_s" in {f.name for f in dataclasses.fields(NoiseProfile)}:
        kw["latency_std_s"] = 0.005       # a latency that varies per sample, where the noise model has it
    return NoiseProfile.noise_free().replace(**kw)


def _scenario(seed: int) -> Scenario:
    """A desk scene whose user grips the stylus the same way at every press (no per-press grip
    change), so that what is left of the pose error is the time alignment's."""
    user = dataclasses.replace(sample_user(np.random.default_rng([seed, 1])), press_offset_std_m=0.0,
                               press_rotation_std_deg=0.0)
    return Scenario(seed, placement="desk", n_presses=8, noise=_noise(), user=user, press_drift_m_s=DRIFT_M_S)


def _streams(sc: Scenario, seed: int):
    """(stylus states, fingertip samples, HMD samples) over the whole script, host ns."""
    rng = np.random.default_rng(seed)
    ns = lambda t: HOST0 + int(round(t * 1e9))      # noqa: E731
    stylus = []
    for k, t in enumerate(np.arange(0.0, sc.duration_s, 1 / 200)):
        pose = sc.stylus_pose(t)
        stylus.append(StylusState(ns(t), ns(t), pose.translation, pose.rotation, sc.buttons(t), 0, k))
    fing, hmd = [], []
    for t in np.arange(0.0, sc.duration_s, 1 / 30):
        pose, tracked = sc.measure_fingertip(t, rng)
        if tracked:
            fing.append(WorldSample(ns(t), ns(t), pose.translation, pose.rotation, tracked=True, confidence=1.0))
    for t in np.arange(0.0, sc.duration_s, 1 / 90):
        pose = sc.measure_hmd(t, rng)
        hmd.append(WorldSample(ns(t), ns(t), pose.translation, pose.rotation))
    return stylus, fing, hmd


def _calibrate(sc: Scenario, streams, hand_lag_ms: float, align: str = "centred") -> tuple[float, np.ndarray]:
    """With this hand_lag_ms: the estimate's position error (mm) against the truth, and each
    press's captured fingertip error (mm) against the true fingertip at the press."""
    cfg = DaemonConfig()
    cfg.xr = dataclasses.replace(cfg.xr, hand_lag_ms=hand_lag_ms, clock="host")
    cfg.capture = dataclasses.replace(cfg.capture, align=align)
    cap = Capturer.from_config(cfg)
    stylus, fing, hmd = streams
    i_s = i_f = i_h = 0
    accepted = []
    for tp in sc.press_times_s:
        t_ns = HOST0 + int(round(tp * 1e9))
        until = t_ns + 1_000_000_000               # everything the capture could wait for
        while i_s < len(stylus) and stylus[i_s].host_time_ns <= until:
            cap.stylus.add(stylus[i_s]); i_s += 1
        while i_f < len(fing) and fing[i_f].host_time_ns <= until:
            cap.fingertip.add(fing[i_f]); i_f += 1
        while i_h < len(hmd) and hmd[i_h].host_time_ns <= until:
            cap.hmd.add(hmd[i_h]); i_h += 1
        res = cap.capture(PressTrigger(t_ns, t_ns, cap.stylus.state_at(t_ns)), accepted)
        assert res.accepted, (res.reason, res.detail)
        accepted.append(res.press)
    captured = np.array([p.fingertip_position for p in accepted])
    capture_mm = np.linalg.norm(captured - sc.true_fingertips_W, axis=1) * 1e3
    est = get_estimator("geometric").estimate(accepted)
    return float(np.linalg.norm(est.pose.translation - sc.truth.translation) * 1e3), capture_mm


@pytest.fixture(scope="module")
def sessions():
    out = []
    for seed in SEEDS:
        sc = _scenario(seed)
        out.append((sc, _streams(sc, seed)))
    return out


def test_the_hand_moves_through_every_press_and_is_shown_late():
    sc = Scenario(11, noise=_noise(), press_drift_m_s=DRIFT_M_S)
    rng = np.random.default_rng(0)
    for tp in sc.press_times_s:
        a, b = sc.fingertip_pose_true(tp - 0.005).translation, sc.fingertip_pose_true(tp + 0.005).translation
        assert 0.02 < np.linalg.norm(b - a) / 0.01 < 0.05          # moving at the press, under the limit
        shown = sc.measure_fingertip(tp, rng)[0].translation
        assert np.linalg.norm(shown - sc.fingertip_pose_true(tp).translation) > 0.002   # 90 ms late shows


def test_the_lag_measured_from_the_streams_is_the_true_one(sessions):
    for sc, (stylus, fing, _) in sessions:
        lag = measure_hand_lag_ms([s.host_time_ns for s in stylus], [s.position for s in stylus],
                                  [s.host_time_ns for s in fing], [s.position for s in fing])
        assert lag is not None and abs(lag - TRUE_LAG_S * 1e3) <= 8, lag


def test_a_wrong_hand_lag_costs_accuracy_and_the_measured_lag_recovers_it(sessions):
    pose = {"measured": [], "default": [], "zero": []}
    for sc, streams in sessions:
        stylus, fing, _ = streams
        measured = measure_hand_lag_ms([s.host_time_ns for s in stylus], [s.position for s in stylus],
                                       [s.host_time_ns for s in fing], [s.position for s in fing])
        runs = {"measured": _calibrate(sc, streams, measured),
                "default": _calibrate(sc, streams, 40.0),          # the daemon's default: 50 ms short
                "zero": _calibrate(sc, streams, 0.0)}
        # each press: the hand drifting 4 cm/s is captured where it was 50 ms off with the default
        # (~2 mm); with the measured lag only the 30 Hz sampling phase is left (<= 17 ms: < 0.7 mm)
        assert runs["measured"][1].max() < 1.0, runs["measured"][1]
        assert np.median(runs["default"][1]) > 1.5, runs["default"][1]
        assert np.median(runs["zero"][1]) > 2.5, runs["zero"][1]
        for k, (err, _) in runs.items():
            pose[k].append(err)
        # per session the pose's own error (presses in the usable box, issue 19) can outweigh the
        # lag's; over the sessions the lag shows (below)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in pose.items()}
    # against the truth (measured here: 2.4 mm with the measured lag, 4.1 default, 5.9 zero)
    assert rms["default"] > 1.5 * rms["measured"] and rms["zero"] > 2 * rms["measured"], rms


def test_before_pairs_by_the_lag_too(sessions):
    """align = before (the default) takes samples stamped before the press, which show the hand
    hand_lag earlier; it pairs them with the stylus at the instant they show, so here too a wrong
    setting costs accuracy and the measured lag recovers it. Measured here (2026-12-19 22:28 UTC,
    machine shared): 0.82 mm RMS with the measured lag, 1.76 default, 3.03 zero; before the pairing
    (the stylus taken at the press) 4.76 mm whatever the setting. Each 90 ms-late sample pairs a
    hand drifting 4 cm/s with a stylus 90 + ~50 ms away: ~5.6 mm per press."""
    pose = {"measured": [], "default": [], "zero": []}
    for sc, streams in sessions:
        stylus, fing, _ = streams
        measured = measure_hand_lag_ms([s.host_time_ns for s in stylus], [s.position for s in stylus],
                                       [s.host_time_ns for s in fing], [s.position for s in fing])
        for k, lag in (("measured", measured), ("default", 40.0), ("zero", 0.0)):
            pose[k].append(_calibrate(sc, streams, lag, align="before")[0])
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in pose.items()}
    assert rms["measured"] < 1.5, rms
    assert rms["default"] > 1.5 * rms["measured"] and rms["zero"] > 2 * rms["measured"], rms


def test_no_motion_no_lag():
    t = np.arange(0, 2e9, 4e6, dtype=np.int64)
    still = np.zeros((len(t), 3))
    assert measure_hand_lag_ms(t, still, t[::8], still[::8]) is None


@pytest.mark.parametrize("name", ["clean", "moving", "untracked", "gross", "too_few", "clustered"])
def test_the_lag_measured_in_each_golden_recording_is_the_simulators(name):
    """Real recordings (tests/sessions, the daemon's own MCAPs of the simulated scene, whose hand
    tracking is 40 ms late: NoiseProfile low / default): jittery 200 Hz pty stamps, zenoh arrival
    times, occlusions. Measured 36-47 ms."""

    from support.hand_lag import from_recording
    from hapticalign.recording.reader import read_recording

    lag = from_recording(read_recording(TESTS / "sessions" / f"{name}.mcap"))
    assert lag is not None and abs(lag - 40.0) <= 10, lag
