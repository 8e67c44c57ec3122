"""The paper's five controlgym tasks, their settings and their task families.

A *task family* is a list of :class:`TaskSpec`: one member per system the paper trains or tests on.
Each spec holds only small JSON-able parameters; :class:`~dtpolicy.envs.controlgym_env.ControlGymEnv`
rebuilds the system from them deterministically.

* Linear tasks (``he1``, ``ac4``, ``cm3``): ``params = {"perturbation_seed", "size_A", "size_B2", "mode"}``.
  The perturbation is rebuilt by :func:`perturbation_matrices`: ``rng = numpy.random.default_rng(perturbation_seed)``,
  ``dA = rng.standard_normal(A.shape)``, then ``dB2 = rng.standard_normal(B2.shape)``, each rescaled to Frobenius
  norm ``size_A`` / ``size_B2``. ``mode="continuous"`` adds them to the continuous-time matrices of the COMPleib
  ``.mat`` file and then discretises (zero-order hold, like controlgym); ``mode="discrete"`` adds them to
  controlgym's discrete-time ``A`` and ``B2``. See docs/tasks.md for why the default is :data:`DEFAULT_MODE`.
* PDE tasks (``cdr``, ``burgers``): ``params`` are the physical parameters ``nu`` (diffusivity), ``phi`` (control
  support width, fraction of the domain) and, for CDR, ``c`` (convective velocity) and ``zeta`` (reaction constant).

This module imports only numpy; it never imports controlgym.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

LINEAR_TASKS: tuple[str, ...] = ("he1", "ac4", "cm3")
PDE_TASKS: tuple[str, ...] = ("cdr", "burgers")
TASKS: tuple[str, ...] = LINEAR_TASKS + PDE_TASKS
"""The five task names, in the paper's order."""

TASK_ALIASES: dict[str, str] = {"convection_diffusion_reaction": "cdr"}
"""Other accepted spellings of task names (controlgym's id for CDR)."""

SPLITS: tuple[str, ...] = ("train", "test_in", "test_out", "nominal", "custom")
"""Spec splits. ``task_family`` produces the first four; ``custom`` marks specs built from user parameters."""

FAMILY_SIZES: dict[str, int] = {"train": 30, "test_in": 9, "test_out": 9, "nominal": 1}
"""Number of members :func:`task_family` returns for each split."""

PERTURBATION_MODES: tuple[str, ...] = ("continuous", "discrete")
DEFAULT_MODE: str = "continuous"
"""Where the linear perturbations are applied by default; evidence in docs/tasks.md."""

PERTURBATION_SIZES: dict[str, tuple[float, float]] = {"he1": (0.05, 0.15), "ac4": (0.1, 0.2), "cm3": (0.1, 0.15)}
"""Frobenius norm of each of dA and dB2: (in-distribution = train/test_in, out-of-distribution = test_out)."""

# Arguments of ``controlgym.make`` for each task (the paper's "Experiment Settings" appendix).
SETTINGS: dict[str, dict[str, Any]] = {
    "he1": {"id": "he1", "n_steps": 50, "sample_time": 0.05, "noise_cov": 0.01},
    "ac4": {"id": "ac4", "n_steps": 50, "sample_time": 0.05, "noise_cov": 0.01},
    "cm3": {"id": "cm3", "n_steps": 50, "sample_time": 0.25, "noise_cov": 0.01},
    "cdr": {"id": "convection_diffusion_reaction", "n_steps": 100, "sample_time": 0.1, "n_state": 64, "n_action": 5,
            "n_observation": 10, "process_noise_cov": 0.0, "sensor_noise_cov": 0.25},
    "burgers": {"id": "burgers", "n_steps": 100, "sample_time": 0.05, "n_state": 64, "n_action": 5,
                "n_observation": 10, "process_noise_cov": 0.0, "sensor_noise_cov": 0.25},
}
"""Fixed constructor arguments of ``controlgym.make`` per task (``id`` is controlgym's id)."""

DIMS: dict[str, tuple[int, int, int]] = {
    "he1": (4, 2, 1), "ac4": (9, 1, 2), "cm3": (120, 1, 2), "cdr": (64, 5, 10), "burgers": (64, 5, 10)}
"""(n_state, n_action, n_observation) per task."""

