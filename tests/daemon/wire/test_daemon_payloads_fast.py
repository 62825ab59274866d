"""The hand-written hmd / fingertip checks accept exactly what the published JSON Schemas accept,
and a payload they do not accept gets jsonschema's own error."""
import copy
import itertools
import json

import jsonschema
import pytest

from hapticalign.daemon.wire import payloads
from hapticalign.daemon.wire.payloads import PayloadError

GOOD = {
    "hmd": [
        {"t_ns": 1, "position": [0.1, 1.6, -0.3], "orientation": [0, 0, 0, 1]},
        {"t_ns": 123456789012345, "position": [0, 0, 0], "orientation": [0.5, 0.5, 0.5, 0.5], "seq": 0, "sim": True},
        {"t_ns": 7.0, "position": [1, 2, 3], "orientation": [0.0, 1.0, 0.0, 0.0], "seq": 4.0, "sim": False},
        {"t_ns": 8, "position": [1, 2, 3], "orientation": [0, 0, 0, 1], "world_id": "3f2a9c1e-anchor"},
    ],
    "fingertip": [
        {"t_ns": 1, "tracked": True, "position": [0.1, 1.2, -0.3]},
        {"t_ns": 2, "tracked": False},
        {"t_ns": 3, "tracked": False, "position": [0, 0, 0], "orientation": [0, 0, 0, 1], "confidence": 0, "seq": 9},
        {"t_ns": 4, "tracked": True, "position": [1, 2, 3], "confidence": 1, "sim": True, "seq": 2.0},
        {"t_ns": 5, "tracked": True, "position": [1.5, 2, 3], "confidence": 0.5, "orientation": [1, 0, 0, 0]},
    ],
}
# values that break each type in some way: strings, bools for numbers, null, nested, fractional ints
ODD = ["1", True, False, None, [], {}, [1, 2], [1, 2, 3], [1, 2, 3, 4], [1, 2, 3, 4, 5], ["a", 2, 3],
       [True, 0, 0], [None, 0, 0], [[0], 0, 0], [0, 0, "0", 0], 0, 1, -1, 0.5, 1.5, -0.1, 2, 1e300, 3.0, -3.0,
       "", "w" * 200, "w" * 201]


def _variants(name):
    extra = "confidence" if name == "hmd" else "bogus"
    for good in GOOD[name]:
        yield good
        for key in list(good) + ["seq", "sim", "orientation", "position", "confidence", "world_id", extra]:
            d = copy.deepcopy(good)
            d.pop(key, None)
            yield d
            for v in ODD:
                d = copy.deepcopy(good)
                d[key] = v
                yield d
        for a, b in itertools.combinations(list(good), 2):   # two fields gone at once
            yield {k: v for k, v in good.items() if k not in (a, b)}
    yield from ([], "x", 1, None, [GOOD[name][0]])


@pytest.mark.parametrize("name", ["hmd", "fingertip"])
def test_the_fast_check_agrees_with_the_json_schema(name):
    validator = jsonschema.validators.validator_for(payloads.schema(name))(payloads.schema(name))
    fast = payloads._FAST_CHECKS[name]
    n_valid = n = 0
    for obj in _variants(name):
        ok = validator.is_valid(obj)
        assert fast(obj) == ok, (name, obj)
        n += 1
        n_valid += ok
    assert n > 300 and 20 < n_valid < n - 100   # both kinds well represented


@pytest.mark.parametrize("name", ["hmd", "fingertip"])
def test_a_rejected_payload_carries_jsonschemas_message(name):
    validator = jsonschema.validators.validator_for(payloads.schema(name))(payloads.schema(name))
    seen = 0
    for obj in _variants(name):
        if validator.is_valid(obj):
            assert payloads.decode(json.dumps(obj).encode(), name, max_bytes=1 << 16) == obj
            continue
        e = sorted(validator.iter_errors(obj), key=lambda e: list(e.absolute_path))[0]
        where = "/".join(str(p) for p in e.absolute_path) or "(top level)"
        with pytest.raises(PayloadError) as exc:
            payloads.decode(json.dumps(obj).encode(), name, max_bytes=1 << 16)
        assert exc.value.reason == "schema"
        assert str(exc.value) == f"does not match schema {name}: at {where}: {e.message[:200]}"
        seen += 1
    assert seen > 100


@pytest.mark.parametrize("conv", ["openxr", "unity", "internal"])
def test_world_conversion_on_plain_floats_matches_the_numpy_and_scipy_path(conv):
    import numpy as np
    from scipy.spatial.transform import Rotation

    from hapticalign import conventions
    from hapticalign.core import ABSURD_WORLD_M, as_quaternion, as_vector3

    rng = np.random.default_rng(8)
    for k, r in enumerate(Rotation.random(300, random_state=rng)):
        p = (rng.uniform(-3, 3, 3)).tolist()
        if k % 3 == 0:
            p = [int(v) for v in p]        # JSON integers too
        q = (r.as_quat() * (1 + rng.uniform(-5e-4, 5e-4))).tolist()   # within the norm tolerance
        fast_p = payloads._world_position(p, "position", conv)
        ref_p = conventions.position_to_internal(as_vector3(p, "position", limit_m=ABSURD_WORLD_M), conv)
        assert fast_p.tolist() == ref_p.tolist()      # M holds 0 and ±1: exactly equal
        sample = payloads.ParsedWorldSample(0, 0, fast_p, payloads._checked_quaternion(q, "orientation"), conv)
        fast_r = sample.orientation                    # built lazily, on first access
        ref_r = conventions.orientation_to_internal(as_quaternion(q, "orientation"), conv)
        assert (fast_r.inv() * ref_r).magnitude() < 1e-12
        assert sample.quat_xyzw == tuple(fast_r.as_quat().tolist())


