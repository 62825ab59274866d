"""The Unity package sends the headset's world (clients/unity/Runtime/Wire.cs, FrameContract.cs):
compiled with Mono's C# compiler against the Vector3/Quaternion stand-ins as tests/clients/test_unity_client.py
does, run, and its HMD payloads read by the daemon's own parser. The anchor-relative pose is
checked against values worked by hand. Skipped where mcs or mono is absent."""
import json

import numpy as np
import pytest

from hapticalign.daemon.wire import payloads
from support.unity import needs_mono, run_driver

pytestmark = needs_mono

ANCHOR_ID = '5f0c1e2a-"quoted"\\back\tslash'
S = float(np.sqrt(0.5))

DRIVER = r"""using System.Globalization;
using UnityEngine;
using HapticAlign;
static class Driver {
    static string N(float v) { return ((double)v).ToString("R", CultureInfo.InvariantCulture); }
    static void Main() {
        var p = new Vector3(0.1f, 1.5f, 0.2f); var q = new Quaternion(0f, 0f, 0f, 1f);
        string session = Wire.NewSessionId();
        System.Console.WriteLine("session " + session);
        System.Console.WriteLine("again " + Wire.NewSessionId());
        System.Console.WriteLine("anchored " + Wire.Hmd(5L, p, q, 1, Wire.WorldId("ANCHOR", true, session)));
        System.Console.WriteLine("lost " + Wire.Hmd(6L, p, q, 2, Wire.WorldId("ANCHOR", false, session)));
        System.Console.WriteLine("noanchor " + Wire.Hmd(7L, p, q, 3, Wire.WorldId("", true, session)));
        System.Console.WriteLine("none " + Wire.Hmd(8L, p, q, 4));
        Vector3 rp; Quaternion rq;
        // an anchor 1 m along +x, turned 90 degrees about +y; a point 1 m ahead of it along +z, turned as it is
        FrameContract.RelativeTo(new Vector3(1f, 0f, 0f), new Quaternion(0f, SQ, 0f, SQ), new Vector3(1f, 0f, 1f),
                                 new Quaternion(0f, SQ, 0f, SQ), out rp, out rq);
        System.Console.WriteLine("rel " + N(rp.x) + " " + N(rp.y) + " " + N(rp.z) + " " + N(rq.x) + " " + N(rq.y) + " " + N(rq.z) + " " + N(rq.w));
    }
    const float SQ = 0.70710678f;
}
""".replace("ANCHOR", ANCHOR_ID.replace("\\", "\\\\").replace('"', '\\"').replace("\t", "\\t"))


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return run_driver(tmp_path_factory.mktemp("unity_world"), DRIVER)


def _hmd(text):
    return payloads.parse_hmd(text.encode(), convention="unity", host_time_ns=0, max_bytes=16384)


def test_hmd_samples_carry_the_anchor_id_or_the_session_id(out):
    # the session id: new at every launch, a GUID's 32 hex digits, within the schema's 200 characters
    assert out["session"].startswith("xr-session-") and len(out["session"]) == 11 + 32 and out["session"] != out["again"]
    assert json.loads(out["anchored"])["world_id"] == ANCHOR_ID     # escaped JSON: the id back exactly
    assert _hmd(out["anchored"]).world_id == ANCHOR_ID
    # the anchor not located, or no anchor id: this launch's session id
    assert _hmd(out["lost"]).world_id == out["session"] and _hmd(out["noanchor"]).world_id == out["session"]
    # the old four-argument payload sends none (the daemon then binds no world: 'unbound')
    assert "world_id" not in json.loads(out["none"]) and _hmd(out["none"]).world_id is None


def test_poses_relative_to_the_anchor_worked_by_hand(out):
    # rotation 90° about +y maps +z to +x, so its inverse maps the offset (0, 0, 1) to (−1, 0, 0); the
    # point's rotation equals the anchor's: relative, none (0, 0, 0, 1)
    v = np.array([float(x) for x in out["rel"].split()])
    assert np.abs(v[:3] - [-1.0, 0.0, 0.0]).max() < 1e-6, v
    assert np.abs(np.abs(v[3:]) - [0.0, 0.0, 0.0, 1.0]).max() < 1e-6, v
