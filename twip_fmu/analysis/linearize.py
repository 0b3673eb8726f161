"""Linear models of the TWIP about the upright equilibrium, from the symbolic derivation.

The equilibrium is the body upright and at rest, ``phi = 0``, every speed zero, no torque; ``x``
and ``psi`` are arbitrary (they do not enter the equations: the ground is flat and level). The
Jacobians of the Kane-derived accelerations ``u_dot = M(phi)^-1 f``
(``twip_fmu.analysis.derivation``)
are taken symbolically and evaluated there, so the linear model is exact for any parameter set,
including ``I_1 != I_2`` (which enters only at second order and drops out).

Three state-space models ``x_dot = A x + B u``, ``y = C x + D u`` (all states measured: ``C = I``,
``D = 0``, as the plant FMU outputs every state):

* ``full``: states ``(x, psi, phi, x_dot, psi_dot, phi_dot)``, inputs ``(tau_L, tau_R)``;
* ``pitch``: the forward and tilt motion, states ``(x, phi, x_dot, phi_dot)``, input
  ``tau_sum = tau_L + tau_R``;
* ``yaw``: states ``(psi, psi_dot)``, input ``tau_diff = tau_R - tau_L``.

Upright, the two subsystems decouple exactly (the couplings in (28)-(30) are products of two
small quantities), and each is driven by one combination of the torques:
``(tau_L, tau_R) = INPUT_TRANSFORM @ (tau_sum, tau_diff)``. The pitch model is the one with the
instability: eigenvalues ``0, 0, +-lambda`` with
``lambda^2 = m_B g d m_t / (m_t J_3 - (m_B d)^2)`` (``m_t = m_B + 3 m_W``,
``J_3 = m_B d^2 + I_3``), ``lambda = 5.159 1/s`` for Table 1; the yaw model is a double
integrator.
"""

from __future__ import annotations

import argparse
import functools
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from twip_fmu.io.options import add_file_option, add_params_option
from twip_fmu.model.physics import TABLE1, Parameters

FULL_STATES = ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")
FULL_INPUTS = ("tau_L", "tau_R")
PITCH_STATES = ("x", "phi", "x_dot", "phi_dot")
YAW_STATES = ("psi", "psi_dot")
PITCH_INPUT = "tau_sum"
YAW_INPUT = "tau_diff"
#: ``(tau_L, tau_R) = INPUT_TRANSFORM @ (tau_sum, tau_diff)``.
INPUT_TRANSFORM = np.array([[0.5, -0.5], [0.5, 0.5]])

#: What ``Linearization.save`` writes, by file suffix.
FORMATS = (".json", ".npz")
_KEYS = ("A", "B", "C", "D", "states", "inputs", "outputs")


