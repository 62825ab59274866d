"""The C frame encoder (drivers/bridge) is byte-compatible with docs/protocol-vectors.json."""
import shutil
import subprocess

import pytest
from support.paths import REPO

BRIDGE = REPO / "drivers" / "bridge"


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler on this machine")
def test_c_encoder_matches_every_vector(tmp_path):
    r = subprocess.run(["make", "-s", "-C", str(BRIDGE), "test", f"BUILD={tmp_path}"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 failed" in r.stdout
    assert r.stdout.count("ok   ") >= 9
