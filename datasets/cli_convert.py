"""Parser registration for this dataset command (handlers import heavy modules lazily)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Placeholder until the command lands: registers nothing."""
