"""The Unity package's pure math (clients/unity/Runtime/FrameContract.cs, Wire.cs) compiled with Mono's
C# compiler (Debian: mono-mcs) against tiny Vector3/Quaternion stand-ins, run, and checked against
the frame contract's worked examples (clients/fixtures/frames.json): the expected values come from
the fixture only; the C# driver gets the inputs. Skipped where mcs or mono is absent.
(The MonoBehaviours need UnityEngine and XR Hands and are not built here.)"""
import json

import numpy as np
import pytest

from support.frames import CASES, quat_angle_deg
from hapticalign.daemon.wire import payloads
from support.unity import needs_mono, run_driver

pytestmark = needs_mono


def _v(p):
    return "new Vector3(%rf, %rf, %rf)" % tuple(float(x) for x in p)


def _q(q):
    return "new Quaternion(%rf, %rf, %rf, %rf)" % tuple(float(x) for x in q)


def _driver() -> str:
    """C# that prints one line per computed value: '<name> <numbers>'; inputs only, from the fixture."""
    lines = []
    for c in CASES:
        n, b, s, f = c["name"], c["base_pose"], c["stylus"], c["fingertip"]
        lines += [
            f'P("{n}.base.unity.p", FrameContract.MirrorPosition({_v(b["openxr"]["position_m"])}));',
            f'Q("{n}.base.unity.q", FrameContract.MirrorRotation({_q(b["openxr"]["quat_xyzw"])}));',
            f'P("{n}.base.openxr.p", FrameContract.MirrorPosition({_v(b["unity"]["position_m"])}));',
            f'Q("{n}.base.openxr.q", FrameContract.MirrorRotation({_q(b["unity"]["quat_xyzw"])}));',
            f'P("{n}.fingertip.unity.p", FrameContract.MirrorPosition({_v(f["openxr"]["position_m"])}));',
            f'Q("{n}.fingertip.unity.q", FrameContract.MirrorRotation({_q(f["openxr"]["quat_xyzw"])}));',
            f'{{ Vector3 sp; Quaternion sq; FrameContract.StylusInWorld({_v(b["unity"]["position_m"])}, {_q(b["unity"]["quat_xyzw"])}, '
            f'{_v(s["T_D_P"]["position_m"])}, {_q(s["T_D_P"]["quat_xyzw"])}, out sp, out sq); '
            f'P("{n}.stylus.unity.p", sp); Q("{n}.stylus.unity.q", sq); }}',
        ]
        for i, d in enumerate(b["device_points"]):
            lines.append(f'P("{n}.point{i}.unity", FrameContract.DevicePointInWorld({_v(b["unity"]["position_m"])}, '
                         f'{_q(b["unity"]["quat_xyzw"])}, {_v(d["device_mm"])}));')
        p, q = f["unity"]["position_m"], f["unity"]["quat_xyzw"]
        lines.append(f'System.Console.WriteLine("{n}.wire.hmd " + Wire.Hmd(1234567890123L, {_v(p)}, {_q(q)}, 7));')
        lines.append(f'System.Console.WriteLine("{n}.wire.tip " + Wire.Fingertip(1234567890123L, true, {_v(p)}, {_q(q)}, 8));')
        lines.append(f'System.Console.WriteLine("{n}.wire.lost " + Wire.Fingertip(5L, false, {_v(p)}, {_q(q)}, 9));')
        lines.append(f'System.Console.WriteLine("{n}.wire.put " + Wire.Put("xr/hmd", Wire.Hmd(1L, {_v(p)}, {_q(q)}, 0)));')
    body = "\n        ".join(lines)
    return f"""using System.Globalization;
using UnityEngine;
using HapticAlign;
static class Driver {{
    static string N(float v) {{ return ((double)v).ToString("R", CultureInfo.InvariantCulture); }}
    static void P(string n, Vector3 v) {{ System.Console.WriteLine(n + " " + N(v.x) + " " + N(v.y) + " " + N(v.z)); }}
    static void Q(string n, Quaternion q) {{ System.Console.WriteLine(n + " " + N(q.x) + " " + N(q.y) + " " + N(q.z) + " " + N(q.w)); }}
    static void Main() {{
        {body}
    }}
}}
"""


@pytest.fixture(scope="module")
def computed(tmp_path_factory):
    lines = run_driver(tmp_path_factory.mktemp("unity"), _driver())
    out = {}
    for name, rest in lines.items():
        out[name] = rest if ".wire." in name else np.array([float(x) for x in rest.split()])
    return out


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_unity_frame_math_matches_the_worked_examples(computed, case):
    n, b, s, f = case["name"], case["base_pose"], case["stylus"], case["fingertip"]
    tol_m, tol_deg = 2e-6, 1e-3      # float32 arithmetic
    for what, expected in (("base.unity", b["unity"]), ("base.openxr", b["openxr"]), ("fingertip.unity", f["unity"]),
                           ("stylus.unity", s["unity"])):
        assert np.abs(computed[f"{n}.{what}.p"] - expected["position_m"]).max() < tol_m, what
        assert quat_angle_deg(computed[f"{n}.{what}.q"], expected["quat_xyzw"]) < tol_deg, what
    for i, d in enumerate(b["device_points"]):
        assert np.abs(computed[f"{n}.point{i}.unity"] - d["unity_m"]).max() < tol_m, d


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_unity_payloads_are_what_the_daemon_accepts(computed, case):
    n = case["name"]
    kw = {"convention": "unity", "host_time_ns": 0, "max_bytes": 16384}
    hmd = json.loads(computed[f"{n}.wire.hmd"])
    assert hmd["t_ns"] == 1234567890123 and hmd["seq"] == 7
    payloads.parse_hmd(computed[f"{n}.wire.hmd"].encode(), **kw)
    payloads.parse_fingertip(computed[f"{n}.wire.tip"].encode(), **kw)
    lost = payloads.parse_fingertip(computed[f"{n}.wire.lost"].encode(), **kw)
    assert not lost.tracked
    # float32 in Unity, printed round-trip: the fixture's numbers to float32 precision
    assert np.abs(np.array(hmd["position"]) - case["fingertip"]["unity"]["position_m"]).max() < 1e-7
    put = json.loads(computed[f"{n}.wire.put"])
    assert put["op"] == "put" and put["key"] == "xr/hmd" and put["payload"]["t_ns"] == 1
    # and the gateway takes the frame as it is
    from hapticalign.gateway.protocol import Put, parse_frame

    assert isinstance(parse_frame(computed[f"{n}.wire.put"], convention="unity", max_payload_bytes=16384), Put)
