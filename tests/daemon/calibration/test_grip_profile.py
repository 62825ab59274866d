"""Grip profiles (daemon/calibration/grip_profile.py) with figures worked by hand, and the per-line
``fingertip_offset_prior`` of ``hapticalign estimate``."""
import io
import json
import sys

import numpy as np
import pytest

from support.estimators import make_session
from hapticalign.cli import main
from hapticalign.daemon.calibration import grip_profile
from hapticalign.models.estimators.noise import FingertipNoiseModel
from support.frames import app_session

MM = 1e-3


def test_combine_by_hand():
    one = [{"offset_P": [0.0, 0.017, -0.036], "std_m": [3 * MM] * 3}]
    p = grip_profile.combine(one, tau=1.5 * MM)
    # σ = √(3² + 1.5²) = √11.25 = 3.354 mm; the next session's prior √(11.25 + 2.25) = 3.674 mm
    assert np.allclose(p["std_m"], 3.3541 * MM, atol=1e-7) and np.allclose(p["prior_std_m"], 3.6742 * MM, atol=1e-7)
    assert p["mean_m"] == [0.0, 0.017, -0.036]
    two = one + [{"offset_P": [0.002, 0.017, -0.036], "std_m": [3 * MM] * 3}]
    p = grip_profile.combine(two, tau=1.5 * MM)
    assert p["mean_m"][0] == pytest.approx(0.001) and p["std_m"][0] == pytest.approx(np.sqrt(11.25 / 2) * MM)
    assert p["n_sessions"] == 2 and grip_profile.combine([]) is None


def test_one_session_never_claims_a_millimetre():
    # a session that (wrongly) claims 0.1 mm: the profile still says at least τ, its prior √2·τ
    p = grip_profile.combine([{"offset_P": [0, 0, 0], "std_m": [0.1 * MM] * 3}])
    assert min(p["std_m"]) >= grip_profile.BETWEEN_SESSION_STD_M * 0.99
    assert min(p["prior_std_m"]) >= np.sqrt(2) * grip_profile.BETWEEN_SESSION_STD_M * 0.99


def test_session_evidence_takes_the_prior_out():
    # prior 0 ± 6 mm, posterior 10 ± 3 mm: own precision 1/9 − 1/36 = 1/12, own mean 12·(10/9) = 13.33 mm
    mean, std = grip_profile.session_evidence([10 * MM] * 3, [3 * MM] * 3, [0.0] * 3, [6 * MM] * 3)
    assert np.allclose(std, np.sqrt(12) * MM) and np.allclose(mean, 40 / 3 * MM)
    # the posterior is the prior: nothing learnt
    assert grip_profile.session_evidence([1 * MM] * 3, [6 * MM] * 3, [1 * MM] * 3, [6 * MM] * 3) is None


def test_stored_per_user_atomically(tmp_path):
    grip_profile.add_session(tmp_path, "ada", [0.0, 0.017, -0.036], [3 * MM] * 3, "s1")
    p = grip_profile.add_session(tmp_path, "ada", [0.002, 0.017, -0.036], [3 * MM] * 3, "s2")
    assert p["n_sessions"] == 2 and len(p["sessions"]) == 2 and [f.name for f in (tmp_path / "grip").iterdir()] == ["ada.json"]
    got = grip_profile.load(tmp_path, "ada")
    assert got["mean_m"][0] == pytest.approx(0.001) and [s["session_id"] for s in got["sessions"]] == ["s1", "s2"]
    assert grip_profile.load(tmp_path, "bob") is None
    with pytest.raises(ValueError, match="user id"):
        grip_profile.load(tmp_path, "../etc")
    (tmp_path / "grip" / "ada.json").write_text("{broken")
    assert grip_profile.load(tmp_path, "ada") is None


def _run(lines, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", io.StringIO("".join(json.dumps(x) + "\n" for x in lines)))
    rc = main(["estimate", "--world", "openxr"])
    return rc, [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_estimate_takes_a_fingertip_offset_prior_per_line(monkeypatch, capsys):
    rng = np.random.default_rng(11)
    offset = np.array([0.003, 0.021, -0.040])     # a user holding the stylus 4 mm off the nominal grip
    presses, truth, _ = make_session(rng, 9, offset_P=offset, noise=FingertipNoiseModel())
    plain = app_session(presses, "openxr")
    known = {**plain, "id": "k", "fingertip_offset_prior": {"mean_m": offset.tolist(), "std_m": [MM] * 3}}
    rc, out = _run([plain, known], monkeypatch, capsys)
    assert rc == 0 and out[1]["id"] == "k"
    # the posterior σ of the offset cannot be wider than the 1 mm prior, and is narrower than without it
    assert max(out[1]["fingertip_offset_std_m"]) <= MM
    assert min(out[0]["fingertip_offset_std_m"]) > max(out[1]["fingertip_offset_std_m"])
    assert np.allclose(out[1]["fingertip_offset_P"], offset, atol=2 * MM)


@pytest.mark.parametrize("prior, words", [
    ({"mean_m": [0, 0, 0]}, "expected {"),
    ({"mean_m": [0, 0], "std_m": [1e-3] * 3}, "fingertip_offset_prior.mean_m"),
    ({"mean_m": [0, 0, 0], "std_m": [1e-3, 0, 1e-3]}, "every σ must be > 0"),
    ({"mean_m": [0, 0, 3.0], "std_m": [1e-3] * 3}, "within 0.5 m"),
    ("1 mm", "expected {"),
])
def test_a_bad_prior_is_an_error_line_naming_it(monkeypatch, capsys, prior, words):
    rng = np.random.default_rng(12)
    presses, _, _ = make_session(rng, 9)
    rc, out = _run([{**app_session(presses, "openxr"), "fingertip_offset_prior": prior}], monkeypatch, capsys)
    assert rc == 1 and words in out[0]["error"] and "fingertip_offset_prior" in out[0]["error"]


def test_a_method_without_an_offset_says_so(monkeypatch, capsys):
    rng = np.random.default_rng(13)
    presses, _, _ = make_session(rng, 9)
    monkeypatch.setattr(sys, "stdin", io.StringIO(json.dumps(
        {**app_session(presses, "openxr"), "fingertip_offset_prior": {"mean_m": [0, 0.017, -0.036], "std_m": [1e-3] * 3}}) + "\n"))
    rc = main(["estimate", "--method", "deterministic"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and "takes no offset prior" in out["error"]
