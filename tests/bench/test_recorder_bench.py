"""`hapticalign bench recorder` runs, prints its figures, and every message it wrote reads back."""
import json
import subprocess
import sys


def test_bench_recorder_prints_figures_and_reads_everything_back():
    proc = subprocess.run([sys.executable, "-m", "hapticalign", "bench", "recorder", "--seconds", "2", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["complete"] and r["read_back"] == r["messages"] > 2000
    assert r["mcap_bytes_per_minute"] > 0 and r["write_us_median"] > 0 and r["flush_ms_max"] is not None