# Nominal PDE parameters: the centre of the training distribution (also the paper's Fig. 'PPO in CDR/Burgers').
NOMINAL_PARAMS: dict[str, dict[str, Any]] = {
    "he1": {"perturbation_seed": None, "size_A": 0.0, "size_B2": 0.0, "mode": DEFAULT_MODE},
    "ac4": {"perturbation_seed": None, "size_A": 0.0, "size_B2": 0.0, "mode": DEFAULT_MODE},
    "cm3": {"perturbation_seed": None, "size_A": 0.0, "size_B2": 0.0, "mode": DEFAULT_MODE},
    "cdr": {"nu": 1e-2, "c": 0.1, "zeta": 0.0, "phi": 0.1},
    "burgers": {"nu": 1e-2, "phi": 0.125},
}
"""Parameters of the ``nominal`` split; also the defaults filled in for missing keys."""

# Sampling ranges of train / test_in (paper appendix). nu is log-uniform.
PDE_SAMPLING: dict[str, dict[str, tuple[float, float]]] = {
    "cdr": {"nu": (1e-3, 1e-1), "c": (0.0, 0.2), "zeta": (-0.1, 0.1), "phi": (0.08, 0.12)},
    "burgers": {"nu": (1e-3, 1e-1), "phi": (0.09, 0.16)},
}
"""Ranges the train and test_in PDE parameters are drawn from (``nu`` log-uniformly, the rest uniformly)."""

CDR_OOD: tuple[tuple[float, float, float, float], ...] = (
    (5e-4, 0.25, 0.15, 0.1), (5e-4, 0.25, 0.2, 0.1), (5e-4, 0.3, 0.15, 0.1), (5e-4, 0.3, 0.2, 0.1),
    (1e-4, 0.25, 0.15, 0.1), (1e-4, 0.25, 0.2, 0.1), (1e-4, 0.3, 0.15, 0.1), (1e-4, 0.3, 0.2, 0.1),
    (1e-4, 0.3, 0.2, 0.08))
"""The paper's nine fixed out-of-distribution CDR cases ``(nu, c, zeta, phi)``."""

BURGERS_OOD: tuple[tuple[float, float], ...] = tuple(
    (nu, phi) for nu in (1e-3, 5.5e-4, 1e-4) for phi in (0.09, 0.08, 0.07))
"""The paper's nine fixed out-of-distribution Burgers cases ``(nu, phi)``: all pairs of nu and phi."""

# Validation ranges ("sane" values; the sampling and OOD values lie well inside).
NU_RANGE: tuple[float, float] = (1e-5, 1.0)
SPEED_RANGE: tuple[float, float] = (-1.0, 1.0)  # CDR c and zeta
N_ACTION_PDE = 5
PHI_MAX = 1.0 / N_ACTION_PDE  # controlgym asserts phi * n_action <= 1

_PARAM_KEYS: dict[str, tuple[str, ...]] = {
    "he1": ("perturbation_seed", "size_A", "size_B2", "mode"),
    "ac4": ("perturbation_seed", "size_A", "size_B2", "mode"),
    "cm3": ("perturbation_seed", "size_A", "size_B2", "mode"),
    "cdr": ("nu", "c", "zeta", "phi"),
    "burgers": ("nu", "phi"),
}


def canonical_task(task: str) -> str:
    """The canonical name of ``task`` (one of :data:`TASKS`); raises ``ValueError`` listing the valid names."""
    if isinstance(task, str):
        name = TASK_ALIASES.get(task.strip().lower(), task.strip().lower())
        if name in TASKS:
            return name
    raise ValueError(f"unknown task {task!r}; valid tasks are {', '.join(TASKS)}")


