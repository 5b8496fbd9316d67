"""Presets and configuration validation."""

import dataclasses
import math

import jax
import numpy as np
import pytest

import snac_jax as sj
from snac_jax.config import TrainConfig, check_updates, validate_train
from snac_jax.run import Run
from snac_jax.trainer import seed_keys

TABLE = {  # README.md's Presets: name -> (hidden_layers, sn_layers, n_critics)
  "sac": (1, (), 2),
  "snac": (1, (-2,), 2),
  "snac_2[-1]": (2, (-1,), 2),
  "snac_2[-2]": (2, (-2,), 2),
  "snac_2[-3]": (2, (-3,), 2),
  "snac_2[-3,-2]": (2, (-3, -2), 2),
  "snac_4": (4, (-5, -4, -3, -2), 2),
  "snac_one": (1, (-2,), 1),
}


# Beyond the paper: name -> (algo, n_critics, actor's and critics' normalised layers, delay)
BEYOND = {
  "snac_critic": ("sac", 2, (), (-2,), 2),
  "snac_actor": ("sac", 2, (-2,), (), 2),
  "td3": ("td3", 2, (), (), 2),
  "sn_td3": ("td3", 2, (-2,), (-2,), 2),
  "ddpg": ("ddpg", 1, (), (), 1),
  "sn_ddpg": ("ddpg", 1, (-2,), (-2,), 1),
}


def layers_of(cfg):
  """(actor's, critics') normalised layers as configured."""
  pick = lambda own: cfg.sn_layers if own is None else own
  return pick(cfg.actor_sn_layers), pick(cfg.critic_sn_layers)


def test_presets_match_design_table():
  assert set(sj.PRESETS) == set(TABLE) | set(BEYOND)
  for name, (algo, critics, actor, critic, delay) in BEYOND.items():
    cfg = sj.preset(name)
    assert (cfg.algo, cfg.n_critics, *layers_of(cfg), cfg.policy_delay) == (
      algo,
      critics,
      actor,
      critic,
      delay,
    ), name
  assert (sj.preset("td3").policy_noise, sj.preset("td3").noise_clip) == (0.2, 0.5)
  assert (sj.preset("ddpg").policy_noise, sj.preset("ddpg").exploration_noise) == (0.0, 0.1)
  for name, (hidden, sn, critics) in TABLE.items():
    cfg = sj.preset(name)
    assert (cfg.hidden_layers, cfg.sn_layers, cfg.n_critics) == (hidden, sn, critics), name
    assert cfg.algo == "sac" and cfg.width == 256 and not cfg.autotune_alpha
    assert (cfg.actor_lr, cfg.critic_lr, cfg.gamma, cfg.tau, cfg.init_alpha) == (
      3e-4,
      3e-4,
      0.99,
      0.005,
      0.2,
    )


def test_grammar_beyond_the_table():
  assert sj.preset("snac_3").sn_layers == (-4, -3, -2)
  assert sj.preset("sac_2").hidden_layers == 2 and sj.preset("sac_2").sn_layers == ()
  assert sj.preset("snac_2[-3, -2]").sn_layers == (-3, -2)
  assert sj.preset("snac", width=64).width == 64


def test_fields_a_config_reads_are_accepted():
  assert sj.preset("sac", autotune_alpha=True, alpha_lr=1e-3).alpha_lr == 1e-3
  assert sj.preset("td3[policy_delay=3]").policy_delay == 3
  assert sj.preset("snac_actor[lipschitz=2]").lipschitz == 2.0
  # an override is every preset's (--lipschitz of --algo sac,snac): sac may carry it
  assert sj.preset("sac", lipschitz=2.0).lipschitz == 2.0
  # what a name leaves at its default, an override may set: sac's depth, sn_td3's critics
  assert sj.preset("sac", hidden_layers=2).hidden_layers == 2
  assert sj.preset("sn_td3", n_critics=1).n_critics == 1


