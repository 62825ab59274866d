"""The reference Unity package compiled the outside way: Mono's C# compiler (mcs) builds a test's
driver with the package's runtime files and a stand-in for the few UnityEngine types they use, and
mono runs it; the driver prints ``name value`` lines."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

UNITY = Path(__file__).resolve().parents[2] / "clients" / "unity"
MCS, MONO = shutil.which("mcs"), shutil.which("mono")
needs_mono = pytest.mark.skipif(MCS is None or MONO is None, reason="no mcs/mono here (Debian: apt-get install mono-mcs)")


def run_driver(tmp: Path, driver_cs: str) -> dict[str, str]:
    """Compile ``driver_cs`` with FrameContract.cs and Wire.cs (warnings are errors), run it; its lines as {name: rest}."""
    (tmp / "Driver.cs").write_text(driver_cs)
    exe = tmp / "driver.exe"
    build = subprocess.run([MCS, "-nologo", "-warnaserror", f"-out:{exe}", str(tmp / "Driver.cs"),
                            str(UNITY / "Tests" / "UnityStandIns.cs"), str(UNITY / "Runtime" / "FrameContract.cs"),
                            str(UNITY / "Runtime" / "Wire.cs")], capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stdout + build.stderr
    run = subprocess.run([MONO, str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    return dict(line.split(" ", 1) for line in run.stdout.splitlines())
