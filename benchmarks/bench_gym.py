"""Environment steps per second and reset cost of TwipBalance-v0, against do-nothing twins.

    .venv/bin/python benchmarks/bench_gym.py [--steps N] [--out DIR]

Every figure goes through ``gymnasium.make`` (its checker and order wrappers included) with the
same zero action, 10 ms control period and episodes of 500 steps:

* single environment, the native FMU, the Python FMU, and the native do-nothing FMU
  (``TWIP_native_floor``: the same variables and calls, an empty ``doStep``), whose figure is
  the cost of Gymnasium, fmpy and this package without the physics;
* ``AsyncVectorEnv`` of 2 processes on the native FMU (environment steps: 2 per vector step);
* ``reset()`` (``fmi2Reset`` and a new initialization) against what a reset would cost if it
  extracted and instantiated the FMU again, as fmugym does (a new ``FmuPlant``).

FMUs are built into a temporary folder (``--out`` to keep them).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from time import perf_counter

import gymnasium
import numpy as np

from twip_fmu.gym.plant import FmuPlant
from twip_fmu.gym.policies import ZeroPolicy  # importing twip_fmu.gym registers the envs


def steps_per_second(make: Callable[[], gymnasium.Env], steps: int) -> float:
    env = make()
    action = ZeroPolicy()(np.zeros(6))
    env.reset(seed=0)
    start = perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = perf_counter() - start
    env.close()
    return steps / elapsed


def vector_steps_per_second(make: Callable[[], gymnasium.Env], steps: int) -> float:
    envs = gymnasium.vector.AsyncVectorEnv([make, make])
    envs.reset(seed=0)
    actions = np.zeros((2, 2))
    start = perf_counter()
    for _ in range(steps // 2):
        envs.step(actions)  # autoreset at episode ends, as vector environments do
    elapsed = perf_counter() - start
    envs.close()
    return 2 * (steps // 2) / elapsed


def reset_cost(make: Callable[[], gymnasium.Env], fmu: Path, repeats: int) -> tuple[float, float]:
    """Seconds per ``reset()``, and per new instance (extract, instantiate, initialize)."""
    env = make()
    env.reset(seed=0)
    start = perf_counter()
    for i in range(repeats):
        env.reset(seed=i)
    per_reset = (perf_counter() - start) / repeats
    env.close()
    start = perf_counter()
    for _ in range(repeats):
        plant = FmuPlant(fmu)
        plant.begin({"phi": 0.1})
        plant.close()
    return per_reset, (perf_counter() - start) / repeats


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per figure")
    parser.add_argument("--resets", type=int, default=200, help="resets per figure")
    parser.add_argument(
        "--out", type=Path, help="build the FMUs here (default: a temporary folder)"
    )
    args = parser.parse_args(argv)
    if args.steps < 2 or args.resets < 1:
        parser.error("--steps must be >= 2 and --resets >= 1")
    from twip_fmu.build.fmu import build_fmu
    from twip_fmu.build.native.build import build_native_fmu

    with tempfile.TemporaryDirectory(prefix="bench_gym_") as tmp:
        out = args.out or Path(tmp)
        fmus = {
            "native": build_native_fmu(out / "TWIP_native.fmu", win64=False),
            "python": build_fmu(out / "TWIP.fmu"),
            "native do-nothing": build_native_fmu(
                out / "TWIP_native_floor.fmu", do_nothing=True, win64=False
            ),
        }

        def maker(fmu: Path) -> Callable[[], gymnasium.Env]:
            return lambda: gymnasium.make("TwipBalance-v0", fmu=fmu)

        print(f"TwipBalance-v0, zero action, h = 10 ms, {args.steps} steps a figure")
        print("| environment | steps/s | us/step |")
        print("|---|---:|---:|")
        for name, fmu in fmus.items():
            rate = steps_per_second(maker(fmu), args.steps)
            print(f"| {name}, single | {rate:,.0f} | {1e6 / rate:.1f} |")
        rate = vector_steps_per_second(maker(fmus["native"]), args.steps)
        print(f"| native, AsyncVectorEnv x 2 processes | {rate:,.0f} | {1e6 / rate:.1f} |")
        print()
        print(f"reset, {args.resets} a figure")
        print("| FMU | reset() us | new instance us | ratio |")
        print("|---|---:|---:|---:|")
        for name in ("native", "python"):
            reset, fresh = reset_cost(maker(fmus[name]), fmus[name], args.resets)
            print(f"| {name} | {reset * 1e6:.0f} | {fresh * 1e6:.0f} | {fresh / reset:.0f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
