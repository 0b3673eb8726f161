"""The documentation's generated blocks are current, and the README's two commands are the
Makefile's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from twip_fmu.docs import GENERATED_PAGES, generated_blocks, render_page

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def blocks() -> dict[str, str]:
    return generated_blocks()


@pytest.mark.parametrize("page", sorted(GENERATED_PAGES))
def test_generated_blocks_are_current(page: str, blocks: dict[str, str]) -> None:
    text = (ROOT / page).read_text(encoding="utf-8")
    mine = {name: blocks[name] for name in GENERATED_PAGES[page]}
    assert render_page(text, mine) == text, (
        f"{page} is stale: run .venv/bin/python -m twip_fmu.docs"
    )


def test_readme_opens_with_the_two_make_commands() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```sh\n(.*?)```", text, re.S)
    assert block is not None and text.index(block.group(0)) < text.index("## ")
    commands = [line.split("#")[0].strip() for line in block.group(1).splitlines()]
    assert commands == ["make run", "make test"]
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^run:", makefile, re.M) and re.search(r"^test:", makefile, re.M)
    assert "make test" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")


def test_readme_is_a_front_page() -> None:
    """At most about 8 KB, and every page it links to exists."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.encode("utf-8")) <= 8192
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if not target.startswith(("http://", "https://")):
            assert (ROOT / target).exists(), f"README links to a missing {target}"


def test_docs_links_resolve() -> None:
    for page in sorted((ROOT / "docs").glob("*.md")):
        text = page.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
            if not target.startswith(("http://", "https://")):
                assert (page.parent / target).exists(), f"{page.name} links to missing {target}"
