"""Subcommands of this stage for the ``lwb`` command (registered by :mod:`workbench.cli`)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add this stage's subcommands to ``sub``. Heavy imports belong inside the handlers."""
