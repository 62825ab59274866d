"""Mutation check by hand (docs/testing.md): put one deliberate small bug into the code (or into a
fixture regenerated from buggy code), run the tests that should catch it, then put every touched
file back with ``git checkout``.

    .venv/bin/python tests/mutation_check.py NAME      # from the repository root; NAME below
    .venv/bin/python tests/mutation_check.py --all     # every mutation in turn (about 15 min on a loaded 2-core machine)
    .venv/bin/python tests/mutation_check.py --list

Each mutation is a list of exact text edits (each must occur once), optional commands run after the
edits (e.g. regenerate a golden file or the protocol vectors with the bug in place, as a careless
``--regenerate`` would), the test files to run, and extra paths those commands rewrite (restored
too). Printed: pytest's summary line and each failed test. Not collected by pytest (no test_
prefix). Commit or stash first: touched files are checked out from git afterwards, so uncommitted
edits to them would be lost.
"""
import pathlib
import subprocess
import sys
import time

PY = ".venv/bin/python"
CONV = "hapticalign/conventions.py"
CAPTURE = "daemon/core/capture.py"
GEOM = "models/estimators/geometric_model.py"
OPENXR_TESTS = ("tests/core/test_conventions.py tests/daemon/wire/test_daemon_payloads.py tests/daemon/wire/test_daemon_payloads_fast.py "
                "tests/models/test_estimate_cli.py tests/daemon/service/test_daemon_integration.py tests/daemon/replay/test_replay.py tests/demo/test_demo.py")
REGEN_GOLDEN = [PY, "-m", "hapticalign", "replay", "--regenerate", "tests/sessions"]
REGEN_VECTORS = [PY, "-m", "hapticalign.drivers.vectors", "--write", "docs/protocol-vectors.json"]
DRIFT = "daemon/calibration/drift_watch.py"
REFINE = "daemon/calibration/check_refine.py"
DRIFT_TESTS = "tests/daemon/calibration/test_drift_statistic.py tests/daemon/calibration/test_drift_watch.py tests/daemon/calibration/test_drift_refine.py tests/bench/test_drift_bench.py"
PROTOCOL_TESTS = ("tests/drivers/test_protocol.py tests/drivers/test_bridge.py tests/daemon/service/test_daemon_state_record.py "
                  "tests/drivers/test_drivers_quat.py")


def m(edits, tests, prepare=(), restore=()):
    """A mutation: edits [(path, old, new)], paths as git tracks them (daemon/, models/, ... sit at
    the top; hapticalign/ links to them)."""
    return {"edits": list(edits), "tests": tests.split(), "prepare": list(prepare), "restore": list(restore)}


