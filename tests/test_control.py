"""Linearisation (against finite differences and the open-loop eigenvalues) and the LQR design.

No FMU here: the controller FMU and the closed loop through both FMUs are in tests/test_cosim.py.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import sympy as sp

from twip_fmu.analysis import derivation as dv
from twip_fmu.analysis import linearize as lin
from twip_fmu.control.lqr import (
    PHI_SETTLED,
    Weights,
    design_lqr,
    settling_time,
)
from twip_fmu.fmu.controller import Law, wheel_torques
from twip_fmu.io.ssv import read_ssv
from twip_fmu.model.controller_variables import GAINS
from twip_fmu.model.physics import TABLE1, Coefficients, Parameters, derivatives

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
HEAVY = lin.parameters_from(read_ssv(SCENARIOS / "params" / "heavy_payload.ssv"))
#: A body with I_1 != I_2 and other wheels: the (I_1 - I_2) terms must drop out upright.
ODD = TABLE1.replace(I_1=1.4, m_W=1.3, L=0.26, R=0.08)
PARAMETER_SETS = [
    pytest.param(TABLE1, id="table1"),
    pytest.param(HEAVY, id="heavy_payload"),
    pytest.param(ODD, id="I1_ne_I2"),
]


def finite_differences(p: Parameters, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of ``physics.derivatives`` at upright rest: (A, B) in the order of
    ``linearize.FULL_STATES`` and ``FULL_INPUTS`` (X and Y are not part of the model)."""
    k = Coefficients.of(p)

    def f(z: np.ndarray, tau: np.ndarray) -> np.ndarray:
        y = (*z, 0.0, 0.0)
        return np.array(derivatives(k, y, float(tau[0]), float(tau[1]))[:6])  # type: ignore[arg-type]

    z0, tau0 = np.zeros(6), np.zeros(2)
    A = np.column_stack([(f(z0 + h * e, tau0) - f(z0 - h * e, tau0)) / (2 * h) for e in np.eye(6)])
    B = np.column_stack([(f(z0, tau0 + h * e) - f(z0, tau0 - h * e)) / (2 * h) for e in np.eye(2)])
    return A, B


def unstable_rate(p: Parameters) -> float:
    k = Coefficients.of(p)
    return math.sqrt(k.m_gd * k.m_t / (k.m_t * k.J_3 - k.m_d**2))


# ---------------------------------------------------------------------------------------------
# Linearisation


@pytest.mark.parametrize("params", PARAMETER_SETS)
def test_linearisation_matches_finite_differences_of_physics(params: Parameters) -> None:
    model = lin.linearize(params)
    A, B = finite_differences(params)
    assert np.allclose(model.full.A, A, rtol=1e-8, atol=1e-8)
    assert np.allclose(model.full.B, B, rtol=1e-8, atol=1e-8)
    assert np.array_equal(model.full.C, np.eye(6)) and not model.full.D.any()


def test_open_loop_eigenvalues_for_table1() -> None:
    model = lin.linearize(TABLE1)
    lam = unstable_rate(TABLE1)
    assert lam == pytest.approx(5.15869, rel=1e-5)
    assert model.unstable_rate == pytest.approx(lam, rel=1e-12)
    full = model.full.eigenvalues()
    assert np.allclose(full.imag, 0.0)
    assert full.real[0] == pytest.approx(-lam, rel=1e-12)
    assert full.real[-1] == pytest.approx(lam, rel=1e-12)
    assert np.allclose(full.real[1:-1], 0.0, atol=1e-12)  # x, psi and their rates: marginal
    assert np.allclose(np.sort(model.pitch.eigenvalues().real), [-lam, 0, 0, lam], atol=1e-12)
    assert np.allclose(model.yaw.eigenvalues(), 0.0)


@pytest.mark.parametrize("params", PARAMETER_SETS)
def test_unstable_rate_is_the_closed_form(params: Parameters) -> None:
    assert lin.linearize(params).unstable_rate == pytest.approx(unstable_rate(params), rel=1e-12)


def test_symbolic_tilt_stiffness_is_the_closed_form() -> None:
    A, B = lin.symbolic_state_space()
    m_t, m_d = dv.m_B + 3 * dv.m_W, dv.m_B * dv.d
    J_3 = dv.m_B * dv.d**2 + dv.I_3
    phi_row, x_row = lin.FULL_STATES.index("phi_dot"), lin.FULL_STATES.index("x_dot")
    phi_col = lin.FULL_STATES.index("phi")
    assert sp.simplify(A[phi_row, phi_col] - m_d * dv.g * m_t / (m_t * J_3 - m_d**2)) == 0
    # A torque pushes the base forward and, reacting, tips the body back.
    assert sp.simplify(B[x_row, 0] - (J_3 + m_d * dv.R) / (dv.R * (m_t * J_3 - m_d**2))) == 0
    assert sp.simplify(B[phi_row, 0] + (m_t * dv.R + m_d) / (dv.R * (m_t * J_3 - m_d**2))) == 0


