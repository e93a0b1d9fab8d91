"""Placeholder: being written (see the issue). add_arguments/command are the CLI contract."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare this subcommand's arguments on its subparser."""


def command(args: argparse.Namespace) -> int:
    """Run the subcommand; return the exit code (0 ok, 1 failed, 2 bad input)."""
    raise NotImplementedError
