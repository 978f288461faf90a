"""Subcommands of the dataset stage. Each command's parser lives beside its implementation."""

from __future__ import annotations

import argparse

from . import augment, convert, stats, synth, validate


def register(sub: argparse._SubParsersAction) -> None:
    for module in (convert, validate, stats, synth, augment):
        module.register(sub)
