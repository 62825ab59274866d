"""One scene for the calibration-lifecycle tests: the simulated Touch on a real pty playing a
Scenario on its Timeline, the simulated headset on real zenoh, ``hapticalign daemon`` as a process,
and a listener on the station's topics. The test releases the timeline and does the faults:
``sigkill_and_restart`` (a new daemon process on the same records), ``unplug`` / ``plug``."""
from __future__ import annotations

import signal
import uuid

from support.daemon_scene import XrFeeder
from support.daemon_process import DaemonProcess
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch
from hapticalign.zenoh_config import loopback_endpoint
from support.daemon_scene import TOUCH_HZ, wait_ready
from support.station_client import StationClient


class LifecycleRig:
    def __init__(self, tmp_path, scenario, *, letter: str, world_id: str | None, toml: str = ""):
        self.tmp_path, self.sc, self.toml, self.world_id = tmp_path, scenario, toml, world_id
        self.ep, self.link = loopback_endpoint(), tmp_path / "touch"
        self.timeline = Timeline(scenario.duration_s)
        self.station = letter + uuid.uuid4().hex[:8]
        self.prefix = f"hapticalign/{self.station}"
        self.stored = tmp_path / "records" / "calibration.json"
        self.view = TimelineScenario(scenario, self.timeline, 0)
        self.touch = SimTouch(self.view, rate_hz=TOUCH_HZ, clock="monotonic", loop=False, link=str(self.link))
        self.daemon: DaemonProcess | None = None
        self.client = StationClient(self.ep, self.prefix)
        self.feeder = None

    def _daemon(self) -> DaemonProcess:
        return DaemonProcess(self.tmp_path, device=str(self.link), endpoint=self.ep, station=self.station, toml=self.toml)

    def start(self) -> "LifecycleRig":
        """The daemon started (on what the test left in its records), Touch and headset running (the
        scene frozen until the test releases the timeline); returns once the daemon is ready."""
        self.daemon = self._daemon()
        self.touch.start()
        self.view.origin_ns = self.touch.started_ns
        self.feeder = XrFeeder(self.sc, self.prefix, self.ep, timeline=self.timeline, world_id=self.world_id,
                               run_on=True).start()
        wait_ready(self.client, self.daemon)
        return self

    def sigkill_and_restart(self) -> None:
        self.daemon.proc.send_signal(signal.SIGKILL)
        self.daemon.proc.wait(5)
        self.daemon = self._daemon()

    def unplug(self) -> None:
        self.touch.stop()

    def plug(self, source=None) -> None:
        """The Touch again on the same pty: ``source`` (e.g. a resting stylus), else the same scene
        going on along its timeline (the same world)."""
        if source is None:
            self.view = source = TimelineScenario(self.sc, self.timeline, 0)
        self.touch = SimTouch(source, rate_hz=TOUCH_HZ, clock="monotonic", loop=source is not self.view,
                              link=str(self.link))
        self.touch.start()
        if source is self.view:
            self.view.origin_ns = self.touch.started_ns

    def close(self) -> None:
        if self.feeder is not None:
            self.feeder.stop()
        self.touch.stop()
        self.client.close()
        if self.daemon is not None and self.daemon.proc.poll() is None:
            assert self.daemon.terminate() == 0, self.daemon.log_text()[-3000:]
