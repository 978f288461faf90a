"""Subcommands of the dataset stage. Each command's parser lives beside its implementation."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from . import cli_augment, cli_convert, cli_stats, cli_synth, cli_validate

    for module in (cli_convert, cli_validate, cli_stats, cli_synth, cli_augment):
        module.register(sub)
