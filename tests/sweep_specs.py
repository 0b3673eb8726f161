"""The sweep tests' spec files: one writer for the TOML header every test spec starts with."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from twip_fmu.simulate.scenario import SCENARIO_DIR

#: The shipped tilt scenario, as a spec names it.
TILT = (SCENARIO_DIR / "positive_tilt.toml").as_posix()


def write_spec(
    tmp_path: Path,
    body: str,
    *,
    name: str,
    stop_time: float,
    step: float,
    metrics: Sequence[str],
    scenario: str = TILT,
    runner: str | None = None,
) -> Path:
    """The spec ``tmp_path/<name>.toml``: ``scenario`` (run by ``runner``, if given) from 0 to
    ``stop_time`` at ``step``, recording ``metrics``, then ``body`` (the grid and the rest)."""
    runs_by = "" if runner is None else f'runner = "{runner}"\n'
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'scenario = "{scenario}"\n{runs_by}stop_time = {stop_time}\nstep = {step}\n'
        f"metrics = {list(metrics)!r}\n{body}",
        encoding="utf-8",
    )
    return path
