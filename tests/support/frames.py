"""The frame contract's worked examples (clients/fixtures/frames.json) and plain-numpy pose maths
written here, in the tests, so no expected value passes through hapticalign's converters."""
import json
from pathlib import Path

import numpy as np

FRAMES = json.loads((Path(__file__).resolve().parents[2] / "clients" / "fixtures" / "frames.json").read_text())
CASES = FRAMES["cases"]
CASE_IDS = [c["name"] for c in CASES]
MIRROR_Z = np.diag([1.0, 1.0, -1.0])


def quat_matrix(q) -> np.ndarray:
    """3×3 rotation matrix of a unit quaternion (x, y, z, w), from the textbook formula."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quat_angle_deg(q1, q2) -> float:
    """The angle between two rotations given as quaternions (q and −q are the same rotation)."""
    a, b = np.asarray(q1, dtype=float), np.asarray(q2, dtype=float)
    chord = min(np.linalg.norm(a - b), np.linalg.norm(a + b))   # well conditioned near 0, unlike acos
    return float(np.degrees(4 * np.arcsin(min(1.0, chord / 2))))


def place_device_point(position, quat, p_D_m, convention: str) -> np.ndarray:
    """Where an app puts a point given in {D} (OpenHaptics axes, m) with a published base_pose.

    OpenXR: p_W = t + R p_D. Unity: the GameObject's local axes are OpenHaptics' with z negated,
    so the local point is (x, y, −z) and p_W = t + R_unity (x, y, −z) in Unity's left-handed world.
    """
    p = np.asarray(p_D_m, dtype=float)
    if convention == "unity":
        p = MIRROR_Z @ p
    return np.asarray(position, dtype=float) + quat_matrix(quat) @ p


# The internal world written in OpenXR's axes: forward = −z, left = −x, up = +y (rows: internal
# x, y, z); Unity's world is OpenXR's with z mirrored.
OPENXR_TO_INTERNAL = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def world_point_to_internal(p, convention: str) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if convention == "unity":
        p = MIRROR_Z @ p
    return OPENXR_TO_INTERNAL @ p if convention in ("openxr", "unity") else p


def matrix_quat(m) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3×3 rotation matrix (Shepperd's method)."""
    m = np.asarray(m, dtype=float)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    return q if q[3] >= 0 else -q


def app_world_pose(position_internal, R_internal, convention: str) -> tuple[list, list]:
    """What an app in ``convention`` sends for a physical frame at an internal pose: only the world
    side changes (OpenXR R = Aᵀ R_int), Unity mirrors z on both sides (S R S)."""
    p = OPENXR_TO_INTERNAL.T @ np.asarray(position_internal, dtype=float)
    r = OPENXR_TO_INTERNAL.T @ np.asarray(R_internal, dtype=float)
    if convention == "unity":
        p, r = MIRROR_Z @ p, MIRROR_Z @ r @ MIRROR_Z
    return p.tolist(), matrix_quat(r).tolist()


def internal_from_app(position, quat, convention: str) -> tuple[np.ndarray, np.ndarray]:
    """(position, 3×3 rotation) inside from an app's pose, by the same rules read backwards."""
    p, r = np.asarray(position, dtype=float), quat_matrix(quat)
    if convention == "unity":
        p, r = MIRROR_Z @ p, MIRROR_Z @ r @ MIRROR_Z
    return OPENXR_TO_INTERNAL @ p, OPENXR_TO_INTERNAL @ r


def app_session(presses, convention: str, *, with_fingertip_orientation: bool = True) -> dict:
    """A ``hapticalign estimate`` session line for internal presses, as an app in ``convention``
    would write it (plain numpy; the pen pose stays in {D})."""
    out = []
    for p in presses:
        hmd, _ = app_world_pose(p.hmd_position, np.eye(3), convention)
        d = {"hmd_position": hmd, "pen_position": np.asarray(p.pen_position).tolist(),
             "pen_orientation": matrix_quat(p.pen_orientation.as_matrix()).tolist()}
        R_F = p.fingertip_orientation.as_matrix() if p.fingertip_orientation is not None else np.eye(3)
        d["fingertip_position"], q = app_world_pose(p.fingertip_position, R_F, convention)
        if with_fingertip_orientation:
            d["fingertip_orientation"] = q
        out.append(d)
    return {"presses": out}


# Stylus orientations R_D_P for hand-written sessions: (axis, degrees) applied in turn about the
# stylus's own axes, chosen by hand to spread over what a hand holding the pen does.
PEN_TURNS = [
    [("x", -30)], [("x", -20), ("y", 25)], [("x", -45), ("z", 30)], [("y", -35), ("x", -10)],
    [("x", -15), ("y", 40), ("z", -20)], [("z", 45), ("x", -35)], [("x", -60)], [("y", 20), ("z", -40)],
    [("x", -25), ("y", -30), ("z", 15)],
]
PEN_POSITIONS_M = [
    [0.00, 0.02, 0.03], [0.05, 0.04, 0.00], [-0.06, 0.01, 0.05], [0.03, -0.03, 0.06], [-0.04, 0.06, -0.02],
    [0.08, 0.00, 0.02], [-0.02, 0.08, 0.04], [0.06, 0.05, -0.04], [-0.07, -0.02, 0.01],
]
_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


def axis_angle_matrix(axis: str, deg: float) -> np.ndarray:
    """Rodrigues' formula for a right-handed rotation about a coordinate axis."""
    k = _AXES[axis]
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx


def pen_rotation(turns) -> np.ndarray:
    r = np.eye(3)
    for axis, deg in turns:
        r = r @ axis_angle_matrix(axis, deg)
    return r


def hand_written_openxr_session(base_openxr: dict, offset_P, n: int = 9) -> dict:
    """Perfect presses of a Touch at the OpenXR ``base_openxr`` pose, built from the physical
    chain alone: fingertip = T_W_D · T_D_P · offset_P, the index-tip joint with the stylus's axes
    (pen grip), the head 0.45 m behind and 0.35 m above the device. All OpenXR, metres."""
    t, R = np.asarray(base_openxr["position_m"], dtype=float), quat_matrix(base_openxr["quat_xyzw"])
    presses = []
    for turns, p_D in zip(PEN_TURNS[:n], PEN_POSITIONS_M[:n]):
        R_D_P = pen_rotation(turns)
        R_W_P = R @ R_D_P
        p_W_P = t + R @ np.asarray(p_D)
        presses.append({
            "hmd_position": (t + np.array([0.0, 0.35, 0.45])).tolist(),
            "fingertip_position": (p_W_P + R_W_P @ np.asarray(offset_P, dtype=float)).tolist(),
            "fingertip_orientation": matrix_quat(R_W_P).tolist(),
            "pen_position": list(p_D),
            "pen_orientation": matrix_quat(R_D_P).tolist(),
        })
    return {"presses": presses}


def mirrored_to_unity(session: dict) -> dict:
    """The same presses as a Unity app reports them: positions (x, y, −z), quaternions (−x, −y, z, w)."""
    out = []
    for p in session["presses"]:
        q = p["fingertip_orientation"]
        out.append({**p, "hmd_position": [p["hmd_position"][0], p["hmd_position"][1], -p["hmd_position"][2]],
                    "fingertip_position": [p["fingertip_position"][0], p["fingertip_position"][1], -p["fingertip_position"][2]],
                    "fingertip_orientation": [-q[0], -q[1], q[2], q[3]]})
    return {"presses": out}
