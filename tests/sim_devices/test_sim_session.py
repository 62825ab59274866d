"""Press sessions: reproducibility, separation, clustering, truth consistency, gross errors."""
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose, check_presses, press_from_json
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical import NoiseProfile, SimUser, sample_user, simulate_press_session


def _fingerprint(session) -> list:
    return [json.dumps(p.to_json()) for p in session.presses] + [session.truth.to_json().__repr__()]


def test_same_seed_same_session_different_seed_different_session():
    a = simulate_press_session(np.random.default_rng(11))
    b = simulate_press_session(np.random.default_rng(11))
    c = simulate_press_session(np.random.default_rng(12))
    assert _fingerprint(a) == _fingerprint(b)
    assert _fingerprint(a) != _fingerprint(c)


def test_n_presses_defaults_to_6_to_9_and_presses_validate():
    rng = np.random.default_rng(3)
    counts = set()
    for _ in range(40):
        s = simulate_press_session(rng)
        counts.add(len(s.presses))
        check_presses(s.presses)
        for i, p in enumerate(s.presses):
            press_from_json(p.to_json(), i)  # within the contract's sanity limits
        times = [p.device_time_ns for p in s.presses]
        assert times == sorted(times) and len(set(times)) == len(times)
    assert counts == {6, 7, 8, 9}


@pytest.mark.parametrize("placement", ["desk", "paper"])
def test_fingertips_respect_min_separation(placement):
    rng = np.random.default_rng(5)
    for _ in range(30):
        s = simulate_press_session(rng, placement=placement, n_presses=9, min_separation_m=0.032)
        f = s.true_fingertips_W
        d = np.linalg.norm(f[:, None] - f[None], axis=-1)[np.triu_indices(len(f), 1)]
        assert d.min() >= 0.032


@pytest.mark.parametrize("radius", [0.03, 0.06, 0.12])
def test_clustered_mode_keeps_every_fingertip_within_the_radius_of_one_point(radius):
    rng = np.random.default_rng(6)
    for _ in range(10):
        s = simulate_press_session(rng, n_presses=9, cluster_radius_m=radius)
        f = s.true_fingertips_W
        # all within R of a common reference ⇒ pairwise ≤ 2R, and the spread is below R-ish
        pair = np.linalg.norm(f[:, None] - f[None], axis=-1)
        assert pair.max() <= 2 * radius + 1e-12
    # and the unclustered spread is much larger than the 3 cm cluster
    wide = simulate_press_session(np.random.default_rng(6), n_presses=9).true_fingertips_W
    assert np.linalg.norm(wide[:, None] - wide[None], axis=-1).max() > 0.12


def test_fingertip_truth_is_device_pose_times_pen_pose_times_grip():
    s = simulate_press_session(np.random.default_rng(8), n_presses=7)
    for p, r_true, grip, f in zip(s.presses, s.true_pen_rotations, s.true_grips, s.true_fingertips_W):
        T_D_P = Pose(r_true, p.pen_position)   # the reported rotation carries the gimbal's error
        assert np.allclose((s.truth @ T_D_P @ grip).translation, f, atol=1e-12)
        # the grip is the user's, varied a little per press
        assert np.linalg.norm(grip.translation - s.user.fingertip_offset_P) < 0.01


def test_noise_free_presses_put_the_fingertip_where_hand_written_geometry_says():
    """Outside values: a Touch placed by hand (0.45 m ahead, 0.40 m below the eyes, facing the user:
    {D}'s x = −y_W, y = +z_W, z = −x_W) and a grip typed here (fingertip 13 mm above and 36 mm
    ahead of the gimbal centre along −z of {P}, the finger pitched 12° about x of {P}). Each
    noise-free press's fingertip must be f = R (p + R_P o) + t, its orientation R R_P R_x(12°),
    with (p, R_P) the pen pose the Touch reported: the rigid chain, worked in plain numpy."""
    R = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    t = np.array([0.45, -0.05, -0.40])
    o = np.array([0.0, 0.013, -0.036])
    c, sn = np.cos(np.radians(12.0)), np.sin(np.radians(12.0))
    rx12 = np.array([[1.0, 0.0, 0.0], [0.0, c, -sn], [0.0, sn, c]])
    user = SimUser(head_height_m=0.45, arm_length_m=0.70, hmd_offset_H=np.array([0.01, 0.0, 0.02]),
                   fingertip_offset_P=o, fingertip_rotation_P=Rotation.from_matrix(rx12),
                   press_offset_std_m=0.0, press_rotation_std_deg=0.0)
    s = simulate_press_session(np.random.default_rng(9), noise=NoiseProfile.noise_free(), user=user,
                               placement=Pose(Rotation.from_matrix(R), t), n_presses=8)
    for p in s.presses:
        r_p = p.pen_orientation.as_matrix()
        np.testing.assert_allclose(p.fingertip_position, R @ (np.asarray(p.pen_position) + r_p @ o) + t, atol=1e-12)
        np.testing.assert_allclose(p.fingertip_orientation.as_matrix(), R @ r_p @ rx12, atol=1e-12)
    assert s.gross_indices == []


def test_noise_free_presses_measure_the_truth_exactly():
    """A guard beside the test above: the measurement is the simulator's own truth."""
    s = simulate_press_session(np.random.default_rng(9), noise=NoiseProfile.noise_free())
    for p, grip, f, h in zip(s.presses, s.true_grips, s.true_fingertips_W, s.true_hmd):
        assert np.allclose(p.fingertip_position, f, atol=1e-12)
        assert np.allclose(p.hmd_position, h.translation, atol=1e-12)
        expected = (s.truth @ p.T_D_P @ grip).rotation
        assert (expected.inv() * p.fingertip_orientation).magnitude() < 1e-9
    assert s.gross_indices == []