def _number(task: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{task}: parameter {key!r} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{task}: parameter {key!r} must be finite, got {value!r}")
    return value


def _in_range(task: str, key: str, value: float, low: float, high: float, what: str = "") -> None:
    if not low <= value <= high:
        raise ValueError(f"{task}: parameter {key!r}{what} must be in [{low:g}, {high:g}], got {value!r}")


def validate_params(task: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
    """Check ``params`` for ``task`` and return a new dict with every key, missing ones set to the nominal value.

    Raises ``ValueError`` naming the parameter and the expected range for unknown keys, wrong types and values
    out of range:

    * linear: ``size_A``, ``size_B2`` finite and >= 0; ``perturbation_seed`` None or an int >= 0 (required when a
      size is > 0); ``mode`` in :data:`PERTURBATION_MODES`.
    * PDE: ``nu`` (diffusivity) in :data:`NU_RANGE`; ``phi`` in (0, 1/n_action] = (0, 0.2] (controlgym's
      ``phi * n_action <= 1``); CDR ``c`` and ``zeta`` in :data:`SPEED_RANGE`.
    """
    task = canonical_task(task)
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise ValueError(f"{task}: params must be a dict, got {type(params).__name__}")
    allowed = _PARAM_KEYS[task]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(f"{task}: unknown parameter(s) {unknown}; valid parameters are {list(allowed)}")
    out = dict(NOMINAL_PARAMS[task])
    out.update(params)
    if task in LINEAR_TASKS:
        for key in ("size_A", "size_B2"):
            out[key] = _number(task, key, out[key])
            if out[key] < 0:
                raise ValueError(f"{task}: parameter {key!r} (Frobenius norm of the perturbation) must be >= 0, "
                                 f"got {out[key]!r}")
        seed = out["perturbation_seed"]
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"{task}: parameter 'perturbation_seed' must be None or an int >= 0, got {seed!r}")
            out["perturbation_seed"] = int(seed)
        elif out["size_A"] > 0 or out["size_B2"] > 0:
            raise ValueError(f"{task}: parameter 'perturbation_seed' (an int >= 0) is required when size_A or "
                             "size_B2 is > 0")
        if out["mode"] not in PERTURBATION_MODES:
            raise ValueError(f"{task}: parameter 'mode' must be one of {list(PERTURBATION_MODES)}, "
                             f"got {out['mode']!r}")
        return out
    for key in allowed:
        out[key] = _number(task, key, out[key])
    if out["nu"] <= 0:
        raise ValueError(f"{task}: parameter 'nu' (diffusivity_constant) must be > 0 and in "
                         f"[{NU_RANGE[0]:g}, {NU_RANGE[1]:g}], got {out['nu']!r}")
    _in_range(task, "nu", out["nu"], *NU_RANGE, what=" (diffusivity_constant)")
    if not 0 < out["phi"] <= PHI_MAX + 1e-12:
        raise ValueError(f"{task}: parameter 'phi' (control_sup_width) must be in (0, {PHI_MAX:g}] so that "
                         f"phi * n_action <= 1 with n_action = {N_ACTION_PDE}, got {out['phi']!r}")
    if task == "cdr":
        _in_range(task, "c", out["c"], *SPEED_RANGE, what=" (convective_velocity)")
        _in_range(task, "zeta", out["zeta"], *SPEED_RANGE, what=" (reaction_constant)")
    return out


def _jsonable(value: Any) -> Any:
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    raise ValueError(f"TaskSpec params must be JSON scalars (None, bool, int, float, str), got {value!r}")


@dataclass(frozen=True)
class TaskSpec:
    """One member of a task family: enough to rebuild the system deterministically.

    Attributes:
        task: one of :data:`TASKS`.
        split: ``"train"``, ``"test_in"``, ``"test_out"``, ``"nominal"`` or ``"custom"`` (user parameters).
        index: position within its split's family (0-based).
        params: JSON scalars; the full set of parameters of the task (see :func:`validate_params`).

    Specs compare by value and hash by ``(task, split, index)``. ``to_dict``/``from_dict`` round-trip through JSON.
    """

    task: str
    split: str
    index: int
    params: dict[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "task", canonical_task(self.task))
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {list(SPLITS)}, got {self.split!r}")
        if isinstance(self.index, bool) or not isinstance(self.index, (int, np.integer)) or self.index < 0:
            raise ValueError(f"index must be an int >= 0, got {self.index!r}")
        object.__setattr__(self, "index", int(self.index))
        if not isinstance(self.params, dict):
            raise ValueError(f"params must be a dict, got {type(self.params).__name__}")
        object.__setattr__(self, "params", {str(k): _jsonable(v) for k, v in self.params.items()})

    @property
    def name(self) -> str:
        """A short label, e.g. ``"he1/train/3"``."""
        return f"{self.task}/{self.split}/{self.index}"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict ``{"task", "split", "index", "params"}``."""
        return {"task": self.task, "split": self.split, "index": self.index, "params": dict(self.params)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TaskSpec:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` on missing or unknown keys."""
        if not isinstance(data, dict):
            raise ValueError(f"expected a dict, got {type(data).__name__}")
        keys = {"task", "split", "index", "params"}
        if set(data) != keys:
            raise ValueError(f"TaskSpec dict needs exactly the keys {sorted(keys)}, got {sorted(data)}")
        return cls(task=data["task"], split=data["split"], index=data["index"], params=dict(data["params"]))


def _split_rng(task: str, split: str, seed: int) -> np.random.Generator:
    """An independent stream per (seed, task, split): SeedSequence with a spawn key from the names."""
    key = (zlib.crc32(task.encode()), zlib.crc32(split.encode()))
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=key))


