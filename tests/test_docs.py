"""The README and docs/: every relative link and anchor resolves, and neither they nor the code cite
what a reader of the repository cannot open."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _anchors(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    heads = re.findall(r"^#+ (.+)$", text, flags=re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_and_anchor_resolves(page):
    broken = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+://|mailto:", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.name}")
    assert broken == [], f"{page.name}: " + "; ".join(broken)


OUTSIDE = ("../shared", "/work/", "DESIGN.md", "reference/px4-sih")  # where this project was built
SOURCES = [
    p for d in ("offboard_lander", "sim_autopilot", "tests", "scripts") for p in (ROOT / d).rglob("*.py")
]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_no_page_cites_what_is_outside_the_repository(page):
    text = page.read_text()
    assert [o for o in OUTSIDE if o in text] == [], page.name


def test_no_code_comment_cites_what_is_outside_the_repository():
    here = Path(__file__).resolve()
    cited = [f"{p.relative_to(ROOT)}: {o}" for p in SOURCES if p != here for o in OUTSIDE
             if o in p.read_text()]  # fmt: skip
    assert cited == []


def test_the_readme_is_a_front_door_not_a_notebook():
    assert len((ROOT / "README.md").read_bytes()) <= 12_500  # about 12 KB: the detail is in docs/
