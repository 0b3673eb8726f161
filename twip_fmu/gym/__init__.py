"""Gymnasium environments on the TWIP plant FMU (docs/gym.md).

Importing this package registers ``TwipBalance-v0`` and ``TwipDrive-v0``; ``gymnasium.make``
also finds them as ``"twip_fmu.gym:TwipBalance-v0"`` without an import. Needs the ``gym`` extra
(gymnasium).
"""

from __future__ import annotations

try:
    from gymnasium.envs.registration import register, registry
except ImportError as error:  # the message says which extra provides it
    raise ImportError(
        "twip_fmu.gym needs gymnasium: pip install 'twip-fmu[gym]' (or pip install gymnasium)"
    ) from error

from twip_fmu.gym.envs import TwipBalanceEnv, TwipDriveEnv, TwipEnv
from twip_fmu.gym.policies import LqrPolicy, ZeroPolicy

ENVIRONMENTS = {
    "TwipBalance-v0": "twip_fmu.gym.envs:TwipBalanceEnv",
    "TwipDrive-v0": "twip_fmu.gym.envs:TwipDriveEnv",
}

for _id, _entry_point in ENVIRONMENTS.items():
    if _id not in registry:
        # No max_episode_steps: the episode length follows the control period, so the
        # environments truncate themselves (TwipEnv.step).
        register(id=_id, entry_point=_entry_point)

__all__ = ["ENVIRONMENTS", "LqrPolicy", "TwipBalanceEnv", "TwipDriveEnv", "TwipEnv", "ZeroPolicy"]