def test_configs_are_frozen_and_building_mutates_nothing():
  overrides = {"width": 8, "actor_lr": 1e-3}
  cfg = sj.preset("snac", **overrides)
  assert overrides == {"width": 8, "actor_lr": 1e-3}  # the caller's dict is untouched
  with pytest.raises(dataclasses.FrozenInstanceError):
    cfg.width = 16
  before = cfg.to_dict()
  sj.make_agent(cfg, obs_size=3, action_size=2)
  sj.make_agent([cfg, sj.preset("sac", **overrides)], obs_size=3, action_size=2)
  assert cfg.to_dict() == before
  assert sj.preset("snac").width == 256  # a fresh preset is not the overridden one


def test_a_config_is_static_under_jit():
  """No field is a pytree leaf: a config passed to a jitted function is part of its key,
  so one that differs in a learning rate compiles anew instead of being traced."""
  cfg = sj.preset("snac", width=8)
  assert jax.tree.leaves(cfg) == []
  traces = []

  @jax.jit
  def rate(config, x):
    traces.append(config)
    return x * config.actor_lr

  assert float(rate(cfg, 1.0)) == pytest.approx(3e-4)
  assert float(rate(cfg.replace(actor_lr=1e-3), 1.0)) == pytest.approx(1e-3)
  assert len(traces) == 2 and all(isinstance(t.actor_lr, float) for t in traces)


def test_config_round_trips_through_dict():
  cfg = sj.preset("snac_2[-3,-2]", autotune_alpha=True)
  assert sj.AgentConfig.from_dict(cfg.to_dict()) == cfg


def test_one_critic_on_other_layers_is_snac_with_n_critics_1():
  cfg = sj.preset("snac[-1]", n_critics=1)
  assert (cfg.sn_layers, cfg.n_critics) == ((-1,), 1)
  assert sj.preset("snac", n_critics=1) == sj.preset("snac_one")


def test_a_layer_list_given_as_a_list_is_the_configs_tuple():
  cfg = sj.preset("snac", actor_sn_layers=[-2], critic_sn_layers=[])
  assert cfg == sj.preset("snac", actor_sn_layers=(-2,), critic_sn_layers=())
  assert cfg.actor_sn_layers == (-2,) and hash(cfg)
  assert sj.preset("snac_2[-3,-2]", sn_layers=[-3, -2]) == sj.preset("snac_2[-3,-2]")


