"""Learning on MJX: sac and snac, td3 and sn_td3 solve the CPU pendulum.

Each pair is its own class, so pytest-xdist (--dist loadscope) may give each a worker. The
runs are execution-bound, so each trains in its own process at XLA's default optimisation
(the suite compiles at level 0).
"""

import json
import subprocess
import sys

import pytest
from helpers import checkout_env, default_optimisation

LEARN = r"""
import json, sys
import snac_jax as sj
from snac_jax.config import TrainConfig
from snac_jax.run import train

names, steps = sys.argv[1].split(","), int(sys.argv[2])
config = TrainConfig(
  env="inverted_pendulum", steps=steps, seeds=2, num_envs=4, utd=1, warmup=1000,
  eval_every=5000, log_every=5000, buffer_size=steps, batch_size=128,
)
# Adam at 1e-3 (not 3e-4) lets a 64-wide net on a CPU solve the task in this budget; batches
# of 128 (not 256) take about two thirds of the time (the TD3 pair: 98 s against 143 s of
# training, both solved from 30k on, on the 2-core CPU of 2026-12-18).
agents = [sj.preset(name, width=64, actor_lr=1e-3, critic_lr=1e-3) for name in names]
print("RESULT" + json.dumps(train(agents, config)))
"""


def assert_learns(names: tuple[str, ...], steps: int) -> None:
  """Two seeds of each of `names` in one program of `steps` steps: every seed's final
  deterministic return reaches 900 (of 1000)."""
  proc = subprocess.run(
    [sys.executable, "-c", LEARN, ",".join(names), str(steps)],
    capture_output=True,
    text=True,
    timeout=1200,
    env=default_optimisation(checkout_env()),
  )
  assert proc.returncode == 0, proc.stderr[-3000:]
  (line,) = [l for l in proc.stdout.splitlines() if l.startswith("RESULT")]
  summaries = json.loads(line.removeprefix("RESULT"))
  assert len(summaries) == len(names)
  for name, summary in zip(names, summaries):
    print(name, summary)
    assert summary["steps"] == steps and len(summary["final_return"]) == 2
    assert min(summary["final_return"]) >= 900, (name, summary["final_return"])


@pytest.mark.slow
class TestSacPair:
  def test_sac_and_snac_learn_the_pendulum_in_20k_steps(self):
    assert_learns(("sac", "snac"), 20_000)


@pytest.mark.slow
class TestTd3Pair:
  def test_td3_and_sn_td3_learn_the_pendulum_in_40k_steps(self):
    """The TD3 pair is given more steps: at 20k sn_td3's seeds 0 and 1 stood at 139 and 120
    in the CI run of 2026-12-17, and in a four-seed run of the pair on a 2-core CPU the
    last seed reached 1000 at 35k (batches of 256). With this test's batches of 128 (a
    2-core CPU, 2026-12-18) they stood at 190 and 99 at 20k, 1000 and 167 at 25k, and at
    1000 from 30k on."""
    assert_learns(("td3", "sn_td3"), 40_000)
