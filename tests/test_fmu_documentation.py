"""The FMUs' own ``documentation/index.html``: HTML rendered from Markdown (docs/importing.md is
the one source of the import recipes), self-contained, written for someone who has only the
FMU."""

from __future__ import annotations

import re
import zipfile
from html.parser import HTMLParser
from pathlib import Path

import pytest

from twip_fmu.build.documentation import (
    REPOSITORY_ONLY,
    controller_documentation_html,
    documentation_html,
    importing_markdown,
    native_documentation_html,
)
from twip_fmu.control.lqr import LqrDesign, design_lqr
from twip_fmu.io.shipped import fmu_manual
from twip_fmu.model.variables import VARIABLES

#: What would mean nothing to someone who received only the FMU: paths of the repository, its
#: virtual environment, its package and its scripts.
REPOSITORY_PATHS = re.compile(
    r"dist/|tests/|docs/|scenarios/|benchmarks/|\.venv|twip_fmu|build_fmu\.py|\.md\b|make "
)


class _Page(HTMLParser):
    """Tags, heading texts, text outside code, and every URL the page refers to."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.headings: list[tuple[str, str]] = []
        self.prose: list[str] = []
        self.urls: list[str] = []
        self._open: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        self._open.append(tag)
        self.urls += [v or "" for k, v in attrs if k in ("href", "src")]

    def handle_endtag(self, tag: str) -> None:
        while self._open and self._open.pop() != tag:
            pass

    def handle_data(self, data: str) -> None:
        if self._open and self._open[-1] in ("h1", "h2", "h3"):
            self.headings.append((self._open[-1], data.strip()))
        if not {"code", "pre", "style"} & set(self._open):
            self.prose.append(data)


def _parse(page: str) -> _Page:
    parsed = _Page()
    parsed.feed(page)
    return parsed


PAGES = {
    "plant": documentation_html,
    "native": lambda: native_documentation_html("TWIP_native"),
    "controller": lambda: controller_documentation_html(_design()),
}


def _design() -> LqrDesign:
    return design_lqr()


@pytest.mark.parametrize("which", sorted(PAGES))
def test_page_is_rendered_html_not_markdown(which: str) -> None:
    page = PAGES[which]()
    parsed = _parse(page)
    assert [h for h in parsed.headings if h[0] == "h1"][:1] and sum(
        1 for h in parsed.headings if h[0] == "h1"
    ) == 1
    h2 = {text for level, text in parsed.headings if level == "h2"}
    assert "Variables" in h2
    assert "Importing the TWIP FMUs into other tools" in h2
    # Every host the brief names has its own section.
    h3 = " ".join(text for level, text in parsed.headings if level == "h3")
    for host in ("fmpy", "libcosim", "Ecos", "OMSimulator", "Simulink", "Dymola"):
        assert host in h3, host
    # Pipe tables became tables: the variable table, the host table, the file table.
    assert parsed.tags.count("table") >= 3
    assert "pre" in parsed.tags and "code" in parsed.tags
    prose = "".join(parsed.prose)
    for raw in ("**", "|---", "```", "](", "<!--"):
        assert raw not in prose, raw
    assert not re.search(r"^\s*#+ ", prose, re.MULTILINE)
    # The old page pasted the Markdown into one <pre>: every <pre> now holds one code block.
    assert all("## " not in block for block in re.findall(r"<pre>(.*?)</pre>", page, re.DOTALL))


@pytest.mark.parametrize("which", sorted(PAGES))
def test_page_is_self_contained_and_names_no_repository_path(which: str) -> None:
    page = PAGES[which]()
    parsed = _parse(page)
    assert all(url.startswith("#") for url in parsed.urls), parsed.urls
    assert "<link" not in page and "<script" not in page
    found = REPOSITORY_PATHS.findall(page)
    assert not found, found


def test_plant_page_lists_every_variable_in_a_table_row() -> None:
    page = documentation_html()
    rows = re.findall(r"<tr>(.*?)</tr>", page, re.DOTALL)
    names = {m.group(1) for row in rows if (m := re.search(r"<code>(\w+)</code>", row))}
    assert {v.name for v in VARIABLES} <= names


def test_one_source_the_repository_tail_is_left_out() -> None:
    source = fmu_manual().read_text(encoding="utf-8")
    assert REPOSITORY_ONLY in source
    shipped, repository = source.split(REPOSITORY_ONLY, 1)
    manual = importing_markdown()
    # Each recipe section of the source reaches the page; the repository's tail does not.
    for heading in re.findall(r"^## (.+)$", shipped, re.MULTILINE):
        assert f"## {heading}" in manual
    for heading in re.findall(r"^## (.+)$", repository, re.MULTILINE):
        assert f"## {heading}" not in manual
    assert "tests/" in repository and "tests/" not in manual


def test_built_fmu_carries_the_page(fmu_path: Path) -> None:
    with zipfile.ZipFile(fmu_path) as fmu:
        page = fmu.read("documentation/index.html").decode("utf-8")
    assert page == documentation_html()
