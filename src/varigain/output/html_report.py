"""A report as one self-contained HTML page: report.md's text, its figures inline, the replay.

The page needs no network and no other file: the figures are embedded as data URIs, and
the 3-D replay (:mod:`varigain.output.replay`), where there is one, sits in an ``iframe`` whose
``srcdoc`` is the replay's own page (as MeshCat embeds itself in a notebook). The claims and
their verdicts come first, then the report in its own order.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

#: The heading of the report's claims section (:mod:`varigain.app.report`).
CLAIMS = "## The paper's claims, with verdicts"

_STYLE = """
body { font: 15px/1.5 system-ui, sans-serif; max-width: 72em; margin: 1em auto;
       padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: left; }
th { background: #f3f3f3; }
img { max-width: 100%; }
code { background: #f5f5f5; padding: 0 2px; }
iframe.replay { width: 100%; height: 36em; border: 1px solid #ccc; }
section.claims { border-left: 4px solid #1f77b4; padding-left: 1em; }
"""


def _markdown(text: str) -> str:
    import markdown

    return str(markdown.markdown(text, extensions=["tables", "fenced_code", "sane_lists"]))


def _claims_first(text: str) -> tuple[str, str]:
    """(the claims section, the rest of the report) of report.md's text."""
    start = text.find(CLAIMS)
    if start < 0:
        return "", text
    end = text.find("\n## ", start + len(CLAIMS))
    end = len(text) if end < 0 else end
    return text[start:end], text[:start] + text[end:]


def _inline_images(body: str, folder: Path) -> str:
    """Each ``<img src="NAME">`` of a file in ``folder`` as a data URI; others left as they are."""

    def embed(m: re.Match[str]) -> str:
        name = html.unescape(m.group(2))
        path = folder / name
        kinds = {".png": "image/png", ".gif": "image/gif", ".svg": "image/svg+xml"}
        kind = kinds.get(path.suffix.lower())
        if kind is None or "/" in name or not path.is_file():
            return m.group(0)
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        return f"{m.group(1)}data:{kind};base64,{data}{m.group(3)}"

    return re.sub(r'(<img[^>]*\ssrc=")([^"]+)(")', embed, body)


def page(text: str, folder: Path, title: str, replay: str | None = None) -> str:
    """report.md's ``text`` as one page; figures are read from ``folder``.

    ``replay``: the 3-D replay's page, embedded after the claims; None: none (say so when
    the extra is missing, :func:`varigain.output.replay.available`).
    """
    claims, rest = _claims_first(text)
    parts = ['<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
             f'<title>{html.escape(title)}</title><link rel="icon" href="data:,">'
             f"<style>{_STYLE}</style></head><body>"]  # fmt: skip
    head, _, body = rest.partition("\n")
    parts.append(_markdown(head))  # the report's title
    if claims:
        parts.append(f'<section class="claims">{_markdown(claims)}</section>')
    if replay is not None:
        parts.append("<h2>3-D replay</h2><p>Drag to turn the scene; Open Controls (top "
                     "right) has play, pause, the time slider and the speed.</p>"
                     f'<iframe class="replay" title="3-D replay" '
                     f'srcdoc="{html.escape(replay, quote=True)}"></iframe>')  # fmt: skip
    parts.append(_inline_images(_markdown(body), folder))
    parts.append("</body></html>\n")
    return "\n".join(parts)
