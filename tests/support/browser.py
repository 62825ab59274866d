"""Test support: Debian's headless Chromium driven over its DevTools protocol with ``websockets``
(not a test module). ``Chromium.find()`` is None where no chromium is installed."""
from __future__ import annotations

import json
import shutil
import subprocess
import time

from support.wait import until
import urllib.request


class Chromium:
    """One headless Chromium showing ``url``; ``evaluate(js)`` runs JavaScript in the page and returns its value."""

    @staticmethod
    def find() -> str | None:
        return shutil.which("chromium") or shutil.which("chromium-browser")

    def __init__(self, binary: str, url: str, profile_dir, timeout: float = 30.0):
        from websockets.sync.client import connect

        self.log = open(profile_dir / "chromium.log", "w+")
        # --no-sandbox: tests run as root, where Chromium's sandbox refuses to start
        self.proc = subprocess.Popen(
            [binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--remote-debugging-port=0",
             f"--user-data-dir={profile_dir}", url], stdout=self.log, stderr=subprocess.STDOUT)
        port_file = profile_dir / "DevToolsActivePort"
        end = time.monotonic() + timeout
        while not (port_file.is_file() and port_file.read_text().count("\n") >= 1):
            if self.proc.poll() is not None or time.monotonic() > end:
                self.stop()
                raise AssertionError("chromium did not open its DevTools port:\n" + self.log_text()[-2000:])
            time.sleep(0.1)
        port = int(port_file.read_text().split("\n")[0])
        page = None
        while page is None and time.monotonic() < end:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                page = next((t for t in json.load(r) if t["type"] == "page"), None)
            time.sleep(0.1)
        self.ws = connect(page["webSocketDebuggerUrl"], max_size=None).__enter__()
        self._id = 0

    def log_text(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def evaluate(self, expression: str, timeout: float = 10.0):
        """``Runtime.evaluate`` (promises awaited); AssertionError carrying the page's exception."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": "Runtime.evaluate",
                                 "params": {"expression": expression, "returnByValue": True, "awaitPromise": True}}))
        end = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.monotonic())))
            if msg.get("id") == self._id:
                break
        result = msg["result"]
        if "exceptionDetails" in result:
            raise AssertionError(f"page threw: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait(self, expression: str, timeout: float):
        """Until ``expression`` is truthy in the page; its value, or None on timeout."""
        return until(lambda: self.evaluate(expression), timeout, every=0.1)

    def stop(self) -> None:
        from hapticalign.processes import stop_process

        try:
            if getattr(self, "ws", None) is not None:
                self.ws.close()
        finally:
            stop_process(self.proc, 5.0)
