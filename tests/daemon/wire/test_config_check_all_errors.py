"""Issue 28: `hapticalign config check` reports every error of a file (and of the environment) in one
run, one line each naming the key, with the nearest valid key for a misspelt one; exit 2."""
import os
import subprocess
import sys


def test_every_error_in_one_run(tmp_path):
    f = tmp_path / "lab1.toml"
    f.write_text('station = "lab 1"\n[capture]\nwindow_ms = -3\nstale_ms = "x"\n[xr]\nhand_lagms = 40\n'
                 '[session]\nfinish_count = 3\n')
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
    env["HAPTICALIGN_XR_HMD_LAG_MS"] = "soon"
    r = subprocess.run([sys.executable, "-m", "hapticalign", "config", "check", str(f)], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode == 2 and r.stdout == "", r.stdout
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("hapticalign config check: error: ")]
    said = "\n".join(errors)
    for needle in ("capture.window_ms: -3.0 is impossible", "capture.stale_ms: expected a number",
                   "unknown key xr.hand_lagms (did you mean 'hand_lag_ms'?)", "session.finish_count: 3 is impossible",
                   "station: 'lab 1'", "HAPTICALIGN_XR_HMD_LAG_MS: xr.hmd_lag_ms"):
        assert sum(needle in e for e in errors) == 1, (needle, said)
    assert len(errors) == 6 and r.stderr.splitlines()[-1].endswith("6 errors"), r.stderr
