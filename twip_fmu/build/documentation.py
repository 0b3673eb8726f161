"""The FMUs' own documentation (``documentation/index.html``) and the plant's variable table as
Markdown, generated from the variable tables.

Each page is Markdown rendered to one self-contained HTML file (no link, script or stylesheet
outside it): what the FMU is, its variables, then how to import it into other tools. That last
part has one source, ``docs/importing.md`` (shipped in the package, :func:`fmu_manual`), written
for someone who has only the FMU; its repository-only tail (the project's tests and
measurements) stops at :data:`REPOSITORY_ONLY` and is left out.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from typing import TYPE_CHECKING

from twip_fmu.io.shipped import fmu_manual
from twip_fmu.model.variables import VARIABLES, Variable

if TYPE_CHECKING:
    from twip_fmu.control.lqr import LqrDesign

#: The comment in docs/importing.md after which the page is about the repository, not the FMU.
REPOSITORY_ONLY = "<!-- repository-only"

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 60rem; margin: 2rem auto; padding: 0 1rem;
       line-height: 1.45; color: #1b1b1b; }
table { border-collapse: collapse; margin: 0.8rem 0; font-size: 0.92rem; }
th, td { border: 1px solid #bbb; padding: 0.2rem 0.5rem; text-align: left; vertical-align: top; }
th { background: #eee; }
code { background: #f3f3f3; padding: 0 0.2rem; }
pre { background: #f3f3f3; padding: 0.6rem; overflow-x: auto; }
pre code { padding: 0; }
h1, h2, h3 { line-height: 1.2; }
"""


def _start(var_start: float | bool | int, initial: str | None) -> str:
    if initial == "calculated":
        return "(calculated)"
    if isinstance(var_start, bool):
        return str(var_start).lower()
    return f"{var_start:g}"


def _cell(text: str) -> str:
    # A "|" inside a cell (as in |phi|) would end the cell in Markdown.
    return text.replace("|", "\\|")


def variable_table_markdown(variables: Sequence[Variable] = VARIABLES) -> str:
    """The variable table (the plant's by default) as Markdown, one row per variable."""
    rows = [
        "| vr | name | causality | type | unit | start | range | description |",
        "|---:|---|---|---|---|---|---|---|",
    ]
    for vr, v in enumerate(variables):
        rng = v.valid_range() if (v.min is not None or v.max is not None) else ""
        cells = (
            f"`{v.name}`",
            v.causality,
            v.type,
            v.unit or "",
            _start(v.start, v.initial),
            rng,
            v.description,
        )
        rows.append(f"| {vr} | " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(rows)


def importing_markdown() -> str:
    """The part of docs/importing.md meant for the FMUs' users: everything before
    :data:`REPOSITORY_ONLY`, without the page's own comments."""
    text = fmu_manual().read_text(encoding="utf-8")
    text = text.split(REPOSITORY_ONLY, 1)[0]
    kept = []
    rest = text
    # The comments say how the page is maintained, which means nothing inside an FMU.
    while (start := rest.find("<!--")) != -1:
        kept.append(rest[:start])
        end = rest.find("-->", start)
        rest = rest[end + 3 :] if end != -1 else ""
    kept.append(rest)
    return "".join(kept).strip() + "\n"


def render_page(title: str, markdown_text: str) -> str:
    """``markdown_text`` as one self-contained HTML page titled ``title``."""
    import markdown

    body = markdown.markdown(
        markdown_text,
        extensions=["tables", "fenced_code", "toc", "sane_lists"],
        output_format="html",
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)}</title>
<style>{_STYLE}</style>
</head>
<body>
{body}
</body></html>
"""


_PLANT = """\
# TWIP: two-wheeled inverted pendulum robot

FMI 2.0 Co-Simulation FMU of a two-wheeled inverted pendulum robot (Muhammad et al., CIMSim
2011), with the equations of motion derived with Kane's method. The inputs are the two wheel
motor torques; the outputs are the states and the quantities derived from them, below. The
start values of the parameters are the paper's Table 1 unless the FMU was built with another
parameter set.

## Sign conventions

- `phi > 0`: the body leans forward (+x); |phi| = pi/2 is on the ground.
- `psi > 0`: a left turn (counter-clockwise seen from above).
- Positive `tau_L`, `tau_R` drive forward; `tau_R > tau_L` turns left. Each torque reacts on the
  body.

## Requirements

Built with pythonfmu: the process that loads this FMU must contain a Python 3 with its standard
library. Python hosts such as fmpy do; native hosts need libpython preloaded (see *What a host
needs* below). numpy and scipy are not needed by the model.

## Variables

{table}

## After a fall

When |phi| reaches pi/2 the step locates the instant, the body rests on the ground (all speeds
zero), `fallen` becomes true and the states stay until `fmi2Reset`.

A value out of range is not applied: `fmi2SetReal` returns `fmi2Error` and logs the variable and
its valid range.
"""


def documentation_html() -> str:
    """The plant FMU's ``documentation/index.html``."""
    text = _PLANT.format(table=variable_table_markdown()) + "\n" + _demote(importing_markdown())
    return render_page("TWIP plant FMU", text)


