"""MkDocs hook: the command-line reference (cli.md) written from varigain's own parser.

The page holds a marker; at build time it becomes the help of ``varigain`` and of every
sub-command, as ``varigain COMMAND --help`` prints it, so the reference cannot drift from the
parser.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

MARK = "<!-- varigain cli -->"


def _commands(parser: argparse.ArgumentParser, prefix: str) -> list[tuple[str, Any]]:
    out = [(prefix, parser)]
    for action in parser._actions:  # noqa: SLF001 -- argparse keeps its sub-parsers here
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            for name, sub in action.choices.items():
                out += _commands(sub, f"{prefix} {name}")
    return out


def on_page_markdown(markdown: str, **_: Any) -> str:
    """Replace the marker with each command's help, in a fenced block."""
    if MARK not in markdown:
        return markdown
    os.environ["COLUMNS"] = "96"  # argparse wraps to the terminal's width: a fixed one
    from varigain.app.cli import build_parser

    parts = []
    for name, parser in _commands(build_parser(), "varigain"):
        parts += [f"## `{name}`", "", "```text", parser.format_help().rstrip(), "```", ""]
    return markdown.replace(MARK, "\n".join(parts))
