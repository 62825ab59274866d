"""Placeholder scripted user for the driver tests only, with the interface of
hapticalign.sim_devices.physical.Scenario: stylus_pose(t_s) -> Pose T_D_P, buttons(t_s) -> int,
joints(t_s), duration_s, press_times_s. The stylus circles 50 mm around a point in front of the
inkwell and button 1 is held for 0.2 s at each press time."""
import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose


class PlaceholderScenario:
    def __init__(self, duration_s=3.0, press_times_s=(0.5, 1.5, 2.5), hold_s=0.2, still=False):
        self.duration_s = duration_s
        self.press_times_s = list(press_times_s)
        self.hold_s = hold_s
        self.still = still

    def stylus_pose(self, t):
        a = 0.0 if self.still else 2 * np.pi * t / 2.0
        pos = np.array([0.05 * np.cos(a), 0.05 + 0.02 * np.sin(a), 0.03])
        rot = Rotation.from_euler("xyz", [0.3 * np.sin(a), 0.2, 0.1 * a])
        return Pose(rot, pos)

    def buttons(self, t):
        return int(any(p <= t < p + self.hold_s for p in self.press_times_s))

    def joints(self, t):
        return np.array([0.1, 0.5, 0.2, 4.5, 0.3, 0.0]) + 0.01 * t
