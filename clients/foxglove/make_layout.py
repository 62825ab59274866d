"""Writes ``hapticalign-layout.json`` beside this file with foxglove-sdk's own layout builder
(``foxglove.layouts``), so the shipped layout is one Foxglove reads: run it after changing a panel.

    .venv/bin/python clients/foxglove/make_layout.py

Left, the 3D panel in the world frame: {W} and {D} (``/tf``, ``/pose/base``), the stylus and the
fingertip (``/pose/stylus``, ``/pose/fingertip``), the HMD, and each press as a marker with its
residual line (``/markers/presses``). Right, plots: each press's residual (``/base_pose``
``residuals_m``, m) and the per-axis 1σ of the position (``position_std_m``, m) over the session.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

OUT = Path(__file__).with_name("hapticalign-layout.json")
MAX_PRESSES = 9          # session.finish_count's default


def build() -> dict:
    import foxglove.layouts as fl

    pose = fl.BaseRendererPoseTopicSettings
    three_d = fl.ThreeDeePanel(title="station: {W}, {D}, stylus, fingertip, presses", config=fl.ThreeDeeConfig(
        follow_tf="world", follow_mode="follow-none",
        topics={
            "/markers/presses": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/pose/base": pose(visible=True, type="axis", axis_scale=0.1),
            "/pose/stylus": pose(visible=True, type="axis", axis_scale=0.04),
            "/pose/fingertip": pose(visible=True, type="axis", axis_scale=0.03),
            "/pose/hmd": pose(visible=True, type="axis", axis_scale=0.08),
        }))
    residuals = fl.PlotPanel(title="residual per press (m)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"/base_pose.residuals_m[{i}]", label=f"press {i + 1}", enabled=True,
                             timestamp_method="receiveTime") for i in range(MAX_PRESSES)],
        show_legend=True, x_axis_val="timestamp", y_axis_label="m"))
    sigma = fl.PlotPanel(title="position 1σ per axis (m)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"/base_pose.position_std_m[{i}]", label=f"σ {axis}", enabled=True,
                             timestamp_method="receiveTime") for i, axis in enumerate("xyz")],
        show_legend=True, x_axis_val="timestamp", y_axis_label="m"))
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=residuals), fl.SplitItem(content=sigma)])),
    ]))
    return json.loads(layout.to_json())


def main() -> int:
    OUT.write_text(json.dumps(build(), indent=2, sort_keys=True) + "\n")
    print(OUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
