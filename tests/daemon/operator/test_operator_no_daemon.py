"""The operator's commands facing no daemon: one line on stderr naming the tool and the endpoint, exit 1."""
import socket
import subprocess
import sys

import pytest


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("argv, tool", [(["status"], "hapticalign status"), (["cmd", "start"], "hapticalign cmd")])
def test_no_daemon_exits_1_naming_the_endpoint(argv, tool):
    endpoint = f"tcp/127.0.0.1:{_closed_port()}"
    r = subprocess.run([sys.executable, "-m", "hapticalign", *argv, "--connect", endpoint, "--timeout", "0.5"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 1, r
    assert r.stderr.startswith(f"{tool}: station default: cannot reach the daemon"), r.stderr
    assert endpoint in r.stderr and "Traceback" not in r.stderr