@pytest.mark.parametrize("params", PARAMETER_SETS)
def test_subsystems_are_decoupled_blocks_of_the_full_model(params: Parameters) -> None:
    model = lin.linearize(params)
    order = [lin.FULL_STATES.index(s) for s in (*lin.PITCH_STATES, *lin.YAW_STATES)]
    A = model.full.A[np.ix_(order, order)]
    B = model.full.B[order] @ lin.INPUT_TRANSFORM  # columns: tau_sum, tau_diff
    assert np.array_equal(A, scipy.linalg.block_diag(model.pitch.A, model.yaw.A))
    assert np.allclose(B, scipy.linalg.block_diag(model.pitch.B, model.yaw.B), atol=1e-15)
    assert model.pitch.inputs == ("tau_sum",) and model.yaw.inputs == ("tau_diff",)


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_saved_model_reads_back(tmp_path: Path, suffix: str) -> None:
    model = lin.linearize(HEAVY)
    back = lin.Linearization.load(model.save(tmp_path / f"model{suffix}"))
    assert back.parameters == HEAVY
    for ours, theirs in zip(model.systems(), back.systems(), strict=True):
        assert (ours.states, ours.inputs, ours.outputs) == (
            theirs.states,
            theirs.inputs,
            theirs.outputs,
        )
        for k in "ABCD":
            assert np.array_equal(getattr(ours, k), getattr(theirs, k))


