"""snac_jax.policy: a run's actor on its own, saved, loaded and acting as the agent does."""

import re

import jax
import numpy as np
import pytest

import snac_jax as sj
from snac_jax import policy


@pytest.mark.parametrize("name", ["snac", "sac", "sn_td3", "ddpg", "snac_2[-3,-2]"])
def test_a_saved_policy_acts_as_its_agent(tmp_path, name):
  # One agent of two configs, as the trainer groups them: the policy of the second member
  # (which normalises no layer, or other layers) keeps the group's vectors.
  config = sj.preset(name, width=16)
  other = sj.preset(
    "sac" if config.algo == "sac" else config.algo, width=16, hidden_layers=config.hidden_layers
  )
  agent = sj.make_agent([other, config], obs_size=3, action_size=2)
  state = agent.init(jax.random.key(0), 1)
  path = policy.save(
    policy.from_agent_state(state, config, 3, 2, env="x", seed=4, step=7), tmp_path / "p.msgpack"
  )
  loaded = sj.load_policy(path)
  assert loaded.config == config and (loaded.obs_size, loaded.action_size) == (3, 2)
  assert dict(loaded.info) == {"env": "x", "seed": 4, "step": 7}
  obs = jax.random.normal(jax.random.key(1), (5, 3))
  key = jax.random.key(2)
  for deterministic in (True, False):
    want = jax.jit(lambda s, o, k, d=deterministic: agent.act(s, o, k, deterministic=d))
    got = jax.jit(sj.Policy.act, static_argnums=3)
    assert (want(state, obs, key) == got(loaded, obs, key, deterministic)).all()
  assert not list(tmp_path.glob("*.tmp"))  # written atomically


def test_a_state_that_is_not_the_configs_is_refused_before_a_file_is_written():
  config = sj.preset("snac", width=8)
  agent = sj.make_agent(config, obs_size=3, action_size=2)
  state = agent.init(jax.random.key(0))
  seeds = jax.vmap(agent.init)(jax.random.split(jax.random.key(0), 2))
  td3 = sj.make_agent(sj.preset("td3", width=8), obs_size=3, action_size=2)
  sac = sj.preset("sac", width=8)
  for args, cause in [
    (
      (seeds, config, 3, 2),
      r"\(one run's state, not vmapped\?\): its arrays have a leading axis of 2 runs$",
    ),
    ((state, sj.preset("snac", width=8, hidden_layers=2), 3, 2), '"/layer2"'),
    ((state, config, 4, 2), "expected to generate shape"),
    ((td3.init(jax.random.key(0)), config, 3, 2), '"/log_std"'),
    # parameters Flax would ignore, and layers normalised otherwise than the config says
    (
      (sj.make_agent(sj.preset("sac_2", width=8), 3, 2).init(jax.random.key(0)), sac, 3, 2),
      "its layers are layer0, layer1, layer2, log_std, mean, the config's layer0, layer1, log_",
    ),
    ((state, sj.preset("td3", width=8), 3, 2), "the config's layer0, layer1, mean$"),
    (
      (state, sac, 3, 2),
      r"it normalises its linear layers \[1\], the config \[\]$",
    ),
  ]:
    with pytest.raises(
      ValueError, match=r"^the agent state's actor is not one of this config"
    ) as e:
      policy.from_agent_state(*args)
    assert re.search(cause, str(e.value)) and "\n" not in str(e.value), e.value
  with pytest.raises(ValueError, match=r"^info step=np.int64\(3\) is not JSON"):
    policy.from_agent_state(state, config, 3, 2, step=np.int64(3))


