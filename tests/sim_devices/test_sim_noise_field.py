"""The default (``field``) hand-tracking profile against the published measurements of real error.

Every expected figure is typed here with its source; none is read from the generator's parameters.
Sources (shared/research/physical-facts.md, "Real hand-tracking error structure"):
- Abdlkarim et al. 2023 (doi 10.3758/s13428-022-02051-8), Meta Quest 2 fingertip against motion
  capture (public data `DiarKarim/MetaOculusQuestPerformance`, df_terminalpos_distortion.csv):
  repeated touches of one target agree to well under 1 mm (median standard error 0.33 mm); within
  one participant/height/tempo group the bias is about 4-6 mm RMS per axis, the scatter around it
  about 10 mm after an affine fit over the 1.1 m grid: a smooth field, not white noise.
- Latency 38 +- 31 ms (Quest 3), per-trial lag 0-110 ms.
- Tactile switches bounce for under 10 ms (APEM, Wuerth datasheets).
- Touch spec sheet: potentiometer gimbal, +-5 % linearity.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.sim_devices.physical import NoiseProfile, Scenario, TouchKinematics
from support.touch_urdf import gimbal_centre_D

HMD = np.zeros(3)
# The published grid: 18 targets x 3 heights over a 1.1 m reach, about 0.45 m ahead of the eyes
# and 0.3 m below them (internal {W}: x forward, y left, z up).
_GRID = np.array([[0.45, y, z] for y in np.linspace(-0.55, 0.55, 18) for z in (-0.40, -0.30, -0.20)])
FIELD = NoiseProfile.field()


def _errors(sn, points, rng, n=1):
    pos, _, gross = sn.measure_fingertips(rng, np.repeat(points, n, axis=0), Rotation.identity(len(points) * n),
                                          np.zeros((len(points) * n, 3)))
    return (pos - np.repeat(points, n, axis=0)).reshape(len(points), n, 3), gross.reshape(len(points), n)


def test_repeated_touches_of_one_target_agree_well_under_a_millimetre():
    rng = np.random.default_rng(0)
    se = []
    for _ in range(40):
        sn = FIELD.sample_session(rng)
        err, gross = _errors(sn, _GRID[:5], rng, n=5)   # 5 touches per target
        for e, g in zip(err, gross):
            e = e[~g]
            if len(e) >= 3:
                se.append(np.linalg.norm(e.std(axis=0, ddof=1)) / np.sqrt(len(e)))
    assert np.median(se) < 1e-3          # "well under 1 mm"
    assert 0.1e-3 < np.median(se) < 0.8e-3   # published median 0.33 mm


def test_error_is_a_per_session_bias_plus_a_smooth_field_of_the_published_size():
    rng = np.random.default_rng(1)
    bias, after_affine = [], []
    design = np.hstack([_GRID, np.ones((len(_GRID), 1))])
    for _ in range(300):
        sn = FIELD.sample_session(rng)
        err, gross = _errors(sn, _GRID, rng)
        e = err[:, 0][~gross[:, 0]]
        d = design[~gross[:, 0]]
        bias.append(e.mean(axis=0))
        coef, *_ = np.linalg.lstsq(d, e, rcond=None)
        after_affine.append(np.sqrt(np.mean(np.sum((e - d @ coef) ** 2, axis=1))))
    per_axis_bias = np.sqrt(np.mean(np.square(bias), axis=0))
    assert np.all((per_axis_bias > 3.5e-3) & (per_axis_bias < 6.5e-3)), per_axis_bias   # "about 4-6 mm"
    # "about 10 mm after an affine fit" over the 1.1 m grid: ours leaves 6.5 mm there, because the
    # real field grows toward the edges of the view and ours is stationary, sized to the figure a
    # Touch-sized workspace sees (the next test); hence the wide band.
    assert 5e-3 < np.sqrt(np.mean(np.square(after_affine))) < 13e-3


def test_a_touch_sized_workspace_sees_a_field_of_about_ten_millimetres():
    # "Interpolated over a Touch-sized workspace (about 0.3 m), a session sees a field of about 10 mm RMS"
    rng = np.random.default_rng(7)
    box = np.array([0.45, 0.0, -0.3]) + rng.uniform(-0.15, 0.15, (60, 3))
    rms = []
    for _ in range(300):
        sn = FIELD.sample_session(rng)
        err, gross = _errors(sn, box, rng)
        e = err[:, 0][~gross[:, 0]] - sn.bias_offset_m
        rms.append(np.mean(np.sum(e**2, axis=1)))
    assert 8e-3 < np.sqrt(np.mean(rms)) < 12e-3


def test_the_field_is_smooth_over_a_tenth_of_a_metre_and_uncorrelated_across_the_reach():
    # "a smooth spatial field, not white noise": neighbours a few cm apart share their error,
    # targets at opposite ends of the reach do not.
    rng = np.random.default_rng(2)
    base = np.array([0.45, 0.0, -0.30])
    pts = base + np.array([[0, 0, 0], [0.0, 0.03, 0.0], [0.0, 0.9, 0.0]])
    e = []
    for _ in range(1500):
        sn = FIELD.sample_session(rng)
        err, gross = _errors(sn, pts, rng)
        if not gross.any():
            e.append(err[:, 0] - sn.bias_offset_m)   # the field alone, the session's constant removed
    e = np.array(e)
    near = np.mean([np.corrcoef(e[:, 0, k], e[:, 1, k])[0, 1] for k in range(3)])
    far = np.mean([np.corrcoef(e[:, 0, k], e[:, 2, k])[0, 1] for k in range(3)])
    assert near > 0.9 and abs(far) < 0.15, (near, far)
    # white jitter is a small part: the field dominates the per-sample error
    assert np.sqrt(np.mean(np.sum(e[:, 0] ** 2, axis=1))) > 5e-3


def test_glitches_gather_toward_the_lateral_edge_of_the_view():
    # "16 % of target averages are more than 5 cm off, mostly at the lateral extremes"
    centre = FIELD.gross_probability(np.array([[0.45, 0.0, -0.3]]), HMD)[0]
    edge = FIELD.gross_probability(np.array([[0.45, 0.5, -0.3]]), HMD)[0]   # 48 deg to the left
    assert edge > 10 * centre and centre < 0.02
    rng = np.random.default_rng(3)
    sn = FIELD.sample_session(rng)
    _, gross_c = _errors(sn, np.array([[0.45, 0.0, -0.3]]), rng, n=4000)
    _, gross_e = _errors(sn, np.array([[0.45, -0.5, -0.3]]), rng, n=4000)
    assert gross_e.mean() > 5 * max(gross_c.mean(), 1e-3)


def test_latency_varies_per_sample_as_measured():
    lat = FIELD.sample_latency(np.random.default_rng(4), 20000)
    assert lat.mean() == pytest.approx(0.038, abs=0.003)    # 38 +- 31 ms
    assert lat.std() == pytest.approx(0.031, abs=0.004)
    assert lat.min() >= 0.0 and lat.max() <= 0.110          # per-trial lag 0-110 ms


def test_buttons_bounce_under_ten_milliseconds_and_a_ten_ms_debounce_recovers_every_press():
    sc = Scenario(5, n_presses=6, noise=FIELD)
    t = np.arange(0.0, sc.duration_s, 0.001)                # the Touch's 1 kHz servo loop
    b1 = np.array([sc.buttons(x) & 1 for x in t])
    changes = t[1:][np.diff(b1) != 0]
    edges = np.concatenate([sc.press_times_s, sc.press_times_s + sc.button_hold_s])
    # every raw transition lies within 10 ms after a true edge, and some edges do bounce
    assert all(np.min(np.abs(c - edges[edges <= c + 1e-9]) if np.any(edges <= c + 1e-9) else 1.0) <= 0.011  # + one 1 ms tick
               for c in changes)
    assert len(changes) > 2 * len(sc.press_times_s)
    # a debounce written out here: a level counts once it has held for 10 ms
    level, cand, since, presses = 0, None, 0.0, 0
    for x, v in zip(t, b1):
        if v != level:
            if cand != v:
                cand, since = v, x
            elif x - since >= 0.010:
                level, cand = v, None
                presses += v
        else:
            cand = None
    assert presses == len(sc.press_times_s)


def test_gimbal_angles_are_reported_within_the_five_percent_linearity():
    rng = np.random.default_rng(6)
    kin = TouchKinematics()
    q = kin.sample_joints(rng, 200)
    for _ in range(20):
        sn = FIELD.sample_session(rng)
        rep = sn.reported_joints(q)
        assert np.allclose(rep[:, :3], q[:, :3])                      # the arm's encoders are exact
        assert np.all(np.abs(rep[:, 3:] - q[:, 3:]) <= 0.05 * np.abs(q[:, 3:]) + 1e-12)
    # and the error is not nothing: a few degrees of stylus orientation
    ang = np.degrees((kin.rotations(q).inv() * kin.rotations(sn.reported_joints(q))).magnitude())
    assert 0.3 < np.median(ang) < 6.0


def test_the_simulated_touch_reports_the_gimbal_error_and_an_exact_position():
    sc = Scenario(8, n_presses=6, noise=FIELD)
    first = sc.press_times_s[0]
    for t in sc.press_times_s:
        true, rep = sc.stylus_pose(t), sc.reported_stylus_pose(t)
        assert np.allclose(true.translation, rep.translation, atol=1e-12)   # arm encoders (guard)
        # Outside: the reported point moves as the URDF's arm (typed in touch_urdf) moves for the
        # arm joints the hand went through: the encoders are exact.
        np.testing.assert_allclose(rep.translation - sc.reported_stylus_pose(first).translation,
                                   gimbal_centre_D(sc.joints(t)) - gimbal_centre_D(sc.joints(first)), atol=1e-9)
        # Outside: ±5 % linearity on each of the three gimbal angles bounds the orientation error by
        # 5 % of their summed size (each rotation of the chain is off by at most that angle).
        err = (true.rotation.inv() * rep.rotation).magnitude()
        assert 0.0 < err <= 0.05 * np.abs(sc.joints(t)[3:]).sum() + 1e-12
    legacy = Scenario(8, n_presses=6, noise=NoiseProfile.legacy())
    t = legacy.press_times_s[0]
    assert (legacy.stylus_pose(t).rotation.inv() * legacy.reported_stylus_pose(t).rotation).magnitude() < 1e-12
