"""``hapticalign config defaults``: print the default configuration file (or, --markdown, the settings table of docs/service.md)."""
from __future__ import annotations

import argparse
import sys

from hapticalign.daemon.operator.config_cli import defaults_text, settings_table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--markdown", action="store_true", help="the settings as the Markdown table of docs/service.md")


def run(args) -> int:
    sys.stdout.write(settings_table() if args.markdown else defaults_text())
    return 0
