"""Training a policy for the planner ``learned`` (``swarmsearch train``): imitation of a
planner in the RL environment (:mod:`.dagger`), with torch, and RL fine-tuning with
Stable-Baselines3's masked PPO (:mod:`.ppo`) (the ``train`` extra).

A layer above :mod:`swarmsearch.env`: it steps the PettingZoo env, asks an expert planner through
:class:`~swarmsearch.env.PlannerPolicy`, and writes the checkpoints that
:mod:`swarmsearch.env.learned` plays.
"""

from __future__ import annotations

from .dagger import TrainConfig, TrainError, check_resume, train
from .ppo import PPOConfig, train_ppo

__all__ = ["PPOConfig", "TrainConfig", "TrainError", "check_resume", "train", "train_ppo"]
