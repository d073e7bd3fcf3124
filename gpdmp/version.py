"""``--version`` for every command line of the distribution (gpdmp-worker, gpdmp-service,
gpdmp-tour and each of their subcommands): the installed distribution's version, looked up only
when asked, so that the commands' start stays as light as it is (importlib.metadata costs
~0.2 s cold)."""

from __future__ import annotations

import argparse
import sys


def version() -> str:
    """The installed distribution's version (pyproject.toml's [project] version)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("gpdmp")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


class _Version(argparse.Action):
    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="print the gpdmp version and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {version()}", file=sys.stdout)
        parser.exit()


def add_version(parser: argparse.ArgumentParser) -> None:
    """Add ``--version`` to ``parser`` (a subcommand whose ``--version`` means something else,
    ``gpdmp-worker validate --version N``, keeps its own)."""
    if "--version" not in parser._option_string_actions:
        parser.add_argument("--version", action=_Version)
