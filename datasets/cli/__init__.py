"""Subcommands of the dataset stage. Each command's parser lives beside its implementation."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from . import augment, convert, stats, synth, validate

    for module in (convert, validate, stats, synth, augment):
        module.register(sub)