@pytest.mark.parametrize("conv", ["openxr", "unity", "internal"])
def test_a_recorded_batch_gets_the_quaternions_each_sample_would_give_alone(conv):
    import numpy as np
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(9)
    quats = [tuple(q) for q in Rotation.random(40, random_state=rng).as_quat().tolist()]
    batch = [payloads.ParsedWorldSample(k, k, np.zeros(3), q, conv) for k, q in enumerate(quats)]
    alone = [payloads.ParsedWorldSample(k, k, np.zeros(3), q, conv) for k, q in enumerate(quats)]
    untracked = payloads.ParsedWorldSample(0, 0, np.zeros(3), None, conv, tracked=False)
    payloads.fill_world_quats(batch + [untracked])
    assert all(s.__dict__["_orientation"] is None for s in batch)      # no Rotation per sample
    assert [s.quat_xyzw for s in batch] == [tuple(s.orientation.as_quat().tolist()) for s in alone]
    assert [s.to_json() for s in batch] == [s.to_json() for s in alone]
    assert untracked.quat_xyzw is None and "orientation" not in untracked.to_json()
    # by hand: an app's identity orientation is the internal matrix whose rows are internal x, y, z
    # in the app's world axes, [[0, 0, -1], [-1, 0, 0], [0, 1, 0]] for OpenXR; Unity's S·S cancels
    # on an identity. Its quaternion: w = √(1 + trace)/2 = 1/2, x = (m21 − m12)/4w = 1/2,
    # y = (m02 − m20)/4w = −1/2, z = (m10 − m01)/4w = −1/2.
    ident = payloads.ParsedWorldSample(0, 0, np.zeros(3), (0.0, 0.0, 0.0, 1.0), conv)
    payloads.fill_world_quats([ident])
    want = np.array([0.0, 0.0, 0.0, 1.0] if conv == "internal" else [0.5, -0.5, -0.5, 0.5])
    got = np.array(ident.quat_xyzw)
    assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-12, got


@pytest.mark.parametrize("value, name, match", [
    ([0, 0, 100.001], "position", "absurd"), ([1e100, 1e100, 0], "position", "absurd"),
    ([0, 0, 0, 1.01], "orientation", "norm"), ([0, 0, 0, 0], "orientation", "norm"),
])
def test_world_conversion_refuses_what_the_core_checks_refuse_with_their_message(value, name, match):
    from hapticalign.errors import InputError

    with pytest.raises(InputError, match=match):
        if name == "position":
            payloads._world_position(value, name, "openxr")
        else:
            payloads._checked_quaternion(value, name)


# Hand-written axis maps (docs/conventions.md, the frame contract): internal x forward, y left, z up.
# OpenXR: x right, y up, -z forward, so internal = (-z, -x, y). Unity = OpenXR mirrored in z.
M_OPENXR = [[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]


@pytest.mark.parametrize("conv, given, want", [
    ("openxr", [1, 2, 3], [-3.0, -1.0, 2.0]),
    ("openxr", [0.0, 1.6, -0.5], [0.5, 0.0, 1.6]),        # 1.6 m up, 0.5 m forward
    ("unity", [1, 2, 3], [3.0, -1.0, 2.0]),
    ("unity", [0.0, 1.6, 0.5], [0.5, 0.0, 1.6]),           # Unity's +z is forward
    ("internal", [1, 2, 3], [1.0, 2.0, 3.0]),
])
def test_world_position_fast_path_lands_where_the_axis_map_written_here_says(conv, given, want):
    assert payloads._world_position(given, "position", conv).tolist() == want


@pytest.mark.parametrize("conv, quat", [("openxr", [0, 0, 0, 1]), ("unity", [0, 0, 0, 1]),
                                        ("openxr", [0, 0.7071067811865476, 0, 0.7071067811865476])])
def test_world_orientation_fast_path_changes_only_the_world_side(conv, quat):
    """R_internal = M·R (OpenXR); Unity = (-x, -y, z, w) of the OpenXR quaternion. Physically: a
    fingertip joint whose -z (toward the tip) points along the OpenXR world's forward (-z) points
    along internal +x; after a turn of +90 deg about OpenXR +y (up) it points to OpenXR -x, i.e. left,
    which is internal +y."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    q = list(quat)
    if conv == "unity":
        q = [-q[0], -q[1], q[2], q[3]]                     # the Unity form of this OpenXR pose
    sample = payloads.ParsedWorldSample(0, 0, np.zeros(3), payloads._checked_quaternion(q, "orientation"), conv)
    want = Rotation.from_matrix(M_OPENXR) * Rotation.from_quat(quat)
    assert (sample.orientation.inv() * want).magnitude() < 1e-9
    tip = sample.orientation.apply([0.0, 0.0, -1.0])
    np.testing.assert_allclose(tip, [1, 0, 0] if quat[1] == 0 else [0, 1, 0], atol=1e-9)
    batch = [payloads.ParsedWorldSample(0, 0, np.zeros(3), tuple(q), conv)]
    payloads.fill_world_quats(batch)
    assert (Rotation.from_quat(batch[0].quat_xyzw).inv() * want).magnitude() < 1e-9
