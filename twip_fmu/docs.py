"""Documentation generated from the variable table: the README's table and the FMU's index.html."""

from __future__ import annotations

import html
from pathlib import Path

from twip_fmu.model.variables import VARIABLES


def _start(var_start: float | bool, initial: str | None) -> str:
    if initial == "calculated":
        return "(calculated)"
    if isinstance(var_start, bool):
        return str(var_start).lower()
    return f"{var_start:g}"


def variable_table_markdown() -> str:
    rows = [
        "| vr | name | causality | unit | start | range | description |",
        "|---:|---|---|---|---|---|---|",
    ]
    for vr, v in enumerate(VARIABLES):
        rng = v.valid_range() if (v.min is not None or v.max is not None) else ""
        cells = (f"`{v.name}`", v.causality, v.unit or "", _start(v.start, v.initial), rng,
                 v.description)
        # A "|" inside a cell (as in |phi|) would end the cell in Markdown.
        rows.append(f"| {vr} | " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows)


#: How to import the FMU in other tools; kept in docs/ of the source tree and embedded in the
#: FMU's documentation/index.html, which importers show to their users.
IMPORTING = Path(__file__).resolve().parents[1] / "docs" / "importing.md"


def documentation_html() -> str:
    rows = "\n".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in (
            vr, v.name, v.causality, v.unit or "", _start(v.start, v.initial), v.description
        )) + "</tr>"
        for vr, v in enumerate(VARIABLES)
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>TWIP plant FMU</title></head>
<body>
<h1>TWIP: two-wheeled inverted pendulum robot</h1>
<p>FMI 2.0 co-simulation FMU of a two-wheeled inverted pendulum robot (Muhammad et al., CIMSim
2011), with equations of motion derived with Kane's method. Inputs are the two wheel motor
torques; outputs are the states and derived quantities below.</p>
<h2>Sign conventions</h2>
<ul>
<li><code>phi &gt; 0</code>: the body leans forward (+x); |phi| = pi/2 is on the ground.</li>
<li><code>psi &gt; 0</code>: a left turn (counter-clockwise seen from above).</li>
<li>Positive <code>tau_L</code>, <code>tau_R</code> drive forward; <code>tau_R &gt; tau_L</code>
turns left. Each torque reacts on the body.</li>
</ul>
<h2>Requirements</h2>
<p>This FMU was built with pythonfmu: the process that loads it must contain a Python 3 with its
standard library (Python hosts such as fmpy do; native hosts need libpython preloaded, see below).
numpy and scipy are not needed by the model itself.</p>
<h2>Variables</h2>
<table border="1" cellspacing="0" cellpadding="3">
<tr><th>vr</th><th>name</th><th>causality</th><th>unit</th><th>start</th><th>description</th></tr>
{rows}
</table>
<h2>After a fall</h2>
<p>When |phi| reaches pi/2 the step locates the instant, the body rests on the ground (all speeds
zero), <code>fallen</code> becomes true and the states stay until fmi2Reset.</p>
<h2>Importing this FMU</h2>
<pre>{html.escape(IMPORTING.read_text(encoding="utf-8"))}</pre>
</body></html>
"""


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
