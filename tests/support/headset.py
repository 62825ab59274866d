"""A zenoh subscriber that collects what the simulated headset publishes, for the headset's tests."""
import json
import threading
import time

PREFIX = "hapticalign/test-xr"


class Collector:
    def __init__(self, session, key):
        self.samples = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        with self._lock:
            self.samples.append((str(sample.key_expr), str(sample.encoding), time.monotonic_ns(), sample.payload.to_bytes()))

    def on(self, suffix):
        with self._lock:
            return [(t, json.loads(p), enc) for k, enc, t, p in self.samples if k.endswith(suffix)]


def wait_connected(col, pub_session, timeout=3.0):
    """Publish probes until the subscriber side sees one (zenoh routes declarations asynchronously)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pub_session.put(f"{PREFIX}/probe", b"{}")
        time.sleep(0.05)
        if col.on("/probe"):
            return
    raise AssertionError("zenoh sessions on loopback did not connect")