def _cli(module: object, argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    module.add_parser(parser.add_subparsers(dest="command"))  # type: ignore[attr-defined]
    args = parser.parse_args(argv)
    return int(args.run(args))


def test_linearize_command_prints_and_writes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "heavy.json"
    params = SCENARIOS / "params" / "heavy_payload.ssv"
    assert _cli(lin, ["linearize", "--params", str(params), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "m_B = 25" in printed and f"lambda = {unstable_rate(HEAVY):.6g} 1/s" in printed
    data = json.loads(out.read_text())
    assert data["systems"]["pitch"]["states"] == list(lin.PITCH_STATES)
    assert np.allclose(data["systems"]["full"]["A"], lin.linearize(HEAVY).full.A)
    assert _cli(lin, ["linearize", "--out", str(tmp_path / "model.txt")]) == 2


# ---------------------------------------------------------------------------------------------
# LQR


@pytest.mark.parametrize("params", PARAMETER_SETS)
@pytest.mark.parametrize("mode", ["position", "speed"])
@pytest.mark.parametrize(
    "weights",
    [
        Weights(),
        Weights(x=1.0, phi=1000.0, tau_sum=1.0),
        Weights(x_dot=16.0, psi=1.0, tau_diff=0.1),
    ],
    ids=["default", "stiff_tilt", "fast_speed"],
)
def test_closed_loop_poles_are_in_the_left_half_plane(
    params: Parameters, mode: str, weights: Weights
) -> None:
    design = design_lqr(params, mode=mode, weights=weights)  # type: ignore[arg-type]
    assert np.all(design.pitch_poles().real < 0) and np.all(design.yaw_poles().real < 0)
    full = design.poles()
    # The full model has the subsystems' poles, and in speed mode x itself is not controlled.
    expected = [*design.pitch_poles(), *design.yaw_poles()] + ([0.0] if mode == "speed" else [])
    assert np.allclose(np.sort_complex(full), np.sort_complex(np.array(expected)), atol=1e-9)
    assert np.count_nonzero(np.abs(full) < 1e-9) == (mode == "speed")


def test_gains_solve_the_riccati_equations() -> None:
    design = design_lqr()
    w, m = design.weights, design.model
    for A, B, Q, r, P, K in (
        (
            m.pitch.A,
            m.pitch.B,
            np.diag([w.x, w.phi, w.x_dot, w.phi_dot]),
            w.tau_sum,
            design.P_pitch,
            design.K_pitch,
        ),
        (m.yaw.A, m.yaw.B, np.diag([w.psi, w.psi_dot]), w.tau_diff, design.P_yaw, design.K_yaw),
    ):
        residual = A.T @ P + P @ A - P @ B @ B.T @ P / r + Q
        assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(Q))
        assert np.allclose(K, (B.T @ P / r).ravel(), rtol=1e-12)
        assert np.all(np.linalg.eigvalsh(P) > 0)


def test_two_designs_are_one_lqr_on_the_full_model() -> None:
    """LQR on all six states with the wheel torques as inputs and R = 2 r I is the same
    controller: tau_L^2 + tau_R^2 = (tau_sum^2 + tau_diff^2) / 2."""
    r = 0.02
    w = Weights(tau_sum=r, tau_diff=r)
    design = design_lqr(weights=w)
    full = design.model.full
    q = dict(x=w.x, psi=w.psi, phi=w.phi, x_dot=w.x_dot, psi_dot=w.psi_dot, phi_dot=w.phi_dot)
    Q = np.diag([q[s] for s in lin.FULL_STATES])
    R = 2 * r * np.eye(2)
    P = scipy.linalg.solve_continuous_are(full.A, full.B, Q, R)
    assert np.allclose(np.linalg.solve(R, full.B.T @ P), design.K_full, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("mode", ["position", "speed"])
@pytest.mark.parametrize("step", [1e-3, 1e-2])
def test_sampled_loop_with_its_delay_is_stable(mode: str, step: float) -> None:
    z = np.abs(design_lqr(mode=mode).sampled_poles(step))  # type: ignore[arg-type]
    if mode == "speed":
        assert z[0] == pytest.approx(1.0, abs=1e-12)  # x: not controlled, not unstable
        z = z[1:]
    assert np.all(z < 1.0)


def test_default_design_figures() -> None:
    """The figures quoted in the report: gains, poles and the prediction from phi0 = 0.1 rad."""
    design = design_lqr()
    assert design.gains["K_x"] == pytest.approx(-100.0, rel=1e-9)  # sqrt(q_x / r)
    assert design.gains["K_psi"] == pytest.approx(50.0, rel=1e-9)
    assert design.gains["K_phi"] == pytest.approx(-238.808, rel=1e-5)
    slow = design.pitch_poles()[np.argmax(design.pitch_poles().real)]
    assert slow.real == pytest.approx(-1.9989, abs=1e-4)
    assert abs(slow.imag) == pytest.approx(1.2326, abs=1e-4)
    predicted = design.predicted_settling_time(0.1)
    bound = design.settling_envelope(0.1)
    assert predicted == pytest.approx(2.248, abs=1e-9)
    assert bound is not None and predicted is not None and predicted <= bound < 1.01 * predicted
    text = design.describe()
    for name, value in design.gains.items():
        assert f"{name} = {value:.6g}" in text
    assert "closed-loop poles, pitch: -31.69, -8.834, -1.999-1.233j" in text


def test_bad_design_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="phi = -1"):
        Weights(phi=-1.0)
    with pytest.raises(ValueError, match="tau_sum = 0"):
        Weights(tau_sum=0.0)
    with pytest.raises(ValueError, match="mode"):
        design_lqr(mode="balance")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tau_max"):
        design_lqr(tau_max=math.inf)


# ---------------------------------------------------------------------------------------------
# The control law the FMU runs


def law(design_gains: dict[str, float], tau_max: float = 15.0, track_speed: bool = False) -> Law:
    return Law(**design_gains, tau_max=tau_max, track_speed=track_speed)


def test_unsaturated_law_is_the_state_feedback() -> None:
    design = design_lqr()
    rng = np.random.default_rng(6)
    for _ in range(20):
        y = rng.normal(scale=0.02, size=6)
        refs = rng.normal(scale=0.02, size=3)
        tau_L, tau_R, saturated = wheel_torques(law(design.gains, 1e3), y.tolist(), refs.tolist())
        error = y - np.array([refs[0], refs[2], 0.0, refs[1], 0.0, 0.0])
        assert not saturated
        assert np.allclose([tau_L, tau_R], -design.K_full @ error, rtol=1e-12, atol=1e-12)


def test_speed_mode_ignores_position() -> None:
    gains = design_lqr(mode="speed").gains
    assert gains["K_x"] == 0.0
    base = wheel_torques(law(gains, track_speed=True), [0.0, 0, 0.01, 0.1, 0, 0], [0.0, 0.3, 0])
    moved = wheel_torques(law(gains, track_speed=True), [5.0, 0, 0.01, 0.1, 0, 0], [-2.0, 0.3, 0])
    assert base == moved


def test_saturation_keeps_both_wheels_within_the_limit_and_balance_first() -> None:
    gains = dict.fromkeys(GAINS, 0.0) | {"K_phi": -100.0, "K_psi": 100.0}
    # Balance alone needs 2 x 12 N.m: it gets it, the yaw command gets the 2 x 3 N.m left.
    tau_L, tau_R, saturated = wheel_torques(law(gains), [0, -1.0, 0.24, 0, 0, 0], [0, 0, 0])
    assert saturated and (tau_L, tau_R) == pytest.approx((9.0, 15.0))
    # Balance alone beyond the limit: both wheels at the limit, no yaw left.
    tau_L, tau_R, saturated = wheel_torques(law(gains), [0, -1.0, 0.4, 0, 0, 0], [0, 0, 0])
    assert saturated and (tau_L, tau_R) == (15.0, 15.0)
    rng = np.random.default_rng(7)
    limited = law(design_lqr().gains, 2.5)
    for _ in range(200):
        y = rng.normal(scale=1.0, size=6)
        tau_L, tau_R, _ = wheel_torques(limited, y.tolist(), [0, 0, 0])
        assert abs(tau_L) <= 2.5 and abs(tau_R) <= 2.5


def test_settling_time_is_the_last_exit_from_the_band() -> None:
    t = np.arange(6) * 0.5
    assert settling_time(t, np.array([0.1, 0.01, 0.0, 0.003, 0.001, 0.0])) == 2.0
    assert settling_time(t, np.array([0.1, 0.01, 0.0, 0.003, 0.001, 0.0]), start=2.0) == 0.0
    assert settling_time(t, np.zeros(6)) == 0.0
    assert settling_time(t, np.full(6, PHI_SETTLED)) is None