_MOTOR = """\
# TWIP_motor: the robot as it is built

FMI 2.0 Co-Simulation FMU of a two-wheeled inverted pendulum robot driven by two DC motors
through gearboxes (voltage in), with an IMU and wheel encoders, on a ground that may slope, with
a push and a yaw torque as disturbance inputs. The equations are derived with Kane's method and
checked against Lagrange's; with no motor inertia, flat ground and no push they are the torque
FMU's (`TWIP.fmu`), whose names and sign conventions this FMU keeps. The body's parameters
default to the paper's Table 1, the motor's and the sensors' to assumed values (see the
project's docs/robots.md; `nxtway_gs.ssv` is the LEGO NXTway-GS).

## Sign conventions

- `phi > 0`: the body leans forward (+x); `psi > 0`: a left turn.
- Positive `v_L`, `v_R` drive forward; commands beyond `V_max` are clamped.
- `slope_dir` is the downhill direction measured from the initial heading, to the left.
- Outputs are their values at the communication point with the inputs held over the step that
  ended there (no direct feedthrough). The sensors are sampled there: sample 0 at
  initialization, sample k after the k-th step; the noise is fixed by `seed` and k.

## Requirements

Built with pythonfmu: the process that loads it needs a Python 3 (see *What a host needs*).

## Variables

{table}
"""


def motor_documentation_html() -> str:
    """The motor FMU's ``documentation/index.html``."""
    from twip_fmu.model.robot_variables import ROBOT_VARIABLES

    text = _MOTOR.format(table=variable_table_markdown(ROBOT_VARIABLES))
    return render_page("TWIP_motor FMU", text + "\n" + _demote(importing_markdown()))


_NATIVE = """\
# TWIP: two-wheeled inverted pendulum robot, native

FMI 2.0 Co-Simulation and Model Exchange FMU of a two-wheeled inverted pendulum robot
(Muhammad et al., CIMSim 2011). The C code is generated from a derivation with Kane's method;
it needs no Python. Variables, value references, units and sign conventions are those of the
pythonfmu FMU `TWIP.fmu`; the state derivatives (Model Exchange) come after them.

Co-Simulation integrates with DOP853 (order 8, dense output, PI step control) at the tolerance
given to `fmi2SetupExperiment`, else the DefaultExperiment's. When |phi| reaches pi/2 the body
lies on the ground: phi = +-pi/2, every speed 0, `fallen` true, the states frozen until
`fmi2Reset`. In Model Exchange the event indicator pi/2 - |phi| marks that instant.

A value out of range is not applied: `fmi2SetReal` returns `fmi2Error` and logs the variable
and its valid range, and every later `fmi2DoStep` fails until `fmi2Reset`.

`sources/` holds the C code (compile every `.c` file listed in `SourceFiles`, link the C math
library) and the FMI 2.0 headers of the Modelica Association (BSD 2-clause, see
`sources/third_party/LICENSE-fmi-standard.txt`).

## Variables

{table}
"""


def native_documentation_html(model_identifier: str) -> str:
    """The native FMU's ``documentation/index.html``: its variables (the plant's, then the
    state derivatives) and how to import it."""
    from twip_fmu.build.native.model_description import DERIVATIVE_VR, DERIVATIVES

    rows = [
        "| vr | name | causality | unit | description |",
        "|---:|---|---|---|---|",
        *(
            f"| {vr} | `{v.name}` | {v.causality} | {_cell(v.unit or '')} "
            f"| {_cell(v.description)} |"
            for vr, v in enumerate(VARIABLES)
        ),
        *(
            f"| {DERIVATIVE_VR[d.name]} | `{d.name}` | local | {_cell(d.unit)} | "
            f"{_cell(d.description)} |"
            for d in DERIVATIVES
        ),
    ]
    text = _NATIVE.format(table="\n".join(rows)) + "\n" + _demote(importing_markdown())
    return render_page(model_identifier, text)


_CONTROLLER = """\
# TWIP_LQR: LQR balancing controller for the TWIP plant

FMI 2.0 Co-Simulation FMU. Connect the plant's outputs `x`, `psi`, `phi`, `x_dot`, `psi_dot`,
`phi_dot` to the inputs of the same names, and the outputs `tau_L`, `tau_R` to the plant's
inputs. The command output at t + h is computed from the inputs set before doStep(t, h): one
communication step of delay, no direct feedthrough.

## Control law

```text
tau_sum  = tau_L + tau_R
         = -(K_x (x - x_ref) + K_phi phi + K_x_dot (x_dot - v_ref) + K_phi_dot phi_dot)
tau_diff = tau_R - tau_L = -(K_psi (psi - psi_ref) + K_psi_dot psi_dot)
```

`track_speed` drops the position term. |tau_sum| is limited to 2 tau_max first, then
|tau_diff| to 2 tau_max - |tau_sum|: each wheel stays within +-tau_max, yaw yields first.

## Design built in

```text
{design}
```

## Variables

{table}
"""


def controller_documentation_html(design: LqrDesign) -> str:
    """The controller FMU's ``documentation/index.html``: the control law, ``design`` (whose
    gains are its start values), its variables and how to import it."""
    from twip_fmu.build.controller import controller_variable_table_markdown

    text = _CONTROLLER.format(
        design=design.describe(), table=controller_variable_table_markdown(design)
    )
    return render_page("TWIP LQR controller FMU", text + "\n" + _demote(importing_markdown()))


def _demote(markdown_text: str) -> str:
    """The manual's headings one level down, under the FMU's own title (one ``<h1>``)."""
    lines = []
    fenced = False
    for line in markdown_text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        # A "# comment" in a fenced shell block is code, not a heading.
        lines.append("#" + line if line.startswith("#") and not fenced else line)
    return "\n".join(lines)