@dataclass(frozen=True, eq=False)
class StateSpace:
    """``x_dot = A x + B u``, ``y = C x + D u``; rows and columns named by ``states``, ``inputs``
    and ``outputs``, in SI units (m, rad, s, N.m)."""

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    def eigenvalues(self) -> np.ndarray:
        """Open-loop eigenvalues of ``A``, sorted by real part."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.lexsort((ev.imag, ev.real))]

    def to_dict(self) -> dict[str, Any]:
        return {
            "states": list(self.states),
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            **{k: getattr(self, k).tolist() for k in "ABCD"},
        }

    @classmethod
    def from_dict(cls, name: str, data: Mapping[str, Any]) -> StateSpace:
        """From ``to_dict``'s keys; the values may be lists or arrays (an ``.npz`` file's)."""
        A, B, C, D = (np.array(data[k], dtype=float) for k in "ABCD")

        def names(key: str) -> tuple[str, ...]:
            return tuple(str(n) for n in data[key])

        return cls(name, A, B, C, D, names("states"), names("inputs"), names("outputs"))

    def text(self) -> str:
        """The matrices with named rows and columns, and the eigenvalues of ``A``."""
        lines = [
            f"{self.name}: states ({', '.join(self.states)}), "
            f"inputs ({', '.join(self.inputs)}); C = I, D = 0"
        ]
        width = max(len(s) for s in self.states) + 2
        for label, matrix, columns in (("A", self.A, self.states), ("B", self.B, self.inputs)):
            lines.append(f"  {label}:" + " " * width + "".join(f"{c:>13}" for c in columns))
            for row, values in zip(self.states, matrix, strict=True):
                lines.append(f"    {row:<{width}}" + "".join(f"{v:13.6g}" for v in values))
        lines.append("  eigenvalues of A: " + ", ".join(_complex(e) for e in self.eigenvalues()))
        return "\n".join(lines)


def _complex(z: complex) -> str:
    if abs(z.imag) < 1e-12 * max(1.0, abs(z.real)):
        return f"{z.real:+.6g}"
    return f"{z.real:+.6g}{z.imag:+.6g}j"


@dataclass(frozen=True, eq=False)
class Linearization:
    """The three linear models of one parameter set (see the module docstring)."""

    parameters: Parameters
    full: StateSpace
    pitch: StateSpace
    yaw: StateSpace

    @property
    def unstable_rate(self) -> float:
        """``lambda`` [1/s]: the growth rate of a tilt without control, the largest eigenvalue."""
        return float(np.max(self.pitch.eigenvalues().real))

    def systems(self) -> tuple[StateSpace, StateSpace, StateSpace]:
        return self.full, self.pitch, self.yaw

    def to_dict(self) -> dict[str, Any]:
        return {
            "equilibrium": "upright at rest: phi = 0, x_dot = psi_dot = phi_dot = 0, "
            "tau_L = tau_R = 0; x and psi arbitrary",
            "units": "SI: m, rad, s, N.m",
            "parameters": {
                f.name: getattr(self.parameters, f.name) for f in fields(self.parameters)
            },
            "input_transform": {
                "description": "(tau_L, tau_R) = T (tau_sum, tau_diff)",
                "T": INPUT_TRANSFORM.tolist(),
            },
            "systems": {s.name: s.to_dict() for s in self.systems()},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Linearization:
        systems = data["systems"]
        full, pitch, yaw = (
            StateSpace.from_dict(name, systems[name]) for name in ("full", "pitch", "yaw")
        )
        return cls(Parameters(**data["parameters"]), full, pitch, yaw)

    def save(self, path: Path | str) -> Path:
        """Write ``.json`` (everything, readable) or ``.npz`` (arrays ``<system>_<A|B|C|D>`` and
        name lists ``<system>_states`` etc.), chosen by the suffix."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".json":
            path.write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")
        elif path.suffix == ".npz":
            arrays: dict[str, np.ndarray] = {
                "parameter_names": np.array([f.name for f in fields(self.parameters)]),
                "parameter_values": np.array(astuple(self.parameters), dtype=float),
                "input_transform": INPUT_TRANSFORM,
            }
            for s in self.systems():
                arrays.update({f"{s.name}_{k}": getattr(s, k) for k in "ABCD"})
                arrays.update(
                    {
                        f"{s.name}_{k}": np.array(getattr(s, k))
                        for k in ("states", "inputs", "outputs")
                    }
                )
            # numpy's stub types the keywords like allow_pickle's bool; these are all arrays.
            np.savez(path, **arrays)  # type: ignore[arg-type]
        else:
            raise ValueError(f"{path}: unknown format; use one of {', '.join(FORMATS)}")
        return path

    @classmethod
    def load(cls, path: Path | str) -> Linearization:
        path = Path(path)
        if path.suffix == ".json":
            return cls.from_dict(json.loads(path.read_text(encoding="utf-8")))
        if path.suffix == ".npz":
            with np.load(path) as z:
                params = Parameters(
                    **dict(
                        zip(
                            z["parameter_names"].tolist(),
                            z["parameter_values"].tolist(),
                            strict=True,
                        )
                    )
                )
                full, pitch, yaw = (
                    StateSpace.from_dict(name, {key: z[f"{name}_{key}"] for key in _KEYS})
                    for name in ("full", "pitch", "yaw")
                )
            return cls(params, full, pitch, yaw)
        raise ValueError(f"{path}: unknown format; use one of {', '.join(FORMATS)}")

    def text(self) -> str:
        p = ", ".join(
            f"{f.name} = {getattr(self.parameters, f.name):g}" for f in fields(self.parameters)
        )
        head = [
            "Linearisation about the upright equilibrium (phi = 0, at rest, no torque), "
            "from the Kane derivation",
            f"parameters: {p}",
            f"unstable rate lambda = {self.unstable_rate:.6g} 1/s "
            f"(time constant {1.0 / self.unstable_rate:.4g} s)",
            "(tau_L, tau_R) = T (tau_sum, tau_diff), T = [[0.5, -0.5], [0.5, 0.5]]",
        ]
        return "\n\n".join(["\n".join(head), *(s.text() for s in self.systems())])


