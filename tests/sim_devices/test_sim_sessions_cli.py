"""`hapticalign sim sessions`: estimate input lines plus their truth."""
import json

import numpy as np

from hapticalign.cli import main
from support.frames import internal_from_app, world_point_to_internal
from hapticalign.core import press_from_json
from hapticalign.sim_devices.physical import simulate_press_session


def test_sessions_and_truth_line_for_line_in_the_chosen_world(tmp_path):
    out, truth = tmp_path / "s.jsonl", tmp_path / "t.jsonl"
    rc = main(["sim", "sessions", "--count", "4", "--seed", "3", "--gross", "1", "--world", "unity",
               "--out", str(out), "--truth", str(truth)])
    assert rc == 0
    sessions = [json.loads(x) for x in out.read_text().splitlines()]
    truths = [json.loads(x) for x in truth.read_text().splitlines()]
    assert len(sessions) == len(truths) == 4
    for i, (s, t) in enumerate(zip(sessions, truths)):
        ref = simulate_press_session(np.random.default_rng([3, i]), gross_errors=1)
        assert len(s["presses"]) == len(ref.presses)
        for k, p in enumerate(s["presses"]):
            press_from_json(p, k)
            assert np.allclose(world_point_to_internal(p["fingertip_position"], "unity"), ref.presses[k].fingertip_position)
        pos, rot = internal_from_app(t["position"], t["orientation"], "unity")     # the contract written in the tests
        assert np.allclose(pos, ref.truth.translation) and np.allclose(rot, ref.truth.rotation.as_matrix())
        assert t["gross_indices"] == ref.gross_indices and len(t["gross_indices"]) >= 1  # + the profile's rare ones


def test_bad_count_is_a_usage_error(capsys):
    assert main(["sim", "sessions", "--count", "-1"]) == 2
    assert "--count" in capsys.readouterr().err
