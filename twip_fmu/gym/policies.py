"""Baseline policies: the project's LQR controller, and doing nothing.

``LqrPolicy`` runs the controller FMU's law (``twip_fmu.fmu.controller.wheel_torques``, its
saturation included) with the gains of ``twip_fmu.control.lqr.design_lqr`` for the environment's
nominal robot and torque limit. With ``delay=True`` (the default) it also has the controller
FMU's one step of delay: the action at ``t_k`` is the command computed from the observation at
``t_(k-1)`` (at ``t_0``, from the first observation), exactly the loop that
``twip_fmu.simulate.cosim``'s master runs with ``TWIP_LQR.fmu``, so the two trajectories can be
compared
step for step. ``delay=False`` acts on the current observation.

Balance uses the position design (``x_ref = 0``: back to the start); Drive the speed design,
with ``v_ref`` the speed command and ``psi_dot - r_ref``, ``psi - psi_cmd`` as the yaw errors.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twip_fmu.control.lqr import LqrDesign, design_lqr
from twip_fmu.fmu.controller import Law, wheel_torques
from twip_fmu.gym.envs import TwipDriveEnv, TwipEnv


class LqrPolicy:
    """``action = policy(obs)``, after ``policy.reset(first_obs)`` at each episode's start."""

    def __init__(self, env: Any, *, delay: bool = True, design: LqrDesign | None = None) -> None:
        base = env.unwrapped
        if not isinstance(base, TwipEnv):
            raise TypeError(f"env = {env!r}; valid: a TwipBalance-v0 or TwipDrive-v0 environment")
        self._drive = isinstance(base, TwipDriveEnv)
        self.design = design or design_lqr(
            base.nominal_parameters(),
            mode="speed" if self._drive else "position",
            tau_max=base.tau_max,
        )
        self.law = Law(**self.design.gains, tau_max=base.tau_max, track_speed=self._drive)
        self.tau_max = base.tau_max
        self.delay = delay
        self._pending: np.ndarray | None = None

    def command(self, obs: np.ndarray) -> np.ndarray:
        """The law's action for ``obs``, with no delay."""
        if self._drive:
            psi_error, phi, x_dot, psi_dot, phi_dot, v_ref, r_ref = (float(v) for v in obs)
            measured: tuple[float, ...] = (0.0, psi_error, phi, x_dot, psi_dot - r_ref, phi_dot)
            references = (0.0, v_ref, 0.0)
        else:
            measured = tuple(float(v) for v in obs)
            references = (0.0, 0.0, 0.0)
        tau_L, tau_R, _ = wheel_torques(self.law, measured, references)
        return np.array([tau_L / self.tau_max, tau_R / self.tau_max])

    def reset(self, obs: np.ndarray) -> None:
        self._pending = self.command(obs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if not self.delay:
            return self.command(obs)
        if self._pending is None:
            raise RuntimeError(
                "LqrPolicy with delay: call reset(first_obs) at each episode's start"
            )
        action, self._pending = self._pending, self.command(obs)
        return action


class ZeroPolicy:
    """No torque at all: the plant falls as it would on its own."""

    def reset(self, obs: np.ndarray) -> None:
        del obs

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        del obs
        return np.zeros(2)


def run_episode(
    env: Any,
    policy: LqrPolicy | ZeroPolicy,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
) -> tuple[float, int, bool, np.ndarray]:
    """One episode: ``(return, steps, terminated, observations)`` (the first included)."""
    obs, _ = env.reset(seed=seed, options=options)
    policy.reset(obs)
    observations = [obs]
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        observations.append(obs)
        total += float(reward)
        steps += 1
        if terminated or truncated:
            return total, steps, bool(terminated), np.array(observations)
