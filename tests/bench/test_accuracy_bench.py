"""``hapticalign bench accuracy --quick``: the scoreboard's code path end to end (the bounds'
orderings, the tables' presence, and the paper network's errors against the truth as its shipped
card states them)."""
import json

import numpy as np

from hapticalign.bench import accuracy, accuracy_report


def test_quick_scoreboard_covers_every_protocol_and_both_kinds_of_bound(tmp_path):
    methods = {k: v for k, v in accuracy.default_methods().items() if k in ("deterministic", "geometric", accuracy.PAPER_NET)}
    res = accuracy.run_benchmark(seed=2, quick=True, method_args=methods, progress=lambda *_: None)
    assert set(res["main"]) == {"paper", "desk"}
    for proto, fb in res["fisher"].items():
        # the shared bias can only add to what white noise allows; knowing the offset can only help
        assert fb["known"]["distance_rmse_mm"] < fb["known_full"]["distance_rmse_mm"], proto
        assert fb["unknown"]["distance_rmse_mm"] < fb["unknown_full"]["distance_rmse_mm"], proto
        assert fb["known_full"]["distance_rmse_mm"] <= fb["unknown_full"]["distance_rmse_mm"], proto
    # the paper's own protocol: held-out samples of the shipped paper network's training set
    assert "split_error" not in res, res.get("split_error")
    label, truth = res["split"]["label"], res["split"]["truth"]
    assert len(label.sessions) == accuracy.SIZES["quick"]["split"] and label.results is truth.results
    assert res["split_meta"]["check"].startswith("not checked")  # --quick draws other samples
    card = accuracy.card_figures(res, accuracy.PAPER_NET)
    assert card["paper_split_vs_label"]["samples"] == accuracy.SIZES["quick"]["split"]
    assert np.isfinite(card["desk"]["distance_rmse_over_bound_known_full"])
    # the figures a card carries are the network's error against the truth: the quick run's agree
    # with the shipped paper card's full run (models/shipped/paper.json) within the small sample's spread
    shipped = json.loads((accuracy.SHIPPED / "paper.json").read_text())["scoreboard"]
    assert card["noise_profile"] == accuracy.PROFILES[0]
    if shipped.get("noise_profile") == card["noise_profile"]:
        for proto in ("paper", "desk"):
            ratio = card[proto]["distance_rmse_mm"] / shipped[proto]["distance_rmse_mm"]
            assert 0.6 < ratio < 1.5, (proto, card[proto]["distance_rmse_mm"], shipped[proto]["distance_rmse_mm"])
        ratio = card["paper_split_vs_label"]["distance_rmse_mm"] / shipped["paper_split_vs_label"]["distance_rmse_mm"]
        assert 0.6 < ratio < 1.5, ratio
    else:
        # the card's figures were measured on the simulator before issue 19 (no noise profile
        # recorded): they cannot agree with today's; the scoreboard must say so beside its rows
        assert any("before issue 19" in line for line in accuracy_report.network_provenance(res))
    text = accuracy_report.write_markdown(res, tmp_path).read_text()
    for heading in ("Protocol `paper split`", "protocol `paper` — fresh sessions", "protocol `desk` — held-out placements",
                    "full noise model", "Table 8", "### Profile `field`", "### Profile `legacy`", "× oracle",
                    "σ z-RMS pos", "gross cost (1–3 errors)", "img/scoreboard_field.png", "img/scoreboard_legacy.png"):
        assert heading in text, heading
    assert (tmp_path / "img" / "scoreboard_legacy.png").stat().st_size > 0
    # every profile on every protocol, each with its oracle and the clean reference of the gross conditions
    assert set(res["profiles"]) == set(accuracy.PROFILES)
    for pr in res["profiles"].values():
        for proto in ("paper", "desk"):
            assert accuracy.ORACLE in pr["main"][proto].results and (0, 0) in pr["noise"][proto]
            assert all(len(s.presses) == accuracy.NOISE_PRESSES for s in pr["noise"][proto][(2, 3)].sessions)
    json.dumps(card)  # the card's figures are plain JSON
