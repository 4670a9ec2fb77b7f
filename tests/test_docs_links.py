"""Every relative link of the README and docs/ (run pages included) points at a file that exists."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"\]\(([^)#\s]+)(#[^)]*)?\)")


def relative_links(page: Path) -> list[str]:
    links = [match.group(1) for match in LINK.finditer(page.read_text())]
    return [link for link in links if not link.startswith(("http", "mailto:"))]


@pytest.mark.parametrize("page", PAGES, ids=[str(page.relative_to(ROOT)) for page in PAGES])
def test_relative_links_resolve(page):
    missing = [link for link in relative_links(page) if not (page.parent / link).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"


def test_the_link_pattern_finds_links():
    assert relative_links(ROOT / "docs" / "results.md")  # a broken pattern would make every case pass
