"""Experiment: train the he1 DT on expert + medium data and sweep the return-to-go prompt.

    python examples/mixed_data_prompts.py      # about 5 min on 2 cores; saves runs/he1-mixed

Measured (docs/results.md): conditioning works (prompt -20 -> 0.677) but stops at the best demonstrator.
"""
import time

from dtpolicy import DTConfig, DTPolicy, TrainConfig, Trainer
from dtpolicy.data.offline import OfflineDataset
from dtpolicy.evaluation import evaluate, reference_seeds, summarize

d = OfflineDataset("datasets", "he1")
trajs = d.trajectories("train", "expert") + d.trajectories("train", "medium")
b = d.metadata["settings"]["action_bound"]
p = DTPolicy(DTConfig(obs_dim=1, act_dim=2, context_length=20, n_layer=3, n_head=2, n_embd=64, max_timestep=128,
                      task="he1"))
t = time.time()
Trainer(p, trajs, TrainConfig(steps=2500, learning_rate=1e-3, weight_decay=1e-4, progress=False),
        action_low=[-x for x in b], action_high=b).train()
print("train s", time.time() - t, "default target", p.config.target_return, flush=True)
p.save_pretrained("runs/he1-mixed")
refs = d.reference_returns("test_in")


class Prompted:
    """The trained policy with a fixed return-to-go prompt."""

    supports_batch = True

    def __init__(self, target):
        self.target = target

    def reset(self, target_return=None):
        p.reset(self.target)

    def act(self, obs, reward=None):
        return p.act(obs, reward)


for tgt in [-20.0, -10.0, -5.0, -3.0, None]:
    s = summarize(evaluate(Prompted(tgt), "he1", "test_in", 0, specs=d.specs("test_in"),
                           env_seeds=reference_seeds(d, "test_in"), progress=False), refs)
    print("target", tgt, round(s["normalized_mean"], 3), "+-", round(s["normalized_std"], 3),
          "ceiling", round(s["ceiling_fraction_mean"], 3), flush=True)
