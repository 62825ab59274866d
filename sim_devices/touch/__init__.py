"""The simulated Touch: protocol frames on a real pty (``SimTouch``) or behind hidapi's interface
(``SimHidBus`` + ``SimHidTouch``), driven by a scenario with ``stylus_pose(t_s) -> Pose T_D_P``,
``buttons(t_s) -> int``, ``joints(t_s)`` and ``duration_s`` (hapticalign.sim_devices.physical)."""
from hapticalign.sim_devices.touch.faults import FaultSpec, parse_faults
from hapticalign.sim_devices.touch.hid_sim import SimHidBus, SimHidHandle, SimHidTouch
from hapticalign.sim_devices.touch.pty_touch import SimTouch, clock_offset
from hapticalign.sim_devices.touch.source import FrameSource

__all__ = ["FaultSpec", "parse_faults", "SimHidBus", "SimHidHandle", "SimHidTouch", "SimTouch", "clock_offset",
           "FrameSource"]