M = {
 # -- conventions (issue items 1, 2, 4, 5, 10): the conversion's signs and mirrors
 "openxr_left_sign_flipped": m([(CONV,
    "_OPENXR = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])",
    "_OPENXR = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])")], OPENXR_TESTS),
 "openxr_x_sign_flipped_on_positions_out": m([(CONV,
    "return np.asarray(p, dtype=float) @ axis_map(convention)\n",
    "return np.asarray(p, dtype=float) @ axis_map(convention) * np.array([-1.0, 1.0, 1.0])\n")], OPENXR_TESTS),
 "unity_body_mirror_dropped": m([(CONV,
    '_BODY = {"internal": np.eye(3), "openxr": np.eye(3), "unity": _MIRROR_Z}',
    '_BODY = {"internal": np.eye(3), "openxr": np.eye(3), "unity": np.eye(3)}')],
    "tests/core/test_conventions.py tests/daemon/wire/test_daemon_payloads.py tests/daemon/wire/test_daemon_payloads_fast.py tests/models/test_estimate_cli.py tests/sim_devices/test_sim_xr.py"),
 "openxr_forward_and_up_flipped": m([(CONV,
    "_OPENXR = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])",
    "_OPENXR = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])")],
    "tests/core/test_conventions.py tests/daemon/wire/test_daemon_payloads.py tests/daemon/wire/test_daemon_payloads_fast.py tests/models/test_estimate_cli.py tests/sim_devices/test_sim_xr.py"),
 # -- the published base pose (items 1, 2, 5): T_D_W's rotation sent for T_W_D
 "base_pose_publishes_the_inverse_rotation": m([("daemon/wire/payloads.py",
    '"position": pose.translation.tolist(),\n        "orientation": pose.quat_xyzw.tolist(),\n        "position_std_m"',
    '"position": pose.translation.tolist(),\n        "orientation": pose.rotation.inv().as_quat().tolist(),\n        "position_std_m"')],
    "tests/daemon/wire/test_daemon_payloads.py tests/daemon/service/test_daemon_integration.py tests/demo/test_demo.py tests/daemon/replay/test_replay.py"),
 # -- the simulated headset's output (item 3): the frame-contract v1 defect, M R Mᵀ
 "sim_openxr_rotation_conjugated": m([("sim_devices/xr_frames.py",
    "return Rotation.from_matrix(_SCENE_TO_OPENXR @ R_scene_X.as_matrix())",
    "return Rotation.from_matrix(_SCENE_TO_OPENXR @ R_scene_X.as_matrix() @ _SCENE_TO_OPENXR.T)")],
    "tests/sim_devices/test_sim_xr.py tests/sim_devices/test_sim_xr_scene.py tests/sim_devices/test_sim_session.py tests/sim_devices/test_sim_sessions_cli.py tests/models/test_estimate_cli.py"),
 # -- the estimate CLI's input (item 4)
 "estimate_cli_fingertip_orientation_not_converted": m([("models/estimate_cli.py",
    "else conventions.orientation_to_internal(p.fingertip_orientation, world),",
    "else p.fingertip_orientation,")], "tests/models/test_estimate_cli.py"),
 # -- the demo's own error figure (item 5)
 "demo_error_leaves_out_the_vertical": m([("demo/run.py",
    'return {"position_error_mm": round(float(np.linalg.norm(dpos)) * 1e3, 2),',
    'return {"position_error_mm": round(float(np.linalg.norm(dpos[:2])) * 1e3, 2),')], "tests/demo/test_demo.py"),
 # -- a golden regenerated by a wrong estimator, the estimator still wrong when the tests run (item 6)
 "golden_regenerated_with_a_wrong_estimate": m([(GEOM, "ra = (p + rp @ o) @ R.T", "ra = (p + rp.transpose(0, 2, 1) @ o) @ R.T")],
    "tests/daemon/replay/test_golden.py tests/daemon/replay/test_replay.py", prepare=[REGEN_GOLDEN], restore=["tests/sessions"]),
 # -- the protocol encoder (item 7), the vectors regenerated with it as drivers/vectors.py would
 "protocol_encoder_swaps_buttons_and_status": m([("drivers/protocol.py",
    "frame.buttons & 0xFF,\n            frame.status & 0xFF,", "frame.status & 0xFF,\n            frame.buttons & 0xFF,")],
    PROTOCOL_TESTS, prepare=[REGEN_VECTORS], restore=["docs/protocol-vectors.json"]),
 "protocol_big_endian_both_ways": m([
    ("drivers/protocol.py", '_BASE = struct.Struct("<BBBBIq3f9f")', '_BASE = struct.Struct(">BBBBIq3f9f")'),
    ("drivers/protocol.py", '_ANGLES = struct.Struct("<3f")', '_ANGLES = struct.Struct(">3f")'),
    ("drivers/protocol.py", '_FULL = {c: struct.Struct("<BBBBIq3f9f"', '_FULL = {c: struct.Struct(">BBBBIq3f9f"')],
    PROTOCOL_TESTS, prepare=[REGEN_VECTORS], restore=["docs/protocol-vectors.json"]),
 # -- Foxglove records (item 8)
 # the dict builder, which only the tests call (the recorder writes the pre-encoded text below)
 "foxglove_pose_in_frame_field_renamed": m([("hapticalign/recording/foxglove.py", '"frame_id": str(frame_id),', '"frameId": str(frame_id),')],
    "tests/core/test_recorder.py tests/core/test_foxglove.py"),
 "foxglove_encoded_pose_in_frame_field_renamed": m([("hapticalign/recording/foxglove.py",
    '"frame_id":%s,"pose"', '"frameId":%s,"pose"')], "tests/core/test_recorder.py tests/core/test_foxglove.py"),
 # -- the shipped network's inputs (item 9)
 "network_position_scale_wrong": m([("models/network/inputs.py", "POSITION_SCALE = 2.0 / 0.431", "POSITION_SCALE = 2.0 / 0.5")],
    "tests/models/test_network_shipped.py tests/models/test_network_inputs.py"),
 "network_position_scale_halved": m([("models/network/inputs.py", "POSITION_SCALE = 2.0 / 0.431", "POSITION_SCALE = 1.0 / 0.431")],
    "tests/models/test_network_shipped.py tests/models/test_network_inputs.py"),
 "network_correction_decoded_10x": m([("models/network/recipes.py",
    "t_corr = y[:, :3] / RESIDUAL_SCALE", "t_corr = 10 * y[:, :3] / RESIDUAL_SCALE")],
    "tests/models/test_network_shipped.py tests/models/test_network_model.py"),
 # -- the offline replay (item 10)
 "replay_drops_the_fingertip_stream": m([("daemon/replay/session.py",
    'elif topic in ("/xr/hmd", "/xr/fingertip"):\n                r.on_sample', 'elif topic in ("/xr/hmd",):\n                r.on_sample')],
    "tests/daemon/replay/test_replay.py tests/daemon/replay/test_golden.py"),
 # -- the default hand lag 40 ms wrong (time alignment)
 "hand_lag_default_40ms_wrong": m([("daemon/wire/config.py", "hand_lag_ms: float = _opt(40.0,", "hand_lag_ms: float = _opt(80.0,")],
    "tests/daemon/core/test_daemon_capture.py tests/daemon/core/test_time_alignment.py tests/daemon/wire/test_daemon_config.py tests/daemon/service/test_daemon_integration.py "
    "tests/demo/test_demo.py tests/daemon/replay/test_golden.py"),
 "centred_window_lag_sign": m([(CAPTURE, "tf, th = t_ns + lag_f, t_ns + lag_h", "tf, th = t_ns - lag_f, t_ns + lag_h")],
    "tests/daemon/core/test_daemon_capture.py tests/daemon/core/test_time_alignment.py"),
 "before_window_one_frame_late": m([(CAPTURE,
    "return CaptureWindows(fingertip=(t_ns - w, t_ns), hmd=(t_ns - w, t_ns),",
    "return CaptureWindows(fingertip=(t_ns - w + 34_000_000, t_ns + 34_000_000), hmd=(t_ns - w, t_ns),")],
    "tests/daemon/core/test_daemon_capture.py tests/daemon/core/test_time_alignment.py"),
 "before_pairing_lag_sign": m([(CAPTURE,
    "for s in good])) - int(self.xr.hand_lag_ms * 1e6)", "for s in good])) + int(self.xr.hand_lag_ms * 1e6)")],
    "tests/daemon/core/test_daemon_capture.py tests/daemon/core/test_time_alignment.py"),
 "clock_offset_max_not_min": m([("daemon/core/streams.py",
    "        while mins and mins[-1][1] >= delta:\n            mins.pop()", "        while mins and mins[-1][1] <= delta:\n            mins.pop()")],
    "tests/daemon/core/test_daemon_streams.py tests/daemon/core/test_hostile_clock.py tests/daemon/core/test_daemon_capture.py"),
 "clock_to_host_sign": m([("daemon/core/streams.py",
    "return None if off is None else int(source_time_ns) + off", "return None if off is None else int(source_time_ns) - off")],
    "tests/daemon/core/test_daemon_streams.py tests/daemon/core/test_hostile_clock.py tests/daemon/core/test_daemon_capture.py"),
 # -- estimators
 "geometric_residual_offset_rotated_by_inverse": m([(GEOM, "ra = (p + rp @ o) @ R.T", "ra = (p + rp.transpose(0, 2, 1) @ o) @ R.T")],
    "tests/models/test_estimators.py tests/models/test_estimators_sim.py"),
 "geometric_residual_shifted_1mm": m([(GEOM,
    "return (ra + t - f).ravel(), j.reshape(3 * m, N_PARAMS)", "return (ra + t + 0.001 - f).ravel(), j.reshape(3 * m, N_PARAMS)")],
    "tests/models/test_estimators.py tests/models/test_estimators_sim.py"),
 "fisher_jacobian_rotation_sign": m([("models/estimators/fisher.py",
    "j[:, 0:3] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])",
    "j[:, 0:3] = np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])")], "tests/models/test_estimators.py"),
 "fisher_lever_arm_without_offset": m([("models/estimators/fisher.py",
    "x = R @ (np.asarray(p.pen_position, dtype=float) + rp @ o)", "x = R @ np.asarray(p.pen_position, dtype=float)")],
    "tests/models/test_estimators.py"),
 "subset_chi2_leaves_out_the_projection": m([(GEOM, "nmat = w.T @ w - qw.T @ qw", "nmat = w.T @ w")],
    "tests/models/test_geometric_honesty.py -k chi2"),
 # -- the simulator (the six former simulator-internal tests, the kinematics inverse)
 "touch_lower_arm_10mm_long": m([("sim_devices/physical/kinematics.py", "LOWER_ARM_M = 0.080 + 0.0525", "LOWER_ARM_M = 0.080 + 0.0625")],
    "tests/sim_devices/test_sim_kinematics.py tests/sim_devices/test_sim_noise_field.py"),
 "press_drift_slower_than_asked": m([("sim_devices/physical/scenario.py", "MIN_JERK_PEAK = 1.875", "MIN_JERK_PEAK = 2.0")],
    "tests/sim_devices/test_sim_scenario.py"),
 "moving_pass_swing_smaller": m([("sim_devices/physical/scenario.py", "MOVING_SWING_RAD = 0.12", "MOVING_SWING_RAD = 0.10")],
    "tests/sim_devices/test_sim_scenario.py"),
 "press_truth_grip_before_pen": m([("sim_devices/physical/motion.py",
    "return PressTarget(q, T_D_P, grip, T_W_D @ T_D_P @ grip)", "return PressTarget(q, T_D_P, grip, T_W_D @ grip @ T_D_P)")],
    "tests/sim_devices/test_sim_session.py tests/sim_devices/test_sim_scenario.py"),
 "gimbal_gain_error_doubled": m([("sim_devices/physical/noise.py",
    "q[..., 3:6] = q[..., 3:6] * (1.0 + self.gimbal_gain)", "q[..., 3:6] = q[..., 3:6] * (1.0 + 2 * self.gimbal_gain)")],
    "tests/sim_devices/test_sim_noise_field.py"),
 "lead_in_half_a_second": m([("sim_devices/physical/scenario.py", "lead_in_s: float = 1.0,", "lead_in_s: float = 0.5,")],
    "tests/sim_devices/test_sim_xr.py tests/sim_devices/test_sim_xr_scene.py tests/sim_devices/test_sim_scenario.py"),
 "desk_tilt_3_to_4_degrees": m([("sim_devices/physical/placement.py", "DESK_TILT_DEG = (1.0, 2.0)", "DESK_TILT_DEG = (3.0, 4.0)")],
    "tests/sim_devices/test_sim_xr_scene.py tests/sim_devices/test_sim_placement.py"),
 # -- the drift watch and the refinement by check presses (issue 26's probe)
 # the guard that stops refinement at an alarm deleted: folding goes on, nothing is taken out
 "refine_after_alarm_guard_deleted": m([(REFINE,
    "        if watch.alarm:\n"
    "            self._pending.clear()\n"
    "            cut = watch.alarm_change_from\n"
    "            if cut is None or all(k < cut for k, _ in self.folded):\n"
    "                return None\n"
    "            self.folded = [(k, p) for k, p in self.folded if k < cut]\n"
    "            return self._refit()\n", "")], DRIFT_TESTS + " tests/daemon/service/test_lifecycle_refine.py"),
 # the guard as it was before: nothing more folded at the alarm, but the move's presses stay in the pose
 "refine_keeps_the_moves_presses_at_the_alarm": m([(REFINE,
    "            self.folded = [(k, p) for k, p in self.folded if k < cut]\n            return self._refit()\n",
    "            return None\n")], DRIFT_TESTS + " tests/daemon/service/test_lifecycle_refine.py"),
 # the cut at the most likely change point instead of the earliest plausible one: a late-named
 # change point leaves moved presses in the pose
 "refine_cuts_at_the_most_likely_change_point": m([(REFINE, "cut = watch.alarm_change_from", "cut = watch.alarm_change_at")],
    DRIFT_TESTS),
 "drift_d2_halved": m([(DRIFT, "d2 = float(e @ np.linalg.solve(v, e))", "d2 = 0.5 * float(e @ np.linalg.solve(v, e))")], DRIFT_TESTS),
 "drift_change_statistic_halved": m([(DRIFT, "lam = float(s @ x)", "lam = 0.5 * float(s @ x)")], DRIFT_TESTS),
 "drift_threshold_tenfold": m([(DRIFT, "DEFAULT_H = 40.0 ", "DEFAULT_H = 400.0 ")], DRIFT_TESTS),
}


