"""Domain randomisation: the robot's parameters drawn per episode.

A ``Randomization`` is a nominal robot (Table 1, or an SSP ``.ssv`` parameter file read with
``twip_fmu.io.ssv.read_ssv``) and distributions of some of its parameters in the ``[random]`` format
of the sweep specs (``twip_fmu.sweep.core``)::

    [random]
    m_B = { distribution = "lognormal", median = 15.0, sigma = 0.15 }
    d = { distribution = "uniform", low = 0.18, high = 0.26 }

The table may come from a sweep spec (its other keys are ignored) or a TOML file of its own, and
is parsed and checked by the sweep's own parser, so the same names, distributions and range
checks apply. Only the robot's parameters may be randomised: the start states are the
environment's own options.

Draws use the environment's generator (``Env.np_random``), so a seeded ``reset`` gives the same
robot. A draw outside a parameter's valid range (a normal mass below zero) is drawn again, up to
``MAX_REDRAWS`` times: the distribution is truncated to the valid range, and a distribution
almost entirely outside it is an error naming the parameter.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twip_fmu.io.ssv import read_ssv
from twip_fmu.model.variables import BY_NAME, PARAMETERS
from twip_fmu.sweep.spec import Distribution, _random

#: Draws of one parameter before a distribution is called mostly invalid.
MAX_REDRAWS = 100
_RANDOMISABLE = {v.name: v for v in PARAMETERS}


class RandomizationError(ValueError):
    """A parameter file or ``[random]`` table is invalid; the message lists every problem."""


@dataclass(frozen=True)
class Randomization:
    """Nominal parameter values (by name, the table's units) and distributions over some."""

    nominal: Mapping[str, float] = field(default_factory=dict)
    random: Mapping[str, Distribution] = field(default_factory=dict)

    @classmethod
    def load(
        cls, ssv: str | Path | None = None, random: str | Path | Mapping[str, object] | None = None
    ) -> Randomization:
        """From an ``.ssv`` file (the nominal robot) and a ``[random]`` table: a TOML file that
        has one (a sweep spec, say), or the table itself as a mapping."""
        nominal: dict[str, float] = {}
        if ssv is not None:
            values = read_ssv(ssv)
            states = sorted(n for n in values if n not in _RANDOMISABLE)
            if states:
                raise RandomizationError(
                    f"{ssv}: {', '.join(states)} are not parameters of the robot; the start "
                    "states of an episode are the environment's options (start ranges)"
                )
            nominal = values
        table: Mapping[str, object] = {}
        if isinstance(random, (str, Path)):
            with Path(random).open("rb") as file:
                data = tomllib.load(file)
            if not isinstance(data.get("random"), dict):
                raise RandomizationError(
                    f"{random}: no [random] table; give one such as "
                    'm_B = { distribution = "normal", mean = 15, '
                    "std = 1 }"
                )
            table = data["random"]
        elif random is not None:
            table = random
        problems: list[str] = []
        distributions = _random(dict(table), problems, _RANDOMISABLE)
        if problems:
            raise RandomizationError(f"{random}: invalid [random] table: " + "; ".join(problems))
        return cls(nominal, distributions)

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        """Parameter values for one episode: the nominal ones with each distribution's draw,
        in the table's order (the generator's stream is consumed in that order)."""
        values = dict(self.nominal)
        for name, dist in self.random.items():
            variable = BY_NAME[name]
            for _ in range(MAX_REDRAWS):
                value = float(dist.draw(rng, 1)[0])
                if variable.check(value) is None:
                    values[name] = value
                    break
            else:
                raise RandomizationError(
                    f"[random] {name}: {MAX_REDRAWS} draws of {dist} were all out of range; "
                    f"valid: {variable.valid_range()}"
                )
        return values
