"""The suite's shared fixtures. This file's folder goes on ``sys.path`` (pytest's rootdir-relative
import), so every test, in whatever room of ``tests/``, imports its helpers as ``support.<name>``."""
import pytest

from support.bridge import build_stub_bridge


@pytest.fixture(scope="session")
def bridge(tmp_path_factory):
    """The OpenHaptics bridge built against the stub (``drivers/bridge/hdstub``), once per test
    process, for every test that runs it (the bridge's own, the keyed link's, the sandbox's)."""
    return build_stub_bridge(tmp_path_factory.mktemp("bridge-build"))
