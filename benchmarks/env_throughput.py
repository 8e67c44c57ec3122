"""Environment throughput: controlgym's single env vs dtpolicy's batched simulators, side by side.

For each of the paper's five tasks (he1, ac4, cm3, CDR, Burgers; settings as in the paper) this measures steps/s
of one controlgym env and of ``dtpolicy.envs.batched`` at several batch sizes (row-steps/s: N rows x steps), with
random Gaussian actions, episode resets included (a reset every ``n_steps``). Batch rows cycle through 8
different parameter sets (perturbed A/B2, different nu/c/zeta/phi), as when a collection batch mixes tasks.
The controlgym baseline is measured before and after the batched runs and the faster of the two is used, so drift
in machine load does not favour the batched side. Single process; BLAS is limited to one thread unless
OPENBLAS_NUM_THREADS / OMP_NUM_THREADS / MKL_NUM_THREADS are already set.

Usage::

    python benchmarks/env_throughput.py            # ~1.5 s per measurement, batch sizes 1 16 64 256
    python benchmarks/env_throughput.py --quick    # ~0.3 s per measurement
    python benchmarks/env_throughput.py --tasks burgers cdr --batch-sizes 64 256 1024
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from dtpolicy.envs.batched import BatchedControlEnv, make_batched  # noqa: E402

L = 1.0
X64 = np.linspace(0, L - L / 64, 64)
PDE_COMMON = {"n_state": 64, "n_action": 5, "n_observation": 10, "process_noise_cov": 0.0, "sensor_noise_cov": 0.25}
LINEAR_TS = {"he1": 0.05, "ac4": 0.05, "cm3": 0.25}
N_VARIANTS = 8


def _controlgym() -> Any:
    with warnings.catch_warnings():  # controlgym installs a process-wide "error" filter on import
        import controlgym
    return controlgym


def task_kwargs(task: str) -> dict[str, Any]:
    """controlgym constructor kwargs of the paper's settings for ``task``."""
    if task in LINEAR_TS:
        return {"n_steps": 50, "sample_time": LINEAR_TS[task], "noise_cov": 0.01}
    if task == "cdr":
        target = 0.5 - 0.5 / np.cosh(20 * X64 - 10 * L)
        return {**PDE_COMMON, "n_steps": 100, "sample_time": 0.1, "target_state": target}
    if task == "burgers":
        return {**PDE_COMMON, "n_steps": 100, "sample_time": 0.05, "target_state": -0.1 * np.cos(2 * np.pi * X64)}
    raise ValueError(task)


def env_id(task: str) -> str:
    return "convection_diffusion_reaction" if task == "cdr" else task


def row_variants(task: str, nominal: Any) -> list[dict[str, Any]]:
    """``N_VARIANTS`` parameter sets of the task's family (perturbed systems / PDE coefficients)."""
    rng = np.random.default_rng(0)
    out: list[dict[str, Any]] = []
    for i in range(N_VARIANTS):
        if task in LINEAR_TS:
            dA = rng.standard_normal(nominal.A.shape)
            dB = rng.standard_normal(nominal.B2.shape)
            out.append({"A": nominal.A + 0.05 * dA / np.linalg.norm(dA),
                        "B2": nominal.B2 + 0.05 * dB / np.linalg.norm(dB)})  # fmt: skip
        elif task == "cdr":
            out.append({"diffusivity_constant": 0.005 * (1 + i % 4), "convective_velocity": 0.1 + 0.05 * (i % 3),
                        "reaction_constant": 0.1 * (i % 3), "control_sup_width": (0.08, 0.1, 0.14)[i % 3]})  # fmt: skip
        else:
            out.append({"diffusivity_constant": (0.001, 0.01, 0.02, 0.05)[i % 4],
                        "control_sup_width": (0.08, 0.1, 0.14)[i % 3]})  # fmt: skip
    return out


def timed(run: Callable[[], int], min_time: float) -> float:
    """Calls ``run`` (returning the number of row-steps it made) until ``min_time`` has passed -> steps/s."""
    steps, start = 0, time.perf_counter()
    while True:
        steps += run()
        elapsed = time.perf_counter() - start
        if elapsed >= min_time:
            return steps / elapsed


def single_env_rate(task: str, min_time: float) -> float:
    """Steps/s of one controlgym env (random actions, reset every n_steps)."""
    cg = _controlgym()
    kwargs = task_kwargs(task)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = cg.make(env_id(task), **kwargs)
    rng = np.random.default_rng(1)
    actions = rng.standard_normal((kwargs["n_steps"], env.n_action))
    chunk = min(kwargs["n_steps"], 10)
    state = {"t": kwargs["n_steps"]}

    def run() -> int:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # what controlgym's PDE integrator expects
            for _ in range(chunk):
                if state["t"] >= kwargs["n_steps"]:
                    env.reset()
                    state["t"] = 0
                env.step(actions[state["t"]])
                state["t"] += 1
        return chunk

    return timed(run, min_time)


def batched_env(task: str, n: int) -> BatchedControlEnv:
    kwargs = task_kwargs(task)
    if task in LINEAR_TS:
        cg = _controlgym()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            nominal = cg.make(task, **kwargs)
    else:
        nominal = None
    variants = row_variants(task, nominal)
    return make_batched(env_id(task), [variants[i % N_VARIANTS] for i in range(n)], **kwargs, seed=0)


def batched_rate(task: str, n: int, min_time: float) -> float:
    """Row-steps/s of the batched simulator with ``n`` rows (random actions, reset every n_steps)."""
    env = batched_env(task, n)
    rng = np.random.default_rng(1)
    actions = rng.standard_normal((env.n_steps, n, env.n_action))
    chunk = min(env.n_steps, 10)
    state = {"t": env.n_steps}

    def run() -> int:
        for _ in range(chunk):
            if state["t"] >= env.n_steps:
                env.reset()
                state["t"] = 0
            env.step(actions[state["t"]])
            state["t"] += 1
        return chunk * n

    return timed(run, min_time)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short measurements (~0.3 s each)")
    parser.add_argument("--tasks", nargs="+", default=["he1", "ac4", "cm3", "cdr", "burgers"])
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[1, 16, 64, 256])
    parser.add_argument("--min-time", type=float, default=None, help="seconds per measurement")
    args = parser.parse_args()
    min_time = args.min_time if args.min_time is not None else (0.3 if args.quick else 1.5)

    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; BLAS threads "
          f"{os.environ['OPENBLAS_NUM_THREADS']}; {min_time} s per measurement")  # fmt: skip
    rows = []
    for task in args.tasks:
        before = single_env_rate(task, min_time)
        rates = {n: batched_rate(task, n, min_time) for n in args.batch_sizes}
        after = single_env_rate(task, min_time)
        base = max(before, after)
        rows.append((task, base, rates))
        cells = "  ".join(f"N={n}: {r:,.0f} ({r / base:.1f}x)" for n, r in rates.items())
        print(f"{task:8s} controlgym {base:,.0f} (runs {before:,.0f} / {after:,.0f})  {cells}", flush=True)

    header = "| task | controlgym steps/s | " + " | ".join(f"batched N={n}" for n in args.batch_sizes) + " |"
    print()
    print(header)
    print("|" + "---|" * (2 + len(args.batch_sizes)))
    for task, base, rates in rows:
        cells = " | ".join(f"{r:,.0f} ({r / base:.1f}x)" for r in rates.values())
        print(f"| {task} | {base:,.0f} | {cells} |")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