@pytest.mark.parametrize(
  "build, message",
  [
    (lambda: sj.preset("snac_x"), "unknown preset 'snac_x'; valid: sac, snac, snac_one"),
    (lambda: sj.preset("__import__('os')"), "unknown preset"),
    (lambda: sj.preset("sac[-2]"), "unknown preset"),
    (lambda: sj.preset("td3[-2]"), "unknown preset 'td3[-2]'"),  # indices without sn_
    (lambda: sj.preset("td3_one"), "unknown preset"),
    (lambda: sj.preset("sn_sac"), "unknown preset"),
    (lambda: sj.preset("snac_td3"), "unknown preset"),
    (lambda: sj.preset("snac_critic[-2]"), "unknown preset"),
    (lambda: sj.preset("snac_one[-1]"), "unknown preset 'snac_one[-1]'"),  # not in the grammar
    (lambda: sj.preset("ddpg", n_critics=2), "algo 'ddpg' has one critic"),
    (lambda: sj.preset("snac", lipschitz=0.0), "lipschitz must be positive"),
    (lambda: sj.preset("snac", lipschitz=math.inf), "lipschitz must be a finite number, got inf"),
    (lambda: sj.preset("sac", actor_lr=math.inf), "actor_lr must be a finite number, got inf"),
    (lambda: sj.preset("sac", init_alpha=math.inf), "init_alpha must be a finite number"),
    (lambda: sj.preset("sac", log_std_max=math.inf), "log_std_max must be a finite number"),
    (lambda: sj.preset("sac", gamma="0.99"), "gamma must be a finite number, got '0.99'"),
    (lambda: sj.preset("sac", target_entropy=math.nan), "target_entropy must be a finite"),
    (lambda: sj.preset("sac", autotune_alpha="yes"), "autotune_alpha must be True or False"),
    (lambda: sj.preset("snac", lipschitz_final=-1.0), "lipschitz_final must be positive"),
    (lambda: sj.preset("snac", lipschitz_schedule="step"), "unknown lipschitz_schedule 'step'"),
    (lambda: sj.preset("snac", lipschitz_final=2.0), "lipschitz_final 2.0 needs lipschitz_sch"),
    (lambda: sj.preset("snac", lipschitz_schedule="linear"), "linear needs lipschitz_final"),
    (lambda: sj.preset("snac", lipschitz_schedule="cosine"), "cosine needs lipschitz_final"),
    (lambda: sj.preset("snac", lipschitz_steps=0), "lipschitz_steps must be a positive"),
    (lambda: sj.preset("snac", actor_sn_layers=(-4,)), "actor_sn_layers index -4 is outside"),
    (lambda: sj.preset("snac", critic_sn_layers=(2, 2)), "critic_sn_layers (2, 2) names"),
    (lambda: sj.preset("td3", policy_delay=0), "policy_delay must be a positive"),
    (lambda: sj.preset("td3", policy_noise=-0.1), "policy_noise must be non-negative"),
    (lambda: sj.preset("snac_2[4]"), "valid indices -4..3"),
    (lambda: sj.preset("snac_2[-5]"), "sn_layers index -5 is outside the network"),
    (lambda: sj.preset("snac", sn_layers=(3,)), "valid indices -3..2"),
    (lambda: sj.preset("snac", sn_layers=(-2, 1)), "names the same layer twice"),
    (lambda: sj.preset("snac", width=0), "width must be a positive integer"),
    (lambda: sj.preset("snac", width=-3), "width must be a positive integer"),
    (lambda: sj.preset("sac", hidden_layers=0), "hidden_layers must be a positive integer"),
    (lambda: sj.preset("sac", n_critics=3), "n_critics must be 1 or 2"),
    (lambda: sj.preset("sac", n_critics=0), "n_critics must be 1 or 2"),
    (lambda: sj.preset("sac", colour=1), "unknown AgentConfig fields"),
    # a field the config never reads is a mistake, whether given as an override or in [...]
    (lambda: sj.preset("sac", policy_delay=3), "policy_delay=3 is never read here"),
    (lambda: sj.preset("snac[exploration_noise=0.3]"), "read only by algos 'td3' and 'ddpg'"),
    (lambda: sj.preset("td3", init_alpha=0.1), "init_alpha=0.1 is never read here"),
    (lambda: sj.preset("sn_ddpg", log_std_min=-5.0), "read only by algo 'sac'"),
    (lambda: sj.preset("sac", alpha_lr=1e-3), "read only with autotune_alpha=True"),
    (lambda: sj.preset("snac[target_entropy=-3]"), "target_entropy=-3.0 is never read here"),
    (lambda: sj.preset("sac[lipschitz=2]"), "sac normalises no layer, so it never reads lip"),
    (lambda: sj.preset("td3[lipschitz_steps=10]"), "td3 normalises no layer"),
    (
      lambda: sj.preset("snac[lipschitz_steps=100]"),
      "lipschitz_steps=100 is never read here: it is read only with lipschitz_schedule linear",
    ),
    (lambda: sj.preset("snac_2[-3,-2]", sn_layers=(-1,)), "'snac_2[-3,-2]' names its norm"),
    (lambda: sj.preset("sn_td3[-2][tau=0.1]", sn_layers=()), "sn_layers=() contradicts it"),
    (lambda: sj.preset("sac_2", hidden_layers=3), "'sac_2' names its hidden_layers (2); hidden"),
    (lambda: sj.preset("snac_2[-1]", hidden_layers=4), "hidden_layers=4 contradicts it"),
    (lambda: sj.preset("snac_one", n_critics=2), "'snac_one' names its n_critics (1)"),
    (lambda: sj.preset("td3", algo="sac"), "'td3' names its algo ('td3'); algo='sac' contra"),
    (lambda: sj.make_agent(sj.AgentConfig(algo="ppo"), 3, 1), "unknown algo 'ppo'"),
    (lambda: sj.make_agent(sj.AgentConfig(width=0), 3, 1), "width must be"),
    (lambda: sj.make_agent(sj.AgentConfig(sn_layers=(-4,)), 3, 1), "outside the network"),
    (lambda: sj.make_agent(sj.AgentConfig(sn_layers=-2), 3, 1), "sn_layers must be a tuple"),
    (lambda: sj.make_agent(sj.AgentConfig(critic_sn_layers=[1]), 3, 1), "critic_sn_layers must"),
    (
      lambda: sj.make_agent(sj.AgentConfig(sn_layers=(np.int64(-2),)), 3, 1),
      "must be a Python int",
    ),
    (lambda: sj.make_agent(sj.preset("sac"), 0, 1), "obs_size must be a positive integer"),
    (lambda: sj.make_agent(sj.preset("sac"), 3, -1), "action_size must be a positive"),
  ],
)
def test_bad_config_is_a_one_line_value_error(build, message):
  with pytest.raises(ValueError) as info:
    build()
  text = str(info.value)
  assert message in text and "\n" not in text


