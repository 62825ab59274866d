"""Where the tests find the checkout and their own data, whichever room of ``tests/`` they sit in."""
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]   # tests/: sessions/, legacy_sessions/, fixtures/
REPO = TESTS.parent                           # the checkout: docs/, clients/, drivers/bridge/, systemd/
