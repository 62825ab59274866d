"""``hapticalign config defaults``: print the default configuration file, every setting documented."""
from __future__ import annotations

import argparse
import sys

from hapticalign.daemon.config_cli import defaults_text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser  # no options


def run(args) -> int:
    sys.stdout.write(defaults_text())
    return 0