@functools.lru_cache(maxsize=1)
def symbolic_state_space() -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """``A`` (6x6) and ``B`` (6x2) of the full model as expressions of the parameters.

    The first three rows are the definitions ``d(x, psi, phi)/dt = (x_dot, psi_dot, phi_dot)``;
    the last three are the Jacobians of ``derivation.accelerations()`` at the equilibrium.
    """
    from twip_fmu.analysis import derivation as dv

    acc = dv.accelerations()
    rest = {dv.phi: 0, **dict.fromkeys(dv.SPEEDS, 0), dv.tau_L: 0, dv.tau_R: 0}
    if any(sp.simplify(a.subs(rest)) != 0 for a in acc):
        raise AssertionError("upright at rest with no torque must be an equilibrium")
    # x and psi are cyclic: they do not occur in the accelerations, so their columns are zero.
    coordinates = {s.name for s in acc.free_symbols} & {"x", "psi", "X", "Y"}
    if coordinates:
        raise AssertionError(f"the accelerations depend on {sorted(coordinates)}")
    by_state = acc.jacobian([dv.phi, *dv.SPEEDS]).subs(rest).applyfunc(sp.factor)
    by_torque = acc.jacobian([dv.tau_L, dv.tau_R]).subs(rest).applyfunc(sp.factor)
    A = sp.zeros(6, 6)
    A[0:3, 3:6] = sp.eye(3)
    A[3:6, 2] = by_state[:, 0]  # d(u_dot)/d(phi)
    A[3:6, 3:6] = by_state[:, 1:]  # d(u_dot)/d(speeds)
    B = sp.zeros(6, 2)
    B[3:6, :] = by_torque
    return sp.ImmutableMatrix(A), sp.ImmutableMatrix(B)


@functools.lru_cache(maxsize=1)
def _numeric() -> Callable[..., list[Any]]:
    from twip_fmu.analysis import derivation as dv

    A, B = symbolic_state_space()
    return sp.lambdify(dv.PARAMETER_SYMBOLS, [A, B], modules="numpy")


def _subsystem(
    name: str, full: StateSpace, states: Sequence[str], b: np.ndarray, input_name: str
) -> StateSpace:
    index = [FULL_STATES.index(s) for s in states]
    n = len(states)
    return StateSpace(
        name,
        A=full.A[np.ix_(index, index)],
        B=(full.B[index] @ b).reshape(n, 1),
        C=np.eye(n),
        D=np.zeros((n, 1)),
        states=tuple(states),
        inputs=(input_name,),
        outputs=tuple(states),
    )


def linearize(params: Parameters = TABLE1) -> Linearization:
    """The full, pitch and yaw linear models about the upright equilibrium for ``params``."""
    A, B = (np.array(m, dtype=float) for m in _numeric()(*astuple(params)))
    full = StateSpace(
        "full", A, B, np.eye(6), np.zeros((6, 2)), FULL_STATES, FULL_INPUTS, FULL_STATES
    )
    pitch = _subsystem("pitch", full, PITCH_STATES, INPUT_TRANSFORM[:, 0], PITCH_INPUT)
    yaw = _subsystem("yaw", full, YAW_STATES, INPUT_TRANSFORM[:, 1], YAW_INPUT)
    return Linearization(params, full, pitch, yaw)


def parameters_from(values: Mapping[str, float], base: Parameters = TABLE1) -> Parameters:
    """``base`` with the parameters among ``values`` (a parameter file, start values) applied;
    entries that are not parameters (initial states) do not change the linear model."""
    return base.with_values(values)


# ---------------------------------------------------------------------------------------------
# Command line: ``twip-fmu linearize``


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``linearize [--params FILE.ssv] [--out FILE.json|FILE.npz]``."""
    parser = subparsers.add_parser(
        "linearize",
        description="Linearise the Kane-derived equations about the upright equilibrium and "
        "print A, B (C = I, D = 0) of the full, pitch and yaw models.",
    )
    add_params_option(parser, "SSP parameter set (default: the paper's Table 1)")
    add_file_option(parser, "--out", "also write the models: .json or .npz by the suffix")
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from twip_fmu.io.console import fail
    from twip_fmu.io.ssv import SsvError, read_params_option

    if args.out is not None and args.out.suffix not in FORMATS:
        return fail(f"--out {args.out}: use a {' or '.join(FORMATS)} file")
    params = TABLE1
    if args.params is not None:
        try:
            params = parameters_from(read_params_option(args.params))
        except (SsvError, OSError) as error:
            return fail(str(error))
    model = linearize(params)
    print(model.text())
    if args.out is not None:
        print(f"\nwrote {model.save(args.out)}")
    return 0
