"""Test support (not a test module): the bridge cross-built for Windows with MinGW-w64 against the
HD stub built as HD.dll, and run under Wine (Debian's packages: gcc-mingw-w64-x86-64, wine,
wine64; tests/provision.sh installs them as root).

Each test session makes its own Wine prefix in a temporary folder (the first start writes a whole
Windows tree: seconds) and ends its own wineserver when done. The stub's trajectory must then be on
the wall clock (HDSTUB_CLOCK=realtime: Wine's monotonic clock is CLOCK_MONOTONIC_RAW, not the
host's CLOCK_MONOTONIC)."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from support.bridge import BRIDGE_DIR

MINGW_CC = "x86_64-w64-mingw32-gcc"
_missing = [name for name in (MINGW_CC, "wine", "wineboot", "wineserver", "make") if shutil.which(name) is None]
needs_wine = pytest.mark.skipif(bool(_missing), reason=f"not installed: {', '.join(_missing)} (tests/provision.sh "
                                                         "installs gcc-mingw-w64-x86-64, wine and wine64 as root)")


def build_windows_stub_bridge(build: Path) -> Path:
    """make win-stub-bridge into ``build``; the .exe's path (HD.dll lies beside it)."""
    r = subprocess.run(["make", "-s", "-C", str(BRIDGE_DIR), "win-stub-bridge", f"BUILD={build}"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return build / "win" / "hapticalign_bridge_stub.exe"


def make_prefix(prefix: Path) -> dict:
    """A fresh Wine prefix at ``prefix``, booted; the environment to run programs in it."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    # no Mono or Gecko install dialogs, no debug chatter: a headless console program
    env.update(WINEPREFIX=str(prefix), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    r = subprocess.run(["wineboot", "--init"], env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    return env


def stop_wineserver(env: dict) -> None:
    """End this prefix's wineserver (only ours: the prefix is the test's own)."""
    subprocess.run(["wineserver", "-k"], env=env, capture_output=True, timeout=30)
