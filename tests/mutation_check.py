"""Mutation check by hand (docs/testing.md): put one deliberate small bug into a core function, run
the tests that should catch it, then put the file back with ``git checkout``.

    .venv/bin/python tests/mutation_check.py NAME      # from the repository root; NAME below
    .venv/bin/python tests/mutation_check.py --list

Not collected by pytest (no test_ prefix). Commit or stash first: the mutated file is checked out
from git afterwards, so uncommitted edits to it would be lost.
"""
import subprocess, sys, pathlib
M = {
 "unity_body_mirror_dropped": ("hapticalign/conventions.py",
    '_BODY = {"internal": np.eye(3), "openxr": np.eye(3), "unity": _MIRROR_Z}',
    '_BODY = {"internal": np.eye(3), "openxr": np.eye(3), "unity": np.eye(3)}',
    "tests/test_conventions.py tests/test_daemon_payloads.py tests/test_daemon_payloads_fast.py tests/test_estimate_cli.py tests/test_sim_xr.py"),
 "openxr_forward_and_up_flipped": ("hapticalign/conventions.py",
    '_OPENXR = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])',
    '_OPENXR = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])',
    "tests/test_conventions.py tests/test_daemon_payloads.py tests/test_daemon_payloads_fast.py tests/test_estimate_cli.py tests/test_sim_xr.py"),
 "centred_window_lag_sign": ("daemon/capture.py",
    "tf, th = t_ns + lag_f, t_ns + lag_h",
    "tf, th = t_ns - lag_f, t_ns + lag_h",
    "tests/test_daemon_capture.py tests/test_time_alignment.py"),
 "before_window_one_frame_late": ("daemon/capture.py",
    "return CaptureWindows(fingertip=(t_ns - w, t_ns), hmd=(t_ns - w, t_ns),",
    "return CaptureWindows(fingertip=(t_ns - w + 34_000_000, t_ns + 34_000_000), hmd=(t_ns - w, t_ns),",
    "tests/test_daemon_capture.py tests/test_time_alignment.py"),
 "before_pairing_lag_sign": ("daemon/capture.py",
    "for s in good])) - int(self.xr.hand_lag_ms * 1e6)",
    "for s in good])) + int(self.xr.hand_lag_ms * 1e6)",
    "tests/test_daemon_capture.py tests/test_time_alignment.py"),
 "clock_offset_max_not_min": ("daemon/streams.py",
    "        while mins and mins[-1][1] >= delta:\n            mins.pop()",
    "        while mins and mins[-1][1] <= delta:\n            mins.pop()",
    "tests/test_daemon_streams.py tests/test_hostile_clock.py tests/test_daemon_capture.py"),
 "clock_to_host_sign": ("daemon/streams.py",
    "return None if off is None else int(source_time_ns) + off",
    "return None if off is None else int(source_time_ns) - off",
    "tests/test_daemon_streams.py tests/test_hostile_clock.py tests/test_daemon_capture.py"),
 "geometric_residual_offset_rotated_by_inverse": ("models/estimators/geometric_model.py",
    "ra = (p + rp @ o) @ R.T",
    "ra = (p + rp.transpose(0, 2, 1) @ o) @ R.T",
    "tests/test_estimators.py tests/test_estimators_sim.py"),
 "geometric_residual_shifted_1mm": ("models/estimators/geometric_model.py",
    "return (ra + t - f).ravel(), j.reshape(3 * m, N_PARAMS)",
    "return (ra + t + 0.001 - f).ravel(), j.reshape(3 * m, N_PARAMS)",
    "tests/test_estimators.py tests/test_estimators_sim.py"),
 "fisher_jacobian_rotation_sign": ("models/estimators/fisher.py",
    "j[:, 0:3] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])",
    "j[:, 0:3] = np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])",
    "tests/test_estimators.py"),
 "fisher_lever_arm_without_offset": ("models/estimators/fisher.py",
    "x = R @ (np.asarray(p.pen_position, dtype=float) + rp @ o)",
    "x = R @ np.asarray(p.pen_position, dtype=float)",
    "tests/test_estimators.py"),
}
if sys.argv[1:] == ["--list"]:
    print("\n".join(M))
    sys.exit(0)
if len(sys.argv) != 2 or sys.argv[1] not in M:
    sys.exit(f"usage: {sys.argv[0]} NAME | --list")
name = sys.argv[1]
path, old, new, tests = M[name]
if subprocess.run(["git", "diff", "--quiet", "--", path]).returncode != 0:
    sys.exit(f"{path} has uncommitted changes; commit or stash them first")
p = pathlib.Path(path); s = p.read_text()
assert s.count(old) == 1, (name, s.count(old))
p.write_text(s.replace(old, new))
try:
    r = subprocess.run(["nice", ".venv/bin/python", "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests.split()],
                       capture_output=True, text=True, timeout=600)
    lines = r.stdout.strip().splitlines()
    failed = [l.split("::", 1)[1].split(" ")[0] if "::" in l else l for l in lines if l.startswith("FAILED")]
    print(f"{name}: {lines[-1] if lines else r.stderr[-300:]}")
    for f in failed: print("   ", f[:110])
finally:
    subprocess.run(["git", "checkout", "-q", "--", path])
