"""Gymnasium environments on the plant FMU: ``TwipBalance-v0`` and ``TwipDrive-v0``.

Step contract (both environments)
---------------------------------
The control period ``h`` (option ``control_period``, default 0.01 s) is the FMU's communication
step; the FMU integrates inside it with its own solver. ``step(a)`` at ``t_k = k h`` holds the
wheel torques ``(tau_L, tau_R) = tau_max * clip(a, -1, 1)`` over ``[t_k, t_k + h]`` (``a`` in
``[-1, 1]^2``, the torque limit ``tau_max`` per wheel, default 15 N.m) and returns the
observation at ``t_k + h``. ``terminated`` is the plant's ``fallen`` output (the body has reached
the ground, ``|phi| = pi/2``); ``truncated`` is the end of the episode, ``episode_time`` (an
integer multiple of ``h``).

``reset`` does not re-extract or re-instantiate the FMU: it calls ``fmi2Reset`` and initializes
the one instance again with the episode's start values. Every random draw of an episode (the
robot's parameters, the start states, the commands) comes from ``self.np_random`` in that
order, so ``reset(seed=s)`` gives the same episode as a fresh environment with the same seed.
``options`` of ``reset``: ``{"start": {state: value}, "parameters": {name: value}}`` replace the
drawn values for that episode (names of ``twip_fmu.model.variables``).

Backends: the native FMU (``backend="native"``, the default: built once into a cache folder,
``plant.default_fmu``), the Python FMU (``backend="python"``), or any plant FMU file
(``fmu=...``). The two FMUs give the same numbers to about 1e-13 (docs/native.md).

Domain randomisation: ``parameters`` (an ``.ssv`` file, the nominal robot) and ``randomize``
(a ``[random]`` table in the sweep specs' format, or a TOML file with one): see
``twip_fmu.gym.randomize``.

Rewards are per step, in ``[0, 1]`` while the robot is up; each is written with its task.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from twip_fmu.analysis.linearize import parameters_from
from twip_fmu.gym.plant import MEASURED, Backend, FmuPlant, default_fmu
from twip_fmu.gym.randomize import Randomization
from twip_fmu.model.controller_variables import DEFAULT_TAU_MAX
from twip_fmu.model.physics import Parameters
from twip_fmu.model.variables import BY_NAME, PARAMETERS, STATES
from twip_fmu.simulate.cosim import built_parameters
from twip_fmu.simulate.timegrid import grid_steps

Observation = np.ndarray
Action = np.ndarray
_PARAMETER_NAMES = frozenset(v.name for v in PARAMETERS)
#: States an episode may start from (X, Y are the ground position, always 0 at the start).
_START_NAMES = frozenset(v.name for v in STATES) - {"X", "Y"}
_HALF_PI = math.pi / 2


class TwipEnv(gymnasium.Env[Observation, Action]):
    """What both tasks share: the FMU, the action, the episode clock, randomisation."""

    # A class variable (ruff RUF012); gymnasium.Env annotates it as an instance variable.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}  # type: ignore[misc]
    action_space: spaces.Box
    observation_space: spaces.Box

    def __init__(
        self,
        *,
        backend: Backend = "native",
        fmu: str | Path | None = None,
        control_period: float = 0.01,
        episode_time: float = 5.0,
        tau_max: float = DEFAULT_TAU_MAX,
        parameters: str | Path | None = None,
        randomize: str | Path | Mapping[str, object] | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}; valid: None (no rendering)")
        if not (math.isfinite(tau_max) and tau_max > 0):
            raise ValueError(f"tau_max = {tau_max!r}; valid: a finite torque > 0 N.m")
        self.steps = grid_steps(episode_time, control_period)
        self.control_period = float(control_period)
        self.episode_time = float(episode_time)
        self.tau_max = float(tau_max)
        self.randomization = Randomization.load(parameters, randomize)
        self.plant = FmuPlant(fmu if fmu is not None else default_fmu(backend))
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self._k = 0
        self._state = [0.0] * 6
        self._done = True
        #: The episode's parameter values set on the FMU (drawn or given), by name.
        self.episode_parameters: dict[str, float] = {}

    # -- what a task defines -------------------------------------------------------------------

    def _draw_start(self) -> dict[str, float]:
        raise NotImplementedError

    def _begin_task(self) -> None:
        """Called after the FMU is initialized: draw the task's commands."""

    def _observe(self) -> Observation:
        raise NotImplementedError

    def _reward(self, action: np.ndarray) -> float:
        raise NotImplementedError

    # -- Gymnasium -----------------------------------------------------------------------------

    def nominal_parameters(self) -> Parameters:
        """The robot without randomisation: the FMU's build, then the ``parameters`` file."""
        return parameters_from(self.randomization.nominal, built_parameters(self.plant.md))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        given = _options(options)
        self.episode_parameters = {
            **self.randomization.draw(self.np_random),
            **given.get("parameters", {}),
        }
        start = {**self._draw_start(), **given.get("start", {})}
        self._state, fallen = self.plant.begin({**self.episode_parameters, **start})
        self._k = 0
        self._done = fallen
        self._begin_task()
        return self._observe(), self._info(fallen)

    def step(self, action: Action) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("step() after the episode ended; call reset() first")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"action = {action!r}; valid: two finite numbers in [-1, 1] "
                "(tau_L, tau_R as fractions of tau_max)"
            )
        a = np.clip(a, -1.0, 1.0)
        self._state, fallen = self.plant.advance(
            self._k, self.control_period, self.tau_max * float(a[0]), self.tau_max * float(a[1])
        )
        self._k += 1
        self._advance_task()
        truncated = self._k >= self.steps and not fallen
        self._done = fallen or truncated
        return self._observe(), self._reward(a), fallen, truncated, self._info(fallen)

    def _advance_task(self) -> None:
        """Called after each step, ``self._k`` already the new step index."""

    @property
    def time(self) -> float:
        """``t_k = k h``, the time of the last observation [s]."""
        return self._k * self.control_period

    @property
    def states(self) -> dict[str, float]:
        """The plant's states at the last observation, by name (``physics.STATE_NAMES``)."""
        return dict(zip(MEASURED, self._state, strict=True))

    def _info(self, fallen: bool) -> dict[str, Any]:
        return {"time": self.time, "fallen": fallen}

    def close(self) -> None:
        self.plant.close()
        super().close()