@pytest.mark.parametrize("config", ["snac", ["snac"], {"snac": 1}, 3, [sj.preset("sac"), None]])
def test_agent_config_that_is_not_one_is_a_one_line_type_error(config):
  from snac_jax.trainer import make_train

  for build in (lambda: sj.make_agent(config, 3, 1), lambda: make_train(config, sj.TrainConfig())):
    with pytest.raises(TypeError, match="^the agent config must be an AgentConfig or a sequ"):
      build()


@pytest.mark.parametrize(
  "fields, message",
  [
    (dict(seed="0"), "seed must be an integer from 0 to 4294967291, got '0'"),
    (dict(seed=1.5), "seed must be an integer from 0 to 4294967291, got 1.5"),
    (dict(seed=True), "seed must be an integer from 0 to 4294967291, got True"),
    (dict(seed=-1), "seed must be an integer from 0 to 4294967291, got -1"),
    (dict(seed=2**64), "seed must be an integer from 0 to 4294967291"),
    (dict(seed=2**32 - 1, seeds=2), "seed must be an integer from 0 to 4294967294"),
    (dict(warmup=True), "warmup must be a non-negative integer, got True"),
    (dict(keep=True), "keep must be a positive integer, got True"),
    (dict(pad_depths="yes"), "pad_depths must be True or False, got 'yes'"),
  ],
)
def test_bad_train_config_is_a_one_line_value_error(fields, message):
  with pytest.raises(ValueError) as info:
    validate_train(TrainConfig(**fields))
  text = str(info.value)
  assert message in text and "\n" not in text


def test_a_warmup_that_leaves_no_update_is_refused_for_training_only():
  fields = dict(steps=400, num_envs=2, log_every=200, eval_every=200)
  assert check_updates(TrainConfig(**fields, warmup=398)).warmup == 398
  config = validate_train(TrainConfig(**fields, warmup=400))  # make_train builds it
  with pytest.raises(ValueError) as info:
    check_updates(config)
  assert str(info.value) == (
    "warmup (400) leaves no update: the last iteration starts at step 398 (of 400 steps)"
  )
  with pytest.raises(ValueError, match=r"^warmup \(400\) leaves no update"):
    Run(sj.preset("sac", width=4), config)


def test_the_largest_seed_keeps_every_key_distinct():
  assert (jax.random.PRNGKey(2**32) == jax.random.PRNGKey(0)).all()  # why seeds stop there
  config = validate_train(TrainConfig(seed=2**32 - 3, seeds=3))
  keys = {tuple(k) for k in np.asarray(seed_keys(config)).tolist()}
  assert len(keys) == 3 and tuple(np.asarray(jax.random.PRNGKey(0)).tolist()) not in keys


def test_numpy_integer_sizes_are_sizes():
  agent = sj.make_agent(sj.preset("sac", width=4), np.int64(3), np.int32(2))
  state = agent.init(jax.random.key(0))
  assert agent.act(state, np.zeros(3, np.float32), None, deterministic=True).shape == (2,)
