"""Prompt-DT (Xu et al. 2022, "Prompting Decision Transformer for Few-Shot Policy Generalization").

A *trajectory prompt* -- ``prompt_segments`` short segments of ``segment_length`` steps of
(return-to-go, observation, action) taken from demonstrations of the same task -- is put in front of the
DT's K-step window. The network is our :class:`~dtpolicy.model.DecisionTransformer` with
``context_length = Kp + K`` (``Kp = prompt_segments * segment_length``); the first ``Kp`` steps of every
input are the prompt, the last ``K`` the usual left-padded window. Prompt and window share the token
embeddings; GPT-2's position ids (counted over real tokens, see
:meth:`~dtpolicy.model.DecisionTransformer.encode`) put the prompt at positions ``0 .. 3Kp-1`` and the
window's first real step at ``3Kp`` whether or not the window is padded, and the timestep embedding
carries each step's absolute time (the prompt's from its demonstration).

Training (:func:`train_prompt_dt`): multi-task, on the expert episodes of every training task. A window
of task ``i`` (uniform over all (episode, end step) pairs, as :class:`~dtpolicy.sampler.SegmentSampler`)
gets ``prompt_segments`` segments from *distinct other* episodes of task ``i``, each starting at a uniform
step. The loss is the MSE on normalised actions over the window's real steps only, never the prompt's.

Evaluation (:class:`PromptDTController`, :func:`prompt_dt_factory`): the prompt comes from the test task's
k-shot demonstrations, drawn the same way (distinct demonstrations, uniform starts), once per episode and
fixed for the whole episode; there is no gradient step at test time. The controller then runs as a DT with
that prompt in front of its rolling window and recomputes the full forward pass every step, batched
over episodes.

Files: ``config.json`` (:class:`~dtpolicy.DTConfig`), ``model.safetensors`` and ``prompt_dt.json`` (the
prompt layout), never pickle.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .config import DTConfig
from .io import atomic_directory, atomic_save_file, load_into, load_weights
from .model import DecisionTransformer
from .statistics import best_return, check_target_return, targets_for
from .training import TrainConfig, Trainer, TrainResult
from .trajectory import Trajectory, check_trajectories

PROMPT_CONFIG_NAME = "prompt_dt.json"
WEIGHTS_NAME = "model.safetensors"
PROMPT_FORMAT = "dtpolicy-prompt-dt-v1"
_KEYS = ("returns_to_go", "observations", "actions", "timesteps", "mask")


@dataclass
class PromptSettings:
    """Layout of the input: ``prompt_segments`` x ``segment_length`` prompt steps, then a K-step window."""

    context_length: int = 20  # K, the window
    prompt_segments: int = 2  # J
    segment_length: int = 5  # steps per segment

    def __post_init__(self) -> None:
        for name in ("context_length", "prompt_segments", "segment_length"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"PromptSettings.{name} must be a positive integer, got {value!r}")

    @property
    def prompt_length(self) -> int:
        """Kp, the prompt's steps."""
        return self.prompt_segments * self.segment_length

    @property
    def total_length(self) -> int:
        """Kp + K: the DTConfig.context_length the backbone needs."""
        return self.prompt_length + self.context_length


