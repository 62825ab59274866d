"""Issue 28: `hapticalign estimate` refuses keys the contract does not have, naming the key and the
nearest valid one; each error goes to stderr too, with its input line number; presses are numbered
from 1 as the daemon numbers them. The real CLI as a subprocess; the input is written by hand."""
import json
import subprocess
import sys

PRESS = {"hmd_position": [0.0, 1.6, 0.0], "fingertip_position": [0.1, 1.0, -0.4],
         "fingertip_orientation": [0.0, 0.0, 0.0, 1.0], "pen_position": [0.0, 0.05, 0.1],
         "pen_orientation": [0.0, 0.0, 0.0, 1.0]}


def _estimate(tmp_path, lines):
    f = tmp_path / "in.jsonl"
    f.write_text("".join(json.dumps(x) + "\n" for x in lines))
    return subprocess.run([sys.executable, "-m", "hapticalign", "estimate", str(f)], capture_output=True, text=True,
                          timeout=120), f


def test_unknown_keys_line_numbers_and_press_numbers(tmp_path):
    misspelt = [dict(PRESS) for _ in range(6)]
    misspelt[2] = {k if k != "pen_position" else "pen_positon": v for k, v in PRESS.items()}
    extra = {"presses": [dict(PRESS) for _ in range(6)], "colour": "red"}
    bad_third = [dict(PRESS) for _ in range(6)]
    bad_third[2] = {**PRESS, "hmd_position": [0.0, "1.6", 0.0]}
    r, f = _estimate(tmp_path, [{"presses": misspelt}, extra, {"presses": bad_third}])
    assert r.returncode == 1, r.stderr
    out = [json.loads(ln) for ln in r.stdout.splitlines()]
    assert len(out) == 3 and all("error" in o for o in out)
    assert out[0]["error"] == "press 3: unknown key 'pen_positon'; did you mean 'pen_position'?", out[0]
    assert out[1]["error"].startswith("unknown key 'colour'") and "presses" in out[1]["error"], out[1]
    assert out[2]["error"].startswith("press 3.hmd_position"), out[2]
    err = r.stderr.splitlines()
    assert err == [f"hapticalign estimate: {f} line {n}: {o['error']}" for n, o in zip((1, 2, 3), out)], r.stderr
