"""The generated blocks of the documentation pages (``python -m twip_fmu.docs``): the variable
tables and the comparison with the paper, written between markers and kept current by a test."""

from __future__ import annotations

from pathlib import Path

from twip_fmu.build.documentation import variable_table_markdown

#: The documentation pages with generated blocks, between ``<!-- NAME:begin -->`` and
#: ``<!-- NAME:end -->``, relative to the repository root, and the blocks each holds.
GENERATED_PAGES: dict[str, tuple[str, ...]] = {
    "docs/fmu.md": ("variables",),
    "docs/closed-loop.md": ("controller-variables",),
    "docs/physics.md": ("paper-comparison",),
}


def generated_blocks() -> dict[str, str]:
    """Every generated block's current content, by block name."""
    from twip_fmu.build.controller import controller_variable_table_markdown
    from twip_fmu.paper.claims import (
        comparison_markdown,  # sympy: only when the pages are regenerated
    )

    return {
        "variables": variable_table_markdown(),
        "paper-comparison": comparison_markdown(),
        "controller-variables": controller_variable_table_markdown(),
    }


def render_page(text: str, blocks: dict[str, str]) -> str:
    """``text`` with every generated block replaced by its current content."""
    for name, content in blocks.items():
        begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
        head, sep, rest = text.partition(begin)
        if not sep or end not in rest:
            raise ValueError(f"the page lacks the markers {begin} ... {end}")
        _, _, tail = rest.partition(end)
        text = f"{head}{begin}\n{content.strip()}\n{end}{tail}"
    return text


def main(argv: list[str] | None = None) -> int:
    """``python -m twip_fmu.docs [ROOT]``: regenerate the generated blocks of the pages under
    the repository root ``ROOT`` (default: the current directory)."""
    import sys

    root = Path((argv if argv is not None else sys.argv[1:] or ["."])[0])
    blocks = generated_blocks()
    for page, names in GENERATED_PAGES.items():
        path = root / page
        text = path.read_text(encoding="utf-8")
        path.write_text(render_page(text, {n: blocks[n] for n in names}), encoding="utf-8")
        print(f"updated {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