def _options(options: Mapping[str, Any] | None) -> dict[str, dict[str, float]]:
    """``reset``'s options, checked: names, finiteness and the variables' ranges."""
    known = {"start": _START_NAMES, "parameters": _PARAMETER_NAMES}
    result: dict[str, dict[str, float]] = {}
    for key, values in (options or {}).items():
        if key not in known:
            raise ValueError(f"reset options: {key!r}; valid keys: start, parameters")
        if not isinstance(values, Mapping):
            raise ValueError(
                f"reset options[{key!r}] = {values!r}; valid: a mapping of names to numbers"
            )
        checked: dict[str, float] = {}
        for name, value in values.items():
            if name not in known[key]:
                raise ValueError(
                    f"reset options[{key!r}]: {name!r}; valid: {', '.join(sorted(known[key]))}"
                )
            if (why := BY_NAME[name].check(float(value))) is not None:
                raise ValueError(f"reset options[{key!r}]: {why}")
            checked[name] = float(value)
        result[key] = checked
    return result


def _uniform(rng: np.random.Generator, half_width: float) -> float:
    return float(rng.uniform(-half_width, half_width)) if half_width > 0 else 0.0


def _check_range(name: str, value: float, limit: float | None = None) -> float:
    if not (math.isfinite(value) and value >= 0 and (limit is None or value < limit)):
        bound = f" and < {limit:g}" if limit is not None else ""
        raise ValueError(f"{name} = {value!r}; valid: a half-width >= 0{bound}")
    return float(value)


class TwipBalanceEnv(TwipEnv):
    """``TwipBalance-v0``: keep the body up and near where it started.

    Start: at rest except ``phi ~ U(-phi_range, phi_range)`` [rad] (default 0.2) and
    ``x_dot ~ U(-speed_range, speed_range)`` [m/s] (default 0.5), ``x = psi = 0``.

    Observation: the states ``(x, psi, phi, x_dot, psi_dot, phi_dot)`` (float64, SI units).

    Reward per step, from the state after it and the action ``a``::

        1 - 0.5 (phi / (pi/2))^2 - 0.3 min(1, (x / 1 m)^2) - 0.2 (a_L^2 + a_R^2) / 2

    so an episode that stays up scores at most ``episode_time / h`` (500 at the defaults).
    """

    observation_space = spaces.Box(
        low=np.array([-np.inf, -np.inf, -_HALF_PI, -np.inf, -np.inf, -np.inf]),
        high=np.array([np.inf, np.inf, _HALF_PI, np.inf, np.inf, np.inf]),
        dtype=np.float64,
    )

    def __init__(self, *, phi_range: float = 0.2, speed_range: float = 0.5, **common: Any) -> None:
        self.phi_range = _check_range("phi_range", phi_range, _HALF_PI)
        self.speed_range = _check_range("speed_range", speed_range)
        super().__init__(**common)

    def _draw_start(self) -> dict[str, float]:
        return {
            "phi": _uniform(self.np_random, self.phi_range),
            "x_dot": _uniform(self.np_random, self.speed_range),
        }

    def _observe(self) -> Observation:
        return np.array(self._state, dtype=np.float64)

    def _reward(self, action: np.ndarray) -> float:
        x, _, phi = self._state[:3]
        return float(
            1.0 - 0.5 * (phi / _HALF_PI) ** 2 - 0.3 * min(1.0, x * x) - 0.1 * float(action @ action)
        )