class PromptSampler:
    """(prompt, window) training inputs over the episodes of several tasks.

    Args:
        tasks: per task, its episodes (at least ``prompt_segments + 1`` for training, so that the prompt
            comes from other episodes than the window; at least ``prompt_segments`` to draw test prompts).
        settings: the layout.

    Every batch holds ``returns_to_go`` (B, Kp+K, 1), ``observations``, ``actions``, ``timesteps``,
    ``mask`` (attention: real steps) and ``loss_mask`` (the window's real steps only), raw (unnormalised),
    plus ``task``, ``episode`` (window episode, index within its task), ``prompt_episode`` (B, J) and
    ``prompt_start`` (B, J) saying where everything came from.
    """

    def __init__(self, tasks: Sequence[Sequence[Trajectory]], settings: PromptSettings) -> None:
        tasks = [list(t) for t in tasks]
        if not tasks or any(len(t) == 0 for t in tasks):
            raise ValueError("PromptSampler needs at least one task, each with at least one episode")
        flat = [traj for task in tasks for traj in task]
        check_trajectories(flat, flat[0].obs_dim, flat[0].act_dim)
        self.settings = settings
        k, seg = settings.context_length, settings.segment_length
        short = [len(t) for t in flat if len(t) < seg]
        if short:
            raise ValueError(f"every episode must have at least segment_length={seg} steps to give a prompt "
                             f"segment; got an episode of {min(short)} steps")
        self.n_tasks = len(tasks)
        self.task_sizes = np.array([len(t) for t in tasks])
        self.task_offset = np.concatenate([[0], np.cumsum(self.task_sizes)[:-1]])
        lengths = np.array([len(t) for t in flat])
        self.lengths = lengths
        n, width = len(flat), k - 1 + lengths.max()
        self.pad = k - 1  # padded column of step t is t + pad
        self.observations = np.zeros((n, width, flat[0].obs_dim), dtype=np.float32)
        self.actions = np.zeros((n, width, flat[0].act_dim), dtype=np.float32)
        self.returns = np.zeros((n, width, 1), dtype=np.float32)
        self.timesteps = np.zeros((n, width), dtype=np.int64)
        self.mask = np.zeros((n, width), dtype=bool)
        for i, traj in enumerate(flat):
            steps = slice(self.pad, self.pad + len(traj))
            self.observations[i, steps] = traj.observations
            self.actions[i, steps] = traj.actions
            self.returns[i, steps, 0] = traj.returns_to_go()
            self.timesteps[i, steps] = np.arange(len(traj))
            self.mask[i, steps] = True
        self._task_of = np.repeat(np.arange(self.n_tasks), self.task_sizes)
        self._traj_of = np.repeat(np.arange(n), lengths)
        self._end_of = np.concatenate([np.arange(length) for length in lengths])

    def __len__(self) -> int:
        return len(self._traj_of)

    def _global(self, task: np.ndarray, episode: np.ndarray) -> np.ndarray:
        task, episode = np.asarray(task), np.asarray(episode)
        if np.any(task < 0) or np.any(task >= self.n_tasks):
            raise IndexError(f"task index out of range 0..{self.n_tasks - 1}")
        size = self.task_sizes[task] if episode.ndim == task.ndim else self.task_sizes[task][:, None]
        if np.any(episode < 0) or np.any(episode >= size):
            raise IndexError("episode index out of range for its task")
        offset = self.task_offset[task] if episode.ndim == task.ndim else self.task_offset[task][:, None]
        return offset + episode

    # ------------------------------------------------------------------ pieces
    def _gather(self, rows: np.ndarray, cols: np.ndarray) -> dict[str, np.ndarray]:
        return {"returns_to_go": self.returns[rows, cols], "observations": self.observations[rows, cols],
                "actions": self.actions[rows, cols], "timesteps": self.timesteps[rows, cols],
                "mask": self.mask[rows, cols]}

    def prompt(self, task: np.ndarray, episodes: np.ndarray, starts: np.ndarray) -> dict[str, np.ndarray]:
        """Raw prompts (B, Kp, ...): for row b, segments ``episodes[b, j]`` of task ``task[b]``, each from
        step ``starts[b, j]`` for ``segment_length`` steps, in the order j = 0 .. J-1."""
        task = np.asarray(task, dtype=np.int64).reshape(-1)
        episodes, starts = np.asarray(episodes, dtype=np.int64), np.asarray(starts, dtype=np.int64)
        expected = (len(task), self.settings.prompt_segments)
        if episodes.shape != expected or starts.shape != expected:
            raise ValueError(f"prompt episodes and starts must have shape {expected}, got {episodes.shape} "
                             f"and {starts.shape}")
        rows = self._global(task, episodes)
        seg = self.settings.segment_length
        if np.any(starts < 0) or np.any(starts + seg > self.lengths[rows]):
            raise ValueError(f"a prompt segment of {seg} steps must lie inside its episode")
        cols = self.pad + starts[:, :, None] + np.arange(seg)  # (B, J, seg)
        out = self._gather(rows[:, :, None], cols)
        return {key: value.reshape(len(task), self.settings.prompt_length, *value.shape[3:])
                for key, value in out.items()}

    def window(self, task: np.ndarray, episode: np.ndarray, end: np.ndarray) -> dict[str, np.ndarray]:
        """Raw K-step windows (B, K, ...) ending at step ``end`` of episode ``episode`` of task ``task``,
        left-padded (what the policy sees at that step of the episode)."""
        rows = self._global(np.asarray(task).reshape(-1), np.asarray(episode).reshape(-1))
        end = np.asarray(end, dtype=np.int64).reshape(-1)
        if np.any(end < 0) or np.any(end >= self.lengths[rows]):
            raise ValueError("window end step outside its episode")
        cols = end[:, None] + np.arange(self.settings.context_length)[None]
        return self._gather(rows[:, None], cols)

    def draw_prompt_choice(self, task: np.ndarray, rng: np.random.Generator,
                           exclude: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Random (episodes (B, J), starts (B, J)): J distinct episodes of each row's task other than
        ``exclude`` (an episode index per row, or None), each with a uniform full-segment start."""
        task = np.asarray(task, dtype=np.int64).reshape(-1)
        j = self.settings.prompt_segments
        sizes = self.task_sizes[task]
        available = sizes - (0 if exclude is None else 1)
        if np.any(available < j):
            raise ValueError(f"a prompt of {j} segments from distinct episodes"
                             f"{' other than the window' if exclude is not None else ''} needs at least "
                             f"{j + (exclude is not None)} episodes per task; a task has {int(sizes.min())}")
        keys = rng.random((len(task), int(sizes.max())))
        keys[np.arange(int(sizes.max()))[None] >= sizes[:, None]] = np.inf
        if exclude is not None:
            keys[np.arange(len(task)), np.asarray(exclude, dtype=np.int64).reshape(-1)] = np.inf
        episodes = np.argsort(keys, axis=1, kind="stable")[:, :j]
        room = self.lengths[self._global(task, episodes)] - self.settings.segment_length + 1
        starts = np.floor(rng.random(episodes.shape) * room).astype(np.int64)
        return episodes, starts

    # ------------------------------------------------------------------ batches
    def batch(self, task: np.ndarray, episode: np.ndarray, end: np.ndarray, prompt_episodes: np.ndarray,
              prompt_starts: np.ndarray) -> dict[str, torch.Tensor]:
        """The (prompt, window) inputs for given windows and prompt segments (all indices per row)."""
        task = np.asarray(task, dtype=np.int64).reshape(-1)
        prompt = self.prompt(task, prompt_episodes, prompt_starts)
        window = self.window(task, episode, end)
        out = {key: torch.from_numpy(np.concatenate((prompt[key], window[key]), axis=1)) for key in _KEYS}
        loss_mask = np.concatenate((np.zeros_like(prompt["mask"]), window["mask"]), axis=1)
        out["loss_mask"] = torch.from_numpy(loss_mask)
        out["task"] = torch.from_numpy(task)
        out["episode"] = torch.from_numpy(np.asarray(episode, dtype=np.int64).reshape(-1))
        out["prompt_episode"] = torch.from_numpy(np.asarray(prompt_episodes, dtype=np.int64))
        out["prompt_start"] = torch.from_numpy(np.asarray(prompt_starts, dtype=np.int64))
        return out

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """Random windows (uniform over all steps of all episodes), each with a prompt from other
        episodes of its own task."""
        pick = rng.integers(0, len(self), size=batch_size)
        rows = self._traj_of[pick]
        task = self._task_of[rows]
        episode = rows - self.task_offset[task]
        prompt_episodes, prompt_starts = self.draw_prompt_choice(task, rng, exclude=episode)
        return self.batch(task, episode, self._end_of[pick], prompt_episodes, prompt_starts)


# ---------------------------------------------------------------------- training
class PromptTrainer(Trainer):
    """:class:`~dtpolicy.training.Trainer` with (prompt, window) batches and a window-only loss.

    ``policy`` is a :class:`~dtpolicy.DTPolicy` used as a container (its ``context_length`` must be
    ``settings.total_length``); normalisation is fitted from all training episodes as Trainer does.
    """

    #: the loss covers the window's real steps, never the prompt's
    loss_mask_key = "loss_mask"

    def __init__(self, policy, tasks: Sequence[Sequence[Trajectory]], settings: PromptSettings,
                 config: TrainConfig | None = None, action_low: Sequence[float] | None = None,
                 action_high: Sequence[float] | None = None) -> None:
        if policy.config.context_length != settings.total_length:
            raise ValueError(f"the model's context_length ({policy.config.context_length}) must be "
                             f"prompt_length + context_length = {settings.total_length}")
        flat = [traj for task in tasks for traj in task]
        super().__init__(policy, flat, config, fit_normalization=True, action_low=action_low,
                         action_high=action_high)
        self.settings = settings
        self.sampler = PromptSampler(tasks, settings)
        if np.any(self.sampler.task_sizes < settings.prompt_segments + 1):
            raise ValueError(f"training needs at least {settings.prompt_segments + 1} episodes per task (the "
                             "prompt comes from other episodes than the window)")


def train_prompt_dt(tasks: Sequence[Sequence[Trajectory]], settings: PromptSettings, model: dict[str, Any],
                    train: TrainConfig, action_low: Sequence[float] | None = None,
                    action_high: Sequence[float] | None = None, task: str | None = None
                    ) -> tuple[DecisionTransformer, TrainResult, float]:
    """Train a Prompt-DT from scratch; returns (model in eval mode, losses, seconds).

    ``model`` holds :class:`~dtpolicy.DTConfig` fields (``context_length`` is the window K and must equal
    ``settings.context_length`` if given; the backbone gets ``settings.total_length`` steps).
    """
    from .policy import DTPolicy

    model = dict(model)
    k = model.pop("context_length", settings.context_length)
    if k != settings.context_length:
        raise ValueError(f"model context_length {k} differs from settings.context_length "
                         f"{settings.context_length}")
    first = tasks[0][0]
    config = DTConfig(obs_dim=first.obs_dim, act_dim=first.act_dim, context_length=settings.total_length,
                      task=task, **model)
    policy = DTPolicy(config)
    trainer = PromptTrainer(policy, tasks, settings, train, action_low, action_high)
    start = time.perf_counter()
    result = trainer.train()
    return policy.model.eval(), result, time.perf_counter() - start


def save_prompt_dt(model: DecisionTransformer, settings: PromptSettings, folder: str | Path,
                   extra: dict[str, Any] | None = None) -> Path:
    """Write ``config.json``, ``model.safetensors`` and ``prompt_dt.json`` into ``folder`` (atomically)."""
    if model.config.context_length != settings.total_length:
        raise ValueError("the model's context_length does not match the prompt settings")
    with atomic_directory(folder) as scratch:
        model.config.save(scratch)
        atomic_save_file(model.state_dict(), scratch / WEIGHTS_NAME, metadata={"format": "pt"})
        info = {"format": PROMPT_FORMAT, **asdict(settings), **(extra or {})}
        (scratch / PROMPT_CONFIG_NAME).write_text(json.dumps(info, indent=2) + "\n")
    return Path(folder)


def load_prompt_dt(folder: str | Path) -> tuple[DecisionTransformer, PromptSettings, dict[str, Any]]:
    """Read a folder written by :func:`save_prompt_dt`: (model in eval mode, settings, its prompt_dt.json)."""
    folder = Path(folder)
    path = folder / PROMPT_CONFIG_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no {PROMPT_CONFIG_NAME} in {folder}: not a Prompt-DT folder")
    info = json.loads(path.read_text())
    if info.get("format") != PROMPT_FORMAT:
        raise ValueError(f"{path} has format {info.get('format')!r}, expected {PROMPT_FORMAT!r}")
    settings = PromptSettings(**{key: info[key] for key in ("context_length", "prompt_segments", "segment_length")})
    config = DTConfig.load(folder)
    if config.context_length != settings.total_length:
        raise ValueError(f"{folder}: config context_length {config.context_length} != prompt + window "
                         f"{settings.total_length}")
    model = DecisionTransformer(config)
    load_into(model, load_weights(folder / WEIGHTS_NAME), folder / WEIGHTS_NAME)
    return model.eval(), settings, info


# ---------------------------------------------------------------------- inference
class PromptDTController:
    """A Prompt-DT controller: a fixed trajectory prompt in front of the rolling K-step window.

    Args:
        model: a trained :class:`~dtpolicy.model.DecisionTransformer` with
            ``context_length == settings.total_length``.
        settings: the prompt layout it was trained with.
        demonstrations: the task's demonstrations the prompts are drawn from (at least J).
        target_return: default return-to-go prompt (``None``: the best demonstration's return).
        seed: seeds the prompt draws.
        prompt: a fixed raw prompt (dict of (Kp, ...) arrays as :meth:`PromptSampler.prompt` gives for one
            row) used for every episode instead of drawing one per episode.

    Each episode (a row of a batch) draws its own prompt when it starts and keeps it to the end. The
    action fed back into the context is the action applied (clipped to the bounds), as in the data.
    """

    #: ``act`` accepts a batch of observations (one row per environment)
    supports_batch = True

    def __init__(self, model: DecisionTransformer, settings: PromptSettings,
                 demonstrations: Sequence[Trajectory] | None = None, target_return: float | None = None,
                 seed: int = 0, prompt: dict[str, np.ndarray] | None = None) -> None:
        if model.config.context_length != settings.total_length:
            raise ValueError(f"the model's context_length ({model.config.context_length}) must be "
                             f"prompt_length + context_length = {settings.total_length}")
        if prompt is None and not demonstrations:
            raise ValueError("PromptDTController needs demonstrations to draw prompts from, or a fixed prompt")
        self.model = model.eval()
        self.settings = settings
        self.config = model.config
        self.demos = PromptSampler([demonstrations], settings) if demonstrations else None
        if self.demos is not None and self.demos.task_sizes[0] < settings.prompt_segments:
            raise ValueError(f"a prompt of {settings.prompt_segments} segments needs at least that many "
                             f"demonstrations, got {self.demos.task_sizes[0]}")
        if prompt is not None:
            prompt = self._check_prompt(prompt)
        self.fixed_prompt = prompt
        if target_return is None:
            if not demonstrations:
                raise ValueError("give target_return when no demonstrations are given")
            target_return = best_return(demonstrations)
        self.target_return = float(target_return)
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._target: np.ndarray | float | None = None
        self._n: int | None = None
        self.last_inputs: dict[str, np.ndarray] | None = None
        self.last_prompt_choice: tuple[np.ndarray, np.ndarray] | None = None

    def _check_prompt(self, prompt: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        kp, cfg = self.settings.prompt_length, self.config
        shapes = {"returns_to_go": (kp, 1), "observations": (kp, cfg.obs_dim), "actions": (kp, cfg.act_dim),
                  "timesteps": (kp,), "mask": (kp,)}
        out = {}
        for key, shape in shapes.items():
            if key not in prompt:
                raise ValueError(f"prompt is missing {key!r}")
            value = np.asarray(prompt[key])
            if value.shape != shape:
                raise ValueError(f"prompt[{key!r}] must have shape {shape}, got {value.shape}")
            out[key] = value
        return out

    # ------------------------------------------------------------------ the controller interface
    def reset(self, target_return: float | Sequence[float] | np.ndarray | None = None) -> None:
        """Start new episodes; the next :meth:`act` call is their first step (new prompts are drawn then)."""
        self._target = check_target_return(target_return, self.target_return)
        self._n = None

    def _allocate(self, n: int) -> None:
        targets = targets_for(self._target, n)
        k, cfg, kp = self.settings.context_length, self.config, self.settings.prompt_length
        self._n = n
        self._targets = targets.astype(np.float64)
        self._remaining = np.zeros(n)
        self._t = np.zeros(n, dtype=np.int64)
        self._len = np.zeros(n, dtype=np.int64)
        self._ring = {"returns_to_go": np.zeros((n, k, 1), np.float32),
                      "observations": np.zeros((n, k, cfg.obs_dim), np.float32),
                      "actions": np.zeros((n, k, cfg.act_dim), np.float32),
                      "timesteps": np.zeros((n, k), np.int64)}
        self._prompt = {"returns_to_go": np.zeros((n, kp, 1), np.float32),
                        "observations": np.zeros((n, kp, cfg.obs_dim), np.float32),
                        "actions": np.zeros((n, kp, cfg.act_dim), np.float32),
                        "timesteps": np.zeros((n, kp), np.int64), "mask": np.zeros((n, kp), bool)}

    def _start(self, rows: np.ndarray) -> None:
        """New episodes in ``rows``: fresh history, target and prompt."""
        self._remaining[rows] = self._targets[rows]
        self._t[rows] = 0
        self._len[rows] = 0
        if self.fixed_prompt is not None:
            for key, value in self.fixed_prompt.items():
                self._prompt[key][rows] = value
            return
        count = int(rows.sum()) if rows.dtype == bool else len(rows)
        episodes, starts = self.demos.draw_prompt_choice(np.zeros(count, dtype=np.int64), self._rng)
        self.last_prompt_choice = (episodes, starts)
        drawn = self.demos.prompt(np.zeros(count, dtype=np.int64), episodes, starts)
        for key, value in drawn.items():
            self._prompt[key][rows] = value

    @torch.inference_mode()
    def act(self, obs: np.ndarray, reward: float | np.ndarray | None = None,
            episode_start: np.ndarray | Sequence[bool] | None = None) -> np.ndarray:
        """The action for ``obs`` ((obs_dim,) or (n_envs, obs_dim)); ``reward``: what the previous action
        earned (None at the first step after reset); ``episode_start``: (n_envs,) rows beginning anew."""
        if self._target is None:
            raise RuntimeError("call reset() before act() at the start of each episode")
        arr = np.asarray(obs, dtype=np.float64)
        cfg = self.config
        if arr.ndim not in (1, 2) or arr.shape[-1] != cfg.obs_dim:
            raise ValueError(f"expected an observation of shape ({cfg.obs_dim},) or (n_envs, {cfg.obs_dim}), "
                             f"got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("observation contains NaN or inf")
        single = arr.ndim == 1
        arr = arr.reshape(-1, cfg.obs_dim)
        n = len(arr)
        if self._n is None:
            self._allocate(n)
            self._single = single
            starts = np.ones(n, dtype=bool)
        else:
            if n != self._n:
                raise ValueError(f"act() got {n} observations but the episode started with {self._n}; "
                                 "call reset() to change the batch size")
            if single != self._single:
                raise ValueError("act() switched between a single observation and a batch without reset()")
            if episode_start is None:
                starts = np.zeros(n, dtype=bool)
            else:
                starts = np.asarray(episode_start, dtype=bool).reshape(-1)
                if starts.shape != (n,):
                    raise ValueError(f"episode_start must have shape ({n},), got {np.shape(episode_start)}")
        if not starts.all():
            if reward is None:
                raise ValueError("act() needs the reward earned by the previous action (None only at the "
                                 "first step)")
            rew = np.asarray(reward, dtype=np.float64).reshape(-1)
            if rew.shape != (n,) or not np.all(np.isfinite(rew)):
                raise ValueError(f"reward must be finite with shape ({n},) (or a scalar for one environment), "
                                 f"got {np.shape(reward)}")
            going = ~starts
            self._remaining[going] -= rew[going]
            self._t[going] += 1
        if starts.any():
            self._start(starts)

        k = self.settings.context_length
        slot = self._len % k
        rows = np.arange(n)
        self._ring["returns_to_go"][rows, slot, 0] = self._remaining
        self._ring["observations"][rows, slot] = arr
        self._ring["actions"][rows, slot] = self.model.action_mean.cpu().numpy()  # placeholder: normalised 0
        self._ring["timesteps"][rows, slot] = self._t
        self._len += 1
        inputs = self._inputs()
        self.last_inputs = inputs
        model = self.model
        device = model.obs_mean.device
        tensors = {key: torch.from_numpy(value).to(device) for key, value in inputs.items()}
        prediction = model(model.normalize_return(tensors["returns_to_go"]),
                           model.normalize_obs(tensors["observations"]), model.normalize_action(tensors["actions"]),
                           tensors["timesteps"], tensors["mask"])[:, -1]
        action = model.denormalize_action(prediction).cpu().numpy().astype(np.float32)
        self._ring["actions"][rows, slot] = action  # what is applied is what the context remembers
        return action[0] if single else action

    def _inputs(self) -> dict[str, np.ndarray]:
        """Raw model inputs (n, Kp+K, ...): the prompt, then the last K steps oldest first, left-padded."""
        k = self.settings.context_length
        step = self._len[:, None] - k + np.arange(k)[None]  # episode step in window column j
        valid = step >= 0
        slots = np.where(valid, step, 0) % k
        rows = np.arange(self._n)[:, None]
        window = {key: value[rows, slots] for key, value in self._ring.items()}
        for key, value in window.items():
            shape = valid.shape + (1,) * (value.ndim - 2)
            window[key] = np.where(valid.reshape(shape), value, 0).astype(value.dtype)
        window["mask"] = valid
        return {key: np.concatenate((self._prompt[key], window[key]), axis=1) for key in _KEYS}


def prompt_dt_factory(model: DecisionTransformer, settings: PromptSettings, dataset: Any, split: str,
                      k: int = 10, seed: int = 0, target_return: float | None = None, prompt_task_shift: int = 0):
    """``f(spec, env)`` building a :class:`PromptDTController` on each test task, prompted from its first
    ``k`` demonstrations (no gradient step); prompt draws are seeded by ``seed`` and the task index.

    ``prompt_task_shift`` (an ablation): draw the prompts from the demonstrations of task
    ``(index + shift) mod n`` of the split instead, a wrong task; the default target return stays the best
    return of the task's own demonstrations.
    """
    n_tasks = len(dataset.specs(split))

    def make(spec: Any, env: Any) -> PromptDTController:
        own = dataset.demonstrations(split, spec.index, k)
        source = (int(spec.index) + prompt_task_shift) % n_tasks
        demos = own if source == spec.index else dataset.demonstrations(split, source, k)
        target = best_return(own) if target_return is None else target_return
        return PromptDTController(model, settings, demos, target_return=target,
                                  seed=int(np.random.SeedSequence([seed, int(spec.index)]).generate_state(1)[0]))

    return make