def test_the_head_is_near_the_origin_and_looks_at_the_fingertip():
    s = simulate_press_session(np.random.default_rng(10), noise=NoiseProfile.noise_free())
    for h, f in zip(s.true_hmd, s.true_fingertips_W):
        assert np.linalg.norm(h.translation) < 0.15
        gaze = h.rotation.apply([0.0, 0.0, -1.0])  # {H} is the OpenXR view: it looks along its -z
        assert h.rotation.apply([0.0, 1.0, 0.0])[2] > 0.5  # and its +y is roughly up
        to_f = (f - h.translation) / np.linalg.norm(f - h.translation)
        assert np.degrees(np.arccos(np.clip(gaze @ to_f, -1, 1))) < 5.0  # HMD origin is a little off the eyes


def test_gross_errors_have_the_requested_count_and_size():
    rng = np.random.default_rng(13)
    for size in [(0.01, 0.01), (0.02, 0.03)]:
        s = simulate_press_session(rng, n_presses=9, noise=NoiseProfile.noise_free(), gross_errors=3, gross_error_m=size)
        assert len(s.gross_indices) == 3 and len(set(s.gross_indices)) == 3
        err = np.linalg.norm(np.array([p.fingertip_position for p in s.presses]) - s.true_fingertips_W, axis=1)
        for i, e in enumerate(err):
            if i in s.gross_indices:
                assert size[0] - 1e-12 <= e <= size[1] + 1e-12
            else:
                assert e < 1e-12


def test_paper_placement_and_a_given_pose_and_user_are_used_as_given():
    user = sample_user(np.random.default_rng(0))
    s = simulate_press_session(np.random.default_rng(1), placement="paper", user=user)
    assert s.user is user
    t = simulate_press_session(np.random.default_rng(1), placement=s.truth)
    assert np.allclose(t.truth.translation, s.truth.translation)


def test_impossible_requests_are_input_errors():
    with pytest.raises(InputError, match="gross_errors"):
        simulate_press_session(np.random.default_rng(0), n_presses=6, gross_errors=7)
    with pytest.raises(InputError, match="placement"):
        simulate_press_session(np.random.default_rng(0), placement=42)
    with pytest.raises(InputError, match="could not place"):
        simulate_press_session(np.random.default_rng(0), n_presses=9, min_separation_m=0.5)


def test_same_seed_gives_the_same_session_in_another_process():
    code = (
        "import json, numpy as np\n"
        "from hapticalign.sim_devices.physical import simulate_press_session\n"
        "s = simulate_press_session(np.random.default_rng(77))\n"
        "print(json.dumps(s.to_json()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    here = simulate_press_session(np.random.default_rng(77)).to_json()
    assert json.loads(out) == json.loads(json.dumps(here))


def test_json_in_another_world_convention_converts_world_values_only():
    # the world axes read back by the frame contract written in the tests (frame_fixtures: plain
    # numpy from the OpenXR and Unity definitions), never through hapticalign.conventions
    from support.frames import internal_from_app, matrix_quat, world_point_to_internal

    s = simulate_press_session(np.random.default_rng(21))
    internal = s.to_json()
    xr = s.to_json("openxr")
    for a, b in zip(internal["presses"], xr["presses"]):
        assert np.allclose(world_point_to_internal(b["fingertip_position"], "openxr"), a["fingertip_position"])
        assert np.allclose(world_point_to_internal(b["hmd_position"], "openxr"), a["hmd_position"])
        _, r_b = internal_from_app(b["fingertip_position"], b["fingertip_orientation"], "openxr")
        qa, qb = np.array(a["fingertip_orientation"]), matrix_quat(r_b)
        assert abs(abs(qa @ qb) - 1) < 1e-12
        assert a["pen_position"] == b["pen_position"] and a["pen_orientation"] == b["pen_orientation"]
    t = s.truth_json("unity")
    p_back, r_back = internal_from_app(t["position"], t["orientation"], "unity")
    assert np.allclose(p_back, s.truth.translation) and np.allclose(r_back, s.truth.rotation.as_matrix())
    assert not np.allclose(t["position"], s.truth.translation)


def test_a_minimum_jerk_phase_an_ulp_past_its_end_still_interpolates_the_grip():
    # min_jerk's polynomial lands up to a few ulps past 1 near the end of a segment; scipy's Slerp
    # refuses that, and the simulated headset's thread died of it in the middle of a demo
    import numpy as np
    from scipy.spatial.transform import Rotation

    from hapticalign.core import Pose
    from hapticalign.sim_devices.physical.motion import min_jerk, slerp_pose

    phase = min_jerk(np.linspace(0.999, 1.0, 200001))
    past = float(phase.max())
    assert past > 1.0
    a = Pose(Rotation.identity(), np.zeros(3))
    b = Pose(Rotation.from_euler("xyz", [0.1, -0.2, 0.3]), np.array([0.01, 0.02, 0.03]))
    end = slerp_pose(a, b, past)
    assert (end.rotation.inv() * b.rotation).magnitude() < 1e-12
    assert (slerp_pose(a, b, -1e-17).rotation.inv() * a.rotation).magnitude() < 1e-12