class TwipDriveEnv(TwipEnv):
    """``TwipDrive-v0``: follow a forward-speed and yaw-rate command that changes during the
    episode.

    Commands: ``(v_ref, r_ref)`` drawn from ``U(-speed_command, speed_command)`` [m/s] (default
    0.5) and ``U(-yaw_rate_command, yaw_rate_command)`` [rad/s] (default 0.5) at ``t = 0`` and
    every ``command_period`` (default 2 s, an integer multiple of ``h``); held in between. The
    start is upright at rest. Default episode: 10 s.

    Observation (float64): ``(psi - psi_cmd, phi, x_dot, psi_dot, phi_dot, v_ref, r_ref)``,
    ``psi_cmd`` the integral of ``r_ref`` (the heading the command asks for, 0 at the start),
    and the command that holds over the next step.

    Reward per step::

        1 - 0.4 min(1, ((x_dot - v_ref) / 0.5 m/s)^2)
          - 0.2 min(1, ((psi_dot - r_ref) / 0.5 rad/s)^2)
          - 0.2 (phi / (pi/2))^2 - 0.2 (a_L^2 + a_R^2) / 2
    """

    observation_space = spaces.Box(
        low=np.array([-np.inf, -_HALF_PI, -np.inf, -np.inf, -np.inf, -np.inf, -np.inf]),
        high=np.array([np.inf, _HALF_PI, np.inf, np.inf, np.inf, np.inf, np.inf]),
        dtype=np.float64,
    )

    def __init__(
        self,
        *,
        speed_command: float = 0.5,
        yaw_rate_command: float = 0.5,
        command_period: float = 2.0,
        episode_time: float = 10.0,
        **common: Any,
    ) -> None:
        self.speed_command = _check_range("speed_command", speed_command)
        self.yaw_rate_command = _check_range("yaw_rate_command", yaw_rate_command)
        super().__init__(episode_time=episode_time, **common)
        self.command_steps = grid_steps(command_period, self.control_period)
        self.command_period = float(command_period)
        self.command = (0.0, 0.0)
        self._reward_command = self.command
        self._psi_cmd = 0.0

    def _draw_start(self) -> dict[str, float]:
        return {}

    def _new_command(self) -> None:
        self.command = (
            _uniform(self.np_random, self.speed_command),
            _uniform(self.np_random, self.yaw_rate_command),
        )

    def _begin_task(self) -> None:
        self._psi_cmd = 0.0
        self._new_command()

    def _advance_task(self) -> None:
        # The heading asked for moves with the yaw-rate command that held over the last step.
        self._psi_cmd += self.command[1] * self.control_period
        if self._k % self.command_steps == 0 and self._k < self.steps:
            self._new_command()

    def _observe(self) -> Observation:
        _, psi, phi, x_dot, psi_dot, phi_dot = self._state
        return np.array(
            [psi - self._psi_cmd, phi, x_dot, psi_dot, phi_dot, *self.command], dtype=np.float64
        )

    def _reward(self, action: np.ndarray) -> float:
        _, _, phi, x_dot, psi_dot, _ = self._state
        v_ref, r_ref = self._reward_command
        return float(
            1.0
            - 0.4 * min(1.0, ((x_dot - v_ref) / 0.5) ** 2)
            - 0.2 * min(1.0, ((psi_dot - r_ref) / 0.5) ** 2)
            - 0.2 * (phi / _HALF_PI) ** 2
            - 0.1 * float(action @ action)
        )

    def step(self, action: Action) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        # The reward judges the step against the command that held over it, not the next one.
        self._reward_command = self.command
        return super().step(action)
