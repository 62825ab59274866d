"""Issue 28's smaller items, as a user meets them: `hapticalign --help` lines its commands up in one
column; docs/daemon.md names only device nodes the udev rule makes; `bench accuracy --help` says
what --quick takes as measured and offers --json."""
import re
import subprocess
import sys
from support.paths import REPO

ROOT = REPO


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "hapticalign", *args], capture_output=True, text=True, timeout=60)


def test_top_help_aligns_every_command_description():
    r = _cli("--help")
    assert r.returncode == 0
    rows = r.stdout.split("commands:\n", 1)[1].splitlines()
    assert len(rows) > 20 and any(" " in row.strip().split("  ")[0] for row in rows)   # two-word ones among them
    starts = {re.match(r"  \S+(?: \S+)?\s+", row).end() for row in rows}
    assert len(starts) == 1, "\n".join(rows)


def test_daemon_docs_name_the_device_nodes_the_udev_rule_makes():
    rules = (ROOT / "systemd" / "99-hapticalign-touch.rules").read_text()
    made = {f"/dev/{name}" for line in rules.splitlines() if not line.startswith("#")
            for name in re.findall(r'SYMLINK\+="([^"]+)"', line)}
    assert "/dev/touch-haptic" in made
    named = set(re.findall(r"/dev/[A-Za-z0-9_-]*touch[A-Za-z0-9_-]*", (ROOT / "docs" / "daemon.md").read_text()))
    assert named and named <= made, named - made


def test_bench_accuracy_help_is_true_about_quick_and_offers_json():
    r = _cli("bench", "accuracy", "--help")
    text = " ".join(r.stdout.split())
    assert r.returncode == 0 and "under 60 s" not in text and "--json" in text
    assert re.search(r"--quick fewer sessions, same code path \(20 s wall measured 2026-12-25", text), text


def test_bench_accuracy_json_is_one_object_of_figures(tmp_path):
    import json
    import math

    r = subprocess.run([sys.executable, "-m", "hapticalign", "bench", "accuracy", "--quick", "--json", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)                     # the whole of stdout: one object
    assert "wrote" in r.stderr and (tmp_path / "benchmarks.md").is_file()
    assert {"deterministic", "geometric"} <= set(out["methods"]) and set(out["main"]) == {"paper", "desk"}
    geo = out["main"]["desk"]["geometric"]
    assert math.isfinite(geo["distance_rmse_mm"]) and 0 < geo["distance_rmse_mm"] < 100 and len(geo["rotation_rmse_deg_paper_euler"]) == 3
    for prof in out["profiles"].values():
        for proto in prof.values():
            assert proto["oracle"]["distance_rmse_mm"] > 0 and "geometric" in proto["methods"]
