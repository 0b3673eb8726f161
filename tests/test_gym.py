"""The Gymnasium environments (twip_fmu.gym): Gymnasium's checker, seeding, the LQR baseline
against the co-simulation, the plant's own fall, domain randomisation, vectorised use."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

try:
    import gymnasium
except ImportError as error:  # a missing extra fails, naming it
    raise ImportError(
        "tests/test_gym.py needs gymnasium: .venv/bin/pip install gymnasium (the gym extra)"
    ) from error

from gymnasium.utils.env_checker import check_env

import twip_fmu.gym  # noqa: F401 - registers the environments
from twip_fmu.gym.envs import TwipBalanceEnv, TwipDriveEnv
from twip_fmu.gym.policies import LqrPolicy, ZeroPolicy, run_episode
from twip_fmu.gym.randomize import Randomization, RandomizationError

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
H = 0.01


@pytest.fixture
def balance(native_fmu: Path):
    env = TwipBalanceEnv(fmu=native_fmu)
    yield env
    env.close()


@pytest.mark.parametrize("env_id", ["TwipBalance-v0", "TwipDrive-v0"])
def test_check_env(env_id: str, native_fmu: Path) -> None:
    env = gymnasium.make(env_id, fmu=native_fmu)
    check_env(env.unwrapped)
    env.close()


def _rollout(env: gymnasium.Env, seed: int, actions: np.ndarray) -> tuple[np.ndarray, list]:
    obs, _ = env.reset(seed=seed)
    rows, rewards = [obs], []
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        rows.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(rows), rewards


def test_reset_is_bit_identical_to_a_fresh_environment(native_fmu: Path) -> None:
    actions = np.random.default_rng(5).uniform(-0.3, 0.3, (60, 2))
    random = {"m_B": {"distribution": "normal", "mean": 15.0, "std": 1.0}}
    fresh = TwipBalanceEnv(fmu=native_fmu, randomize=random)
    used = TwipBalanceEnv(fmu=native_fmu, randomize=random)
    try:
        expected = _rollout(fresh, 7, actions)
        _rollout(used, 3, actions[:30])
        other = _rollout(used, 3, actions)
        again = _rollout(used, 7, actions)
        assert np.array_equal(again[0], expected[0]) and again[1] == expected[1]
        assert not np.array_equal(other[0][0], expected[0][0])  # the seed matters
        # Three episodes on one instance: reset never re-instantiates.
        assert used.plant.instantiations == 1 and used.plant.resets == 2
    finally:
        fresh.close()
        used.close()


def test_native_and_python_fmu_give_the_same_numbers(native_fmu: Path, fmu_path: Path) -> None:
    trajectories = []
    for fmu in (native_fmu, fmu_path):
        env = TwipBalanceEnv(fmu=fmu, episode_time=2.0)
        trajectories.append(run_episode(env, LqrPolicy(env), seed=11)[3])
        env.close()
    assert trajectories[0].shape == trajectories[1].shape == (201, 6)
    # Measured: 1.7e-10 at most (seed 11); the solver tolerance is 1e-10 relative.
    np.testing.assert_allclose(trajectories[0], trajectories[1], rtol=0, atol=1e-8)


def test_trajectory_equals_the_cosimulation_master(fmu_path: Path, controller_fmu: Path) -> None:
    from twip_fmu.control.lqr import design_lqr
    from twip_fmu.simulate.cosim import cosimulate

    start = {"phi": 0.3, "x_dot": 0.2}
    # A torque limit that is a power of two: every torque is then tau_max * a exactly for the
    # action a = tau / tau_max, and the comparison can be bit for bit.
    tau_max = 16.0
    master = cosimulate(
        fmu_path,
        controller_fmu,
        stop_time=3.0,
        step=H,
        plant_starts=start,
        controller_starts=design_lqr(tau_max=tau_max).fmu_start_values(),
    ).result
    states = np.column_stack(
        [master[n] for n in ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")]
    )
    env = TwipBalanceEnv(fmu=fmu_path, episode_time=3.0, tau_max=tau_max)
    try:
        # The master's torques as actions: the same inputs, the same trajectory.
        obs, _ = env.reset(options={"start": start})
        replay = [obs]
        for tau_L, tau_R in zip(master["tau_L"][:-1], master["tau_R"][:-1], strict=True):
            replay.append(env.step(np.array([tau_L, tau_R]) / tau_max)[0])
        assert np.array_equal(np.array(replay), states)
        # The LQR policy with the controller FMU's delay computes those torques itself.
        policy = LqrPolicy(env)
        _, steps, fell, observed = run_episode(env, policy, options={"start": start})
        assert steps == 300 and not fell
        assert np.array_equal(observed, states)
    finally:
        env.close()
    assert abs(states[-1, 2]) < 2e-3  # the loop really balanced: not a trivial comparison
    assert np.any(master["saturated"])  # and it went through the saturation


def test_lqr_balances_every_episode_within_its_recovery_limit(
    native_fmu: Path, fmu_path: Path, controller_fmu: Path
) -> None:
    from twip_fmu.control.lqr import design_lqr
    from twip_fmu.simulate.cosim import ClosedLoop, largest_recoverable_tilt

    with ClosedLoop(fmu_path, controller_fmu) as loop:
        limit = largest_recoverable_tilt(
            loop, design_lqr(), step=H, tolerance=0.01, bracket=(0.3, 1.2)
        )
    env = TwipBalanceEnv(fmu=native_fmu, phi_range=0.95 * limit.recovers, speed_range=0.0)
    try:
        policy = LqrPolicy(env)
        results = [run_episode(env, policy, seed=s) for s in range(8)]
        assert not any(fell for _, _, fell, _ in results)
        assert all(steps == env.steps for _, steps, _, _ in results)
        assert max(abs(r[3][0, 2]) for r in results) > 0.5 * limit.recovers  # real leans
        assert all(abs(r[3][-1, 2]) < 0.01 for r in results)  # upright at the end
        # Beyond the limit the same policy falls, as the co-simulation says.
        *_, fell, _ = run_episode(
            env, policy, options={"start": {"phi": limit.fails + 0.02, "x_dot": 0.0}}
        )
        assert fell
    finally:
        env.close()


def test_do_nothing_falls_when_the_plant_predicts(balance: TwipBalanceEnv) -> None:
    from scipy.integrate import solve_ivp

    from twip_fmu.model.physics import TABLE1, Coefficients, derivatives

    k = Coefficients.of(TABLE1)

    def ground(_t: float, y: np.ndarray) -> float:
        return math.pi / 2 - abs(y[2])

    ground.terminal = True  # type: ignore[attr-defined]
    y0 = [0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0, 0.0]
    fall = solve_ivp(
        lambda _t, y: derivatives(k, tuple(y), 0.0, 0.0),
        (0.0, 5.0),
        y0,
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
        events=ground,
    ).t_events[0][0]
    _, steps, fell, observed = run_episode(
        balance, ZeroPolicy(), options={"start": {"phi": 1e-4, "x_dot": 0.0}}
    )
    assert fell
    # The first observation at or after the fall: t_(steps - 1) < fall <= t_steps.
    assert (steps - 1) * H < fall <= steps * H + 1e-9
    assert abs(observed[-1, 2]) == pytest.approx(math.pi / 2)


def test_domain_randomisation_from_ssv_and_sweep_spec(native_fmu: Path) -> None:
    ssv = ROOT / "scenarios" / "params" / "heavy_payload.ssv"
    spec = ROOT / "scenarios" / "sweeps" / "tilt_monte_carlo.toml"
    from twip_fmu.io.ssv import read_ssv

    nominal = read_ssv(ssv)
    env = TwipBalanceEnv(fmu=native_fmu, parameters=ssv, randomize=spec)
    try:
        randomised = set(env.randomization.random)
        assert randomised == {"m_B", "d", "R"}
        draws = []
        for seed in (1, 2, 1):
            _, _, _, observed = run_episode(env, ZeroPolicy(), seed=seed)
            draws.append((dict(env.episode_parameters), observed))
        assert draws[0][0] == draws[2][0] and np.array_equal(draws[0][1], draws[2][1])
        assert all(draws[0][0][n] != draws[1][0][n] for n in randomised)
        for name in set(nominal) - randomised:
            assert draws[1][0][name] == nominal[name]
        # The FMU runs the drawn robot: the same start with the other robot moves otherwise.
        after = []
        for seed in (1, 2):
            first, _ = env.reset(seed=seed, options={"start": {"phi": 0.1, "x_dot": 0.0}})
            after.append((first, env.step(np.zeros(2))[0]))
        assert np.array_equal(after[0][0], after[1][0])
        assert not np.array_equal(after[0][1], after[1][1])
    finally:
        env.close()


def test_randomisation_errors_name_the_problem() -> None:
    states = ROOT / "scenarios" / "sweeps" / "recovery_monte_carlo.toml"  # randomises phi
    with pytest.raises(RandomizationError, match="'phi'"):
        Randomization.load(random=states)
    with pytest.raises(RandomizationError, match="std must be > 0"):
        Randomization.load(random={"m_B": {"distribution": "normal", "mean": 15.0, "std": 0}})
    impossible = Randomization.load(
        random={"d": {"distribution": "normal", "mean": 1e-3, "std": 10.0}}
    )
    rng = np.random.default_rng(0)
    assert all(impossible.draw(rng)["d"] > 0 for _ in range(20))  # truncated to the range


def test_user_errors(balance: TwipBalanceEnv, native_fmu: Path) -> None:
    with pytest.raises(ValueError, match="'phi_dott'"):
        balance.reset(options={"start": {"phi_dott": 0.1}})
    with pytest.raises(ValueError, match=r"phi = 2\.0"):
        balance.reset(options={"start": {"phi": 2.0}})
    balance.reset(seed=0)
    with pytest.raises(ValueError, match="two finite numbers"):
        balance.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="backend = 'c'"):
        TwipBalanceEnv(backend="c")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="integer multiple"):
        TwipBalanceEnv(fmu=native_fmu, control_period=0.003, episode_time=1.0)
    with pytest.raises(FileNotFoundError, match=r"no_such\.fmu"):
        TwipBalanceEnv(fmu="no_such.fmu")


def test_drive_commands_change_and_lqr_follows_them(native_fmu: Path) -> None:
    env = TwipDriveEnv(fmu=native_fmu, command_period=3.0, episode_time=9.0)
    try:
        total, steps, fell, observed = run_episode(env, LqrPolicy(env), seed=4)
        commands = {tuple(row) for row in observed[:, 5:]}
        assert len(commands) == 3 and not fell and steps == 900
        # Speed error at the end of each command, when the loop has settled on it.
        ends = observed[np.arange(299, 900, 300)]
        assert np.all(np.abs(ends[:, 2] - ends[:, 5]) < 0.05)
        assert total > 0.8 * steps
    finally:
        env.close()


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vectorised(vector: str, native_fmu: Path) -> None:
    from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

    def make() -> gymnasium.Env:
        return gymnasium.make("TwipBalance-v0", fmu=native_fmu)

    cls = SyncVectorEnv if vector == "sync" else AsyncVectorEnv
    envs = cls([make, make])
    single = make()
    try:
        obs, _ = envs.reset(seed=[21, 22])
        expected = [single.reset(seed=s)[0] for s in (22,)]
        assert np.array_equal(obs[1], expected[0])
        actions = np.zeros((2, 2))
        for _ in range(20):
            obs, rewards, *_ = envs.step(actions)
        reference = [single.step(np.zeros(2))[0] for _ in range(20)][-1]
        assert np.array_equal(obs[1], reference) and rewards.shape == (2,)
    finally:
        envs.close()
        single.close()


def test_train_sb3_example_smoke_run(native_fmu: Path) -> None:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError as error:
        raise AssertionError(
            "the example needs stable-baselines3: .venv/bin/pip install "
            "stable-baselines3 (the sb3 extra)"
        ) from error
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "train_sb3.py"),
            "--timesteps",
            "2048",
            "--episodes",
            "2",
            "--fmu",
            str(native_fmu),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    lqr = [line for line in lines if line.startswith("LQR baseline")]
    assert lqr and "fell 0" in lqr[0]
    assert any(line.startswith("PPO after 2048 steps: mean return") for line in lines)