def test_damaged_missing_and_newer_files_are_one_line_errors(tmp_path):
  agent = sj.make_agent(sj.preset("sac", width=8), obs_size=2, action_size=1)
  good = policy.from_agent_state(agent.init(jax.random.key(0)), sj.preset("sac", width=8), 2, 1)
  path = policy.save(good, tmp_path / "p.msgpack")
  data = path.read_bytes()
  (tmp_path / "cut.msgpack").write_bytes(data[: len(data) // 2])
  (tmp_path / "other.msgpack").write_bytes(b"not a policy")
  for name, kind, message in [
    ("cut.msgpack", ValueError, "is not a snac_jax policy file (damaged or truncated)"),
    ("other.msgpack", ValueError, "is not a snac_jax policy file"),
    ("none.msgpack", FileNotFoundError, "does not exist"),
    (".", IsADirectoryError, "is a directory, not a policy file"),
  ]:
    with pytest.raises(kind, match=re.escape(message)) as error:
      sj.load_policy(tmp_path / name)
    assert str(tmp_path / name) in str(error.value) and "\n" not in str(error.value)
  with pytest.raises(ValueError, match=r"^obs has shape \(4, 3\), expected \(\.\.\., 2\)$"):
    good.act(jax.numpy.zeros((4, 3)))  # a task of 3 numbers per observation, not 2
  from flax import serialization

  record = serialization.msgpack_restore(data)
  (tmp_path / "new.msgpack").write_bytes(serialization.msgpack_serialize(record | {"version": 99}))
  with pytest.raises(ValueError, match="version 99; this snac_jax reads version 2 and older"):
    sj.load_policy(tmp_path / "new.msgpack")
  for version in ({}, {"version": "2"}):  # a header without an integer version
    header = {k: v for k, v in record.items() if k != "version"} | version
    (tmp_path / "odd.msgpack").write_bytes(serialization.msgpack_serialize(header))
    with pytest.raises(ValueError, match=r"odd.msgpack is not a snac_jax policy file \(damaged"):
      sj.load_policy(tmp_path / "odd.msgpack")
  # One flipped bit in the record (msgpack would read it back as a changed number).
  body = bytearray(record["record"])
  body[len(body) // 2] ^= 0x01
  flipped = serialization.msgpack_serialize(record | {"record": bytes(body)})
  (tmp_path / "flip.msgpack").write_bytes(flipped)
  with pytest.raises(ValueError) as error:
    sj.load_policy(tmp_path / "flip.msgpack")
  assert str(error.value) == (
    f"{tmp_path / 'flip.msgpack'} is damaged: its record differs from the CRC-32 written with it"
  )
  # A version-1 file (the record's fields at the top, no CRC-32) still loads.
  old = serialization.msgpack_restore(record["record"]) | {"format": "snac_jax.policy"}
  (tmp_path / "v1.msgpack").write_bytes(serialization.msgpack_serialize(old | {"version": 1}))
  assert sj.load_policy(tmp_path / "v1.msgpack").config == good.config


@pytest.mark.parametrize("name", ["sac", "td3"])
def test_sampling_without_a_key_is_a_one_line_error(name):
  config = sj.preset(name, width=8)
  agent = sj.make_agent(config, obs_size=2, action_size=1)
  good = policy.from_agent_state(agent.init(jax.random.key(0)), config, 2, 1)
  assert good.act(jax.numpy.zeros(2)).shape == (1,)  # deterministic: no key needed
  with pytest.raises(ValueError, match="^act with deterministic=False draws from key: pass one$"):
    good.act(jax.numpy.zeros(2), deterministic=False)  # was JAX's "unexpected PRNG key type"
  # The agent's act alike: the mean action needs no key, a sample does.
  state = agent.init(jax.random.key(0))
  mean = agent.act(state, jax.numpy.zeros(2), deterministic=True)
  assert jax.numpy.array_equal(mean, good.act(jax.numpy.zeros(2)))
  with pytest.raises(ValueError, match="^act with deterministic=False draws from key: pass one$"):
    agent.act(state, jax.numpy.zeros(2))


def test_stacked_seeds_act_as_each_alone():
  config = sj.preset("snac", width=8)
  agent = sj.make_agent(config, obs_size=2, action_size=1)
  seeds = [
    policy.from_agent_state(agent.init(jax.random.key(s)), config, 2, 1, env="hopper", seed=s)
    for s in (0, 1, 2)
  ]
  stacked = policy.stack(seeds)
  # What the seeds share, then each one's own info.
  assert stacked.info == (("env", "hopper"), ("members", tuple(p.info for p in seeds)))
  obs = jax.random.normal(jax.random.key(9), (3, 5, 2))
  together = jax.jit(jax.vmap(policy.Policy.act))(stacked, obs)
  for i, p in enumerate(seeds):
    np.testing.assert_allclose(together[i], p.act(obs[i]), rtol=1e-6, atol=1e-7)
  assert not np.allclose(together[0], together[1])
  with pytest.raises(ValueError, match=r"^this policy is stacked \(3 policies\): act with jax"):
    stacked.act(obs[0])  # was Flax's ScopeParamShapeError
  with pytest.raises(ValueError, match="a policy file holds one policy; this one is stacked"):
    policy.save(stacked, "unwritten.msgpack")
  other = sj.preset("snac", width=8, actor_lr=1e-3)  # one of a sweep: the same network
  swept = sj.make_agent(other, obs_size=2, action_size=1).init(jax.random.key(0))
  differ = r"^stack takes policies of one agent config: policies 0 and 1 differ in actor_lr "
  with pytest.raises(ValueError, match=differ + r"\(0.0003 and 0.001\)$"):
    policy.stack([seeds[0], policy.from_agent_state(swept, other, 2, 1)])


def test_evaluate_compiles_once_per_network_and_plays_stacked_seeds_each_alone():
  # Seeds and sweep runs of one network share one compiled act and evaluation; a stack of
  # seeds plays each from its own resets; every episode's return comes back.
  config = sj.preset("snac", width=8)
  agent = sj.make_agent(config, obs_size=4, action_size=1)
  task = dict(env="inverted_pendulum", episode_length=30, fast_solver=True, step=0)
  seeds = [
    policy.from_agent_state(agent.init(jax.random.key(s)), config, 4, 1, seed=s, **task)
    for s in (0, 1)
  ]
  swept = sj.preset("snac", width=8, actor_lr=1e-3, lipschitz=2.0)
  runs = seeds + [
    policy.from_agent_state(agent.init(jax.random.key(5)), swept, 4, 1, seed=5, **task)
  ]
  assert len({p.network for p in runs}) == 1 and len({p.config for p in runs}) == 2
  before = policy._evaluation.cache_info()
  alone = [policy.evaluate(p, 3) for p in runs]
  after = policy._evaluation.cache_info()
  assert (after.misses - before.misses, after.hits - before.hits) == (1, 2)
  acts = policy._act._cache_size()
  for p in runs:
    p.act(np.zeros(4, np.float32))
  assert policy._act._cache_size() == acts + 1
  for one in alone:
    assert len(one["eval/returns"]) == 3 and all(0 < r <= 30 for r in one["eval/returns"])
    np.testing.assert_allclose(np.mean(one["eval/returns"]), one["eval/return"], rtol=1e-6)
    np.testing.assert_allclose(np.std(one["eval/returns"]), one["eval/return_std"], rtol=1e-5)
  assert alone[0]["eval/returns"] != alone[1]["eval/returns"]  # their own resets and actors
  together = policy.evaluate(policy.stack(seeds), 3)
  for name, values in together.items():
    np.testing.assert_allclose(values, [one[name] for one in alone[:2]], rtol=1e-6)
  # From one key, every member plays the resets it plays alone from that key.
  key = jax.random.key(7)
  keyed = policy.evaluate(policy.stack(seeds), 3, key)["eval/returns"]
  np.testing.assert_allclose(keyed, [policy.evaluate(p, 3, key)["eval/returns"] for p in seeds])
  with pytest.raises(ValueError, match=r"they differ in eval_episodes: \[3, 5\]$"):
    policy.evaluate(
      policy.stack(
        [p.replace(info=p.info + (("eval_episodes", e),)) for p, e in zip(seeds, (3, 5))]
      )
    )
  with pytest.raises(ValueError, match=r"^this policy is stacked \(1 policy\)"):
    policy.stack(seeds[:1]).act(np.zeros(4, np.float32))


def test_td3_policies_of_any_exploration_noise_share_one_evaluation():
  # Their deterministic actions never read the noise (a TD3 sweep over it).
  task = dict(env="inverted_pendulum", episode_length=30, fast_solver=True, step=0, seed=0)
  runs = []
  for noise in (0.1, 0.2):
    config = sj.preset("td3", width=8, exploration_noise=noise)
    state = sj.make_agent(config, obs_size=4, action_size=1).init(jax.random.key(0))
    runs.append(policy.from_agent_state(state, config, 4, 1, **task))
  before = policy._evaluation.cache_info()
  returns = [policy.evaluate(p, 1)["eval/returns"] for p in runs]
  after = policy._evaluation.cache_info()
  assert (after.misses - before.misses, after.hits - before.hits) == (1, 1)
  assert returns[0] == returns[1]  # one actor, deterministic: the noise changes nothing


def test_evaluate_names_what_it_lacks_before_building_the_task():
  config = sj.preset("sac", width=8)
  state = sj.make_agent(config, obs_size=2, action_size=1).init(jax.random.key(0))
  bare = policy.from_agent_state(state, config, 2, 1, env="inverted_pendulum", seed=0)
  with pytest.raises(ValueError, match="^evaluate needs the policy's env, episode_length, fast_s"):
    policy.evaluate(bare)  # was KeyError: 'episode_length'
  with pytest.raises(ValueError, match="lacks episode_length, fast_solver$"):
    policy.evaluate(bare, key=jax.random.key(0))
  for episodes in (0, 1.5):
    with pytest.raises(ValueError, match=f"^episodes must be a positive integer, got {episodes}$"):
      policy.evaluate(bare, episodes)
