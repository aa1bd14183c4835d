"""The documentation: the README is a front door, the site builds strictly, the API documents
every parameter (in the manner of python-control's docstring tests)."""

from __future__ import annotations

import importlib
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: "At most about 12 kB" (issue 29): the README is what it is, the two commands, a picture,
#: ten lines of API and where to go next.
README_BYTES = 12_500


def test_the_readme_is_a_front_door_whose_links_all_lead_somewhere():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= README_BYTES
    links = re.findall(r"\]\(([^)#]+)\)", text)
    assert len(links) >= 10
    for link in links:
        assert (ROOT / link).is_file(), link
    # the quick start's two commands, which .ci/run runs the second of
    assert "\npip install . && varigain paper\n" in text
    assert re.search(r'^pip install "\.\[test\]" && .*pytest', text, flags=re.M)


def test_every_docs_page_is_in_the_sites_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.glob("*.md")}
    assert pages and all(f": {p}" in nav for p in pages), pages


def test_the_site_builds_strictly(tmp_path):
    """mkdocs --strict fails on any warning: a broken link or anchor, a reference
    mkdocstrings cannot resolve, a docstring parameter that is not in the signature."""
    site = tmp_path / "site"
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    cli = (site / "cli" / "index.html").read_text()
    from varigain.app.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name in sub.choices:
        assert f"usage: varigain {name}" in cli, name  # every command's help, from the parser
    api = (site / "api" / "index.html").read_text()
    assert "ControllerStep" in api and "simulate_external" in api


def _api_objects() -> list[tuple[str, object]]:
    names = re.findall(r"^::: (\S+)", (DOCS / "api.md").read_text(), flags=re.M)
    out = []
    for dotted in names:
        parts = dotted.split(".")
        for i in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            for p in parts[i:]:
                obj = getattr(obj, p)
            out.append((dotted, obj))
            break
    return out


def _documented(doc: str) -> set[str]:
    """The names an ``Args:`` section of a Google-style docstring documents."""
    found: set[str] = set()
    for section in re.findall(r"^\s*Args:\n((?:\s{4,}.*\n?|\n)+)", doc, flags=re.M):
        found |= set(re.findall(r"^\s{4,8}(\*{0,2}\w+)(?: \([^)]*\))?:", section, flags=re.M))
    return found


FUNCTIONS = [
    (f"{dotted}.{name}" if inspect.isclass(obj) else dotted, fn)
    for dotted, obj in _api_objects()
    if not inspect.ismodule(obj)
    for name, fn in ([(obj.__name__, obj)] if inspect.isfunction(obj) else [
        (n, m) for n, m in vars(obj).items() if inspect.isfunction(m) and not n.startswith("_")])
]  # fmt: skip


def test_the_api_page_lists_functions_to_check():
    assert len(FUNCTIONS) >= 12


@pytest.mark.parametrize(("name", "fn"), FUNCTIONS, ids=[n for n, _ in FUNCTIONS])
def test_every_public_function_of_the_api_documents_its_parameters(name, fn):
    params = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
    if not params:
        return
    doc = inspect.getdoc(fn) or ""
    missing = [p for p in params if p not in _documented(doc)]
    assert not missing, f"{name}: no Args entry for {missing}"


def test_the_docstring_check_finds_an_undocumented_parameter():
    def documented(a: int, b: int) -> int:
        """Add.

        Args:
            a: the first.
        """
        return a + b

    assert _documented(inspect.getdoc(documented) or "") == {"a"}


def test_the_readmes_ten_lines_run_and_print_each_law(capsys):
    """The README's Python block, run as it stands (the paper's three laws, 20 s each)."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```python\n(.*?)```", text, flags=re.S).group(1)
    assert len(block.strip().splitlines()) <= 10
    exec(compile(block, "README.md", "exec"), {})  # noqa: S102 -- the project's own README
    printed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in printed] == ["constant", "variable", "drives"]
    assert all(line.endswith("saturated: False") for line in printed[1:])
