"""Behaviour policies (the paper's PPO demonstrators): training, export and batched rollouts.

* :class:`BehaviourPolicy` -- the exported actor (numpy; safetensors + JSON), ``reset()`` / ``act(obs, reward)``.
* :mod:`~dtpolicy.behaviour.ppo` -- stable-baselines3 PPO on the batched simulators (:func:`train_base`,
  :func:`finetune`, :func:`evaluate`).
* :class:`BatchedVecEnv` -- SB3 ``VecEnv`` over :mod:`dtpolicy.envs.batched`; :func:`batched_env` builds a batch
  from task specs.
* :data:`ACTION_BOUNDS` -- the per-task action bounds and how they were chosen.

Importing this package imports neither stable-baselines3 nor torch; :mod:`~dtpolicy.behaviour.ppo` and
:mod:`~dtpolicy.behaviour.vec_env` do.
"""

from .policy import BehaviourPolicy
from .settings import ACTION_BOUNDS, action_bound

__all__ = ["ACTION_BOUNDS", "BehaviourPolicy", "action_bound"]
