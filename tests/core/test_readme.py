"""The README stays a five-minute read, and every page it (and each docs/ page) links to exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _local_links(path: Path) -> list[str]:
    return [t for t in LINK.findall(path.read_text()) if not re.match(r"[a-z]+:", t)]


def test_readme_is_at_most_250_lines():
    n = len(README.read_text().splitlines())
    assert n <= 250, f"README.md has {n} lines; move detail to a docs/ page"


def test_every_docs_link_of_the_readme_exists():
    links = _local_links(README)
    docs = [t for t in links if t.startswith("docs/")]
    assert len(docs) >= 8  # the results, learning, physics, perception, ... pages
    missing = [t for t in links if not (ROOT / t).exists()]
    assert not missing, missing


def test_every_local_link_of_the_docs_pages_exists():
    missing = [f"{page.name}: {t}" for page in (ROOT / "docs").glob("*.md") for t in _local_links(page)
               if not (page.parent / t).exists()]
    assert not missing, missing


def test_the_readme_test_command_installs_what_ci_installs():
    ci = (ROOT / ".ci" / "run").read_text()
    extras = re.search(r"-e '\.\[([a-z,]+)\]'", ci).group(1)
    assert f"pip install -e '.[{extras}]'" in README.read_text()
