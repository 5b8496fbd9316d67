"""The README's example runs as written."""

import pathlib
import re

import pytest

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
