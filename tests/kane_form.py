"""The check both derivations' tests share: Kane's equations in the form the modules state."""

from __future__ import annotations

from collections.abc import Set
from typing import Any

import sympy as sp

from twip_fmu.analysis import derivation as dv


def assert_kane_form(eom: Any, allowed: Set[sp.Symbol], mass_symbols: Set[sp.Symbol]) -> None:
    """``eom``'s generalized equations hold only ``allowed`` symbols and equal ``forcing -
    mass_matrix * accelerations`` (Kane's ``Fr + Fr* = 0`` solved for the accelerations); the
    mass matrix depends on ``mass_symbols`` alone."""
    for expr in eom.generalized:
        assert expr.free_symbols <= allowed
    residual = sp.Matrix(eom.generalized) - (
        eom.forcing - eom.mass_matrix * sp.Matrix(dv.ACCELERATIONS)
    )
    assert residual.applyfunc(dv.trig_canonical) == sp.zeros(3, 1)
    assert eom.mass_matrix.free_symbols <= mass_symbols