def restore(mu) -> None:
    paths = sorted({p for p, _, _ in mu["edits"]} | set(mu["restore"]))
    subprocess.run(["git", "checkout", "-q", "--", *paths])


def run(name: str) -> None:
    mu = M[name]
    paths = sorted({p for p, _, _ in mu["edits"]} | set(mu["restore"]))
    dirty = subprocess.run(["git", "status", "--porcelain", "--", *paths], capture_output=True, text=True).stdout
    if dirty.strip():
        sys.exit(f"uncommitted changes in {dirty.split()}; commit or stash them first")
    start = time.monotonic()
    try:
        for path, old, new in mu["edits"]:
            p = pathlib.Path(path)
            s = p.read_text()
            assert s.count(old) == 1, (name, path, s.count(old))
            p.write_text(s.replace(old, new))
        for cmd in mu["prepare"]:
            r = subprocess.run(["nice", *cmd], capture_output=True, text=True, timeout=600)
            print(f"{name}: prepared `{' '.join(cmd[1:])}` (rc {r.returncode})")
        r = subprocess.run(["nice", PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", *mu["tests"]],
                           capture_output=True, text=True, timeout=900)
        lines = r.stdout.strip().splitlines()
        failed = [ln.split("::", 1)[1].split(" ")[0] if "::" in ln else ln for ln in lines if ln.startswith("FAILED")]
        failed += [ln for ln in lines if ln.startswith("ERROR")]      # collection errors name the file and why
        files = sorted({ln.split("::", 1)[0].split("/")[-1] for ln in lines if ln.startswith("FAILED") and "::" in ln})
        print(f"{name}: {lines[-1] if lines else r.stderr[-300:]} [{time.monotonic() - start:.0f} s] "
              f"files failing: {', '.join(files) or 'none'}")
        for f in failed:
            print("   ", f[:140])
        sys.stdout.flush()
    finally:
        restore(mu)


if __name__ == "__main__":
    if sys.argv[1:] == ["--list"]:
        print("\n".join(M))
    elif sys.argv[1:] == ["--all"]:
        for n in M:
            run(n)
    elif len(sys.argv) == 2 and sys.argv[1] in M:
        run(sys.argv[1])
    else:
        sys.exit(f"usage: {sys.argv[0]} NAME | --all | --list")
