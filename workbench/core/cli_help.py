"""Help texts whose defaults come from the settings dataclasses, so the two can never disagree.

Light on purpose (argparse and dataclasses only): every ``lwb --help`` imports it.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from dataclasses import MISSING, fields
from typing import Any


def defaults_help(defaults: Callable[[], Mapping[str, Any]]) -> type[argparse.HelpFormatter]:
    """A help formatter that writes ``{default}`` in a flag's help as ``defaults()[flag's dest]``.

    The defaults live once, in a settings dataclass (:func:`field_defaults`); the flags themselves
    default to None so that a flag left out keeps a config file's value. ``defaults`` is called only
    when the help is printed: importing the settings (numpy, PyYAML) at registration would slow
    every ``lwb --help``.
    """

    class SettingsDefaultsFormatter(argparse.HelpFormatter):
        def _get_help_string(self, action: argparse.Action) -> str | None:
            # the hook argparse.ArgumentDefaultsHelpFormatter overrides too
            text = super()._get_help_string(action)
            if text and "{default}" in text:
                text = text.replace("{default}", str(defaults()[action.dest]))
            return text

    return SettingsDefaultsFormatter


def field_defaults(cls: type) -> dict[str, Any]:
    """``{field name: default}`` of a dataclass (fields without a plain default left out)."""
    return {f.name: f.default for f in fields(cls) if f.default is not MISSING}
