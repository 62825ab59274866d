"""Test support (not a test module): the OpenHaptics bridge built against the HD API stub
(drivers/bridge/hdstub), and trajectory files for the stub (format: drivers/bridge/hdstub/hdstub.c)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

BRIDGE_DIR = Path(__file__).resolve().parents[2] / "drivers" / "bridge"
needs_cc = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                              reason="no C compiler or make on this machine")


def build_stub_bridge(build: Path) -> Path:
    """make stub-bridge into ``build``; the binary's path."""
    r = subprocess.run(["make", "-s", "-C", str(BRIDGE_DIR), "stub-bridge", f"BUILD={build}"], capture_output=True,
                       text=True, timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    return build / "hapticalign_bridge_stub"


def sample_line(t_ns: int, T_mm: np.ndarray, joints=(0.0, 0.0, 0.0), gimbal=(0.0, 0.0, 0.0), buttons: int = 0,
                inkwell: int = 0) -> str:
    """One ``s`` record: T_mm is the 4x4 homogeneous pose of the stylus in {D} (mm), written
    column-major as OpenHaptics' HD_CURRENT_TRANSFORM is."""
    m = np.asarray(T_mm, dtype=float).flatten(order="F")
    vals = " ".join(repr(float(v)) for v in (*m, *joints, *gimbal))
    return f"s {int(t_ns)} {vals} {int(buttons)} {int(inkwell)}\n"


def pose_mm(R: np.ndarray, p_mm) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p_mm
    return T


def scenario_samples(scenario, rate_hz: float) -> list:
    """(scenario s, T_D_P as a 4x4 in mm, joints, buttons) at ``rate_hz`` over the simulator's script
    (the stub holds each record until the next; the bridge samples at 1 kHz)."""
    out = []
    for k in range(int(scenario.duration_s * rate_hz) + 1):
        t = k / rate_hz
        pose = scenario.stylus_pose(t)
        T = np.eye(4)
        T[:3, :3] = pose.rotation.as_matrix()
        T[:3, 3] = pose.translation * 1000.0            # OpenHaptics reports millimetres
        out.append((t, T, scenario.joints(t), scenario.buttons(t)))
    return out
