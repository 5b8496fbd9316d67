"""The README's examples run as written."""

import json
import pathlib
import re

import pytest

from snac_jax import results

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"


@pytest.mark.slow
def test_readme_scan_vmap_example_runs():
  blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
  example = next(b for b in blocks if "jax.lax.scan" in b)
  namespace = {}
  exec(compile(example, str(README), "exec"), namespace)
  assert namespace["critic_loss"].shape == (4, 200)
  loss = namespace["critic_loss"]
  assert float(loss[:, -20:].mean()) < float(loss[:, :20].mean())
  assert namespace["action"].shape == (1,)


@pytest.mark.slow
def test_readme_several_agents_example_writes_a_run_directory_per_agent(tmp_path, monkeypatch):
  blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
  example = next(b for b in blocks if "RunLogger(" in b)
  monkeypatch.chdir(tmp_path)
  namespace = {}
  exec(compile(example, str(README), "exec"), namespace)
  assert [len(s["final_return"]) for s in namespace["summaries"]] == [2, 2]
  for name in ("snac", "sac"):
    run = tmp_path / "runs" / "pendulum" / name
    assert json.loads((run / "config.json").read_text())["algo"] == name
    lines = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
    assert [(l["step"], l["seed"]) for l in lines] == [(200, 0), (200, 1), (400, 0), (400, 1)]
    assert (run / "summary.json").is_file() and (run / "policy" / "seed1.msgpack").is_file()
    assert results.load_run(run).algo == name  # what experiments/compare.py reads


def test_readme_preset_table_counts_are_param_count():
  import jax

  import snac_jax as sj

  rows = re.findall(
    r"^\| (`[^|]+`) \| [^|]+ \|.* \| ([\d,]+) \| ([\d,]+) \|$", README.read_text(), re.M
  )
  assert len(rows) >= 10, rows
  for names, actor, critics in rows:
    for name in re.findall(r"`([^`]+)`", names):
      state = sj.make_agent(sj.preset(name), obs_size=11, action_size=3).init(jax.random.key(0))
      cfg = sj.preset(name)
      given = {"actor": int(actor.replace(",", "")), "critics": int(critics.replace(",", ""))}
      assert sj.param_count(state) == given == by_hand(cfg, 11, 3), name


def by_hand(cfg, obs: int, act: int) -> dict:
  """Kernels and biases of the dense layers: an input layer, `hidden_layers` width x width
  layers, and SAC's mean and log-std heads (TD3's one action head) or a critic's value."""
  w, hidden = cfg.width, cfg.hidden_layers * (cfg.width**2 + cfg.width)
  heads = 2 if cfg.algo == "sac" else 1
  actor = obs * w + w + hidden + heads * (w * act + act)
  critic = (obs + act) * w + w + hidden + w + 1
  return {"actor": actor, "critics": cfg.n_critics * critic}
