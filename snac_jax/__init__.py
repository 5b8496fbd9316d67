"""snac_jax: SAC and spectral-normalised SAC (SNAC) as pure JAX functions."""

from snac_jax.agents import Agent, make_agent, param_count
from snac_jax.agents.sac import AgentState
from snac_jax.config import ENV_NAMES, AgentConfig, TrainConfig
from snac_jax.policy import Policy
from snac_jax.policy import load as load_policy
from snac_jax.presets import PRESETS, preset
from snac_jax.types import Metrics, Transition

__all__ = [
  "Agent",
  "AgentConfig",
  "AgentState",
  "ENV_NAMES",
  "Metrics",
  "PRESETS",
  "Policy",
  "TrainConfig",
  "Transition",
  "make_agent",
  "make_env",
  "load_policy",
  "make_train",
  "param_count",
  "preset",
  "train",
]

_LAZY = {
  "train": "snac_jax.run",
  "make_train": "snac_jax.trainer",
  "make_env": "snac_jax.envs",
}


def __getattr__(name):
  """The trainer and environments import Brax and MJX: load them on first use."""
  if name in _LAZY:
    import importlib

    return getattr(importlib.import_module(_LAZY[name]), name)
  raise AttributeError(f"module 'snac_jax' has no attribute {name!r}")
