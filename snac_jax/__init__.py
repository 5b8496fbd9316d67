"""snac_jax: SAC and spectral-normalised SAC (SNAC) as pure JAX functions."""

from snac_jax.agents.sac import Agent, AgentState, make_agent, param_count
from snac_jax.config import AgentConfig
from snac_jax.presets import PRESETS, preset
from snac_jax.types import Metrics, Transition

__all__ = ["Agent", "AgentConfig", "AgentState", "Metrics", "PRESETS", "Transition",
           "make_agent", "param_count", "preset"]