def task_family(task: str, split: str, seed: int = 0, mode: str = DEFAULT_MODE) -> list[TaskSpec]:
    """The specs of one split of a task family, deterministic in ``seed``.

    Sizes: 30 ``train``, 9 ``test_in``, 9 ``test_out``, 1 ``nominal``. Each (task, split, seed) draws from its own
    ``numpy.random.SeedSequence`` stream, so splits are independent and adding members to one never shifts another.

    * Linear: each member gets a ``perturbation_seed`` drawn from the split's stream and the sizes of
      :data:`PERTURBATION_SIZES` (in-distribution for train/test_in, OOD for test_out); ``mode`` is stored in the spec.
    * PDE: train/test_in sample :data:`PDE_SAMPLING` (``nu`` log-uniform); test_out is the paper's fixed list
      (:data:`CDR_OOD` / :data:`BURGERS_OOD`), the same for every seed.

    Args:
        task: one of :data:`TASKS`.
        split: ``"train"``, ``"test_in"``, ``"test_out"`` or ``"nominal"``.
        seed: int >= 0.
        mode: linear tasks only: ``"continuous"`` or ``"discrete"`` (ignored for PDEs).
    """
    task = canonical_task(task)
    if split not in FAMILY_SIZES:
        raise ValueError(f"split must be one of {list(FAMILY_SIZES)}, got {split!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if mode not in PERTURBATION_MODES:
        raise ValueError(f"mode must be one of {list(PERTURBATION_MODES)}, got {mode!r}")
    if split == "nominal":
        params = dict(NOMINAL_PARAMS[task])
        if task in LINEAR_TASKS:
            params["mode"] = mode
        return [TaskSpec(task, "nominal", 0, params)]
    n = FAMILY_SIZES[split]
    rng = _split_rng(task, split, int(seed))
    specs = []
    if task in LINEAR_TASKS:
        size = PERTURBATION_SIZES[task][1 if split == "test_out" else 0]
        for i in range(n):
            params = {"perturbation_seed": int(rng.integers(0, 2**32)), "size_A": size, "size_B2": size, "mode": mode}
            specs.append(TaskSpec(task, split, i, params))
        return specs
    if split == "test_out":
        if task == "cdr":
            rows = [dict(zip(("nu", "c", "zeta", "phi"), row, strict=True)) for row in CDR_OOD]
        else:
            rows = [dict(zip(("nu", "phi"), row, strict=True)) for row in BURGERS_OOD]
        return [TaskSpec(task, split, i, validate_params(task, row)) for i, row in enumerate(rows)]
    ranges = PDE_SAMPLING[task]
    for i in range(n):
        params = {}
        for key, (low, high) in ranges.items():
            if key == "nu":
                params[key] = float(10.0 ** rng.uniform(math.log10(low), math.log10(high)))
            else:
                params[key] = float(rng.uniform(low, high))
        specs.append(TaskSpec(task, split, i, params))
    return specs


def nominal_spec(task: str, mode: str = DEFAULT_MODE) -> TaskSpec:
    """The single spec of the ``nominal`` split (unperturbed linear system, centre of the PDE ranges)."""
    return task_family(task, "nominal", mode=mode)[0]


def perturbation_matrices(n_state: int, n_action: int, seed: int, size_A: float,
                          size_B2: float) -> tuple[np.ndarray, np.ndarray]:
    """The linear perturbation ``(dA, dB2)``: Gaussian, each rescaled to the given Frobenius norm.

    ``rng = numpy.random.default_rng(seed)``; ``dA = rng.standard_normal((n_state, n_state))``; then
    ``dB2 = rng.standard_normal((n_state, n_action))``; ``dA *= size_A / ||dA||_F``, ``dB2 *= size_B2 / ||dB2||_F``.
    """
    rng = np.random.default_rng(seed)
    d_a = rng.standard_normal((n_state, n_state))
    d_b = rng.standard_normal((n_state, n_action))
    return d_a * (size_A / np.linalg.norm(d_a)), d_b * (size_B2 / np.linalg.norm(d_b))


def actuator_points(phi: float, n_state: int = 64, n_action: int = N_ACTION_PDE) -> list[int]:
    """Grid points covered by each actuator for control support width ``phi`` (controlgym's quantisation).

    Mirrors ``controlgym.envs.PDE._compute_control_sup``: actuator ``i`` covers indices
    ``int(centre - phi*n/2) .. int(centre + phi*n/2) - 1`` with ``centre = int((i + 0.5) * int(n / n_action))``.
    """
    width = phi * n_state
    spacing = int(n_state / n_action)
    points = []
    for i in range(n_action):
        centre = int((0.5 + i) * spacing)
        points.append(len(range(n_state)[int(centre - 0.5 * width):int(centre + 0.5 * width)]))
    return points
