import pathlib
import shutil

import snac_jax
from snac_jax import versions
from snac_jax.run import HostState


def test_the_code_digest_follows_the_sources_alone(tmp_path):
  package = pathlib.Path(snac_jax.__file__).parent
  copy = tmp_path / "snac_jax"
  shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
  (copy / "notes.txt").write_text("not a source")
  (copy / ".#run.py").symlink_to("nowhere")  # an editor's lock: a link to nothing
  (copy / ".ipynb_checkpoints").mkdir()
  (copy / ".ipynb_checkpoints" / "run-checkpoint.py").write_text("x = 1\n")
  assert versions.source_digest(copy) == versions.code_digest()
  run = copy / "run.py"
  run.write_text(run.read_text() + "\n")
  edited = versions.source_digest(copy)
  assert edited != versions.code_digest()
  run.rename(copy / "agents" / "run.py")
  assert versions.source_digest(copy) not in (edited, versions.code_digest())


def test_versions_name_the_installed_libraries():
  recorded = versions.versions()
  assert set(recorded) == {"code", "python", *versions.LIBRARIES}
  assert recorded["jax"] == __import__("jax").__version__
  assert recorded["numpy"] == __import__("numpy").__version__
  assert all(v is None or isinstance(v, str) for v in recorded.values())


def test_sessions_of_other_versions_are_named_in_order():
  one = {"code": "aaa", "jax": "0.11.2", "jax-cuda13-plugin": None}
  two = one | {"code": "bbb", "jax-cuda13-plugin": "0.11.2"}
  assert versions.session_versions([{"step": 0, **one}, {"step": 500, **one}]) == one
  assert versions.session_versions(
    [{"step": 0, **one}, {"step": 500, **two}, {"step": 900, **one}]
  ) == {
    "code": "aaa then bbb",
    "jax": "0.11.2",
    "jax-cuda13-plugin": "not installed then 0.11.2",
  }
  assert versions.session_versions([]) == {}
  # A checkpoint from before sessions were recorded reads as one session of no record; a
  # field one session lacks is unrecorded there; a digest that could not be read, unreadable.
  assert versions.session_versions([{"step": 0}, {"step": 500, **one}]) == {
    "code": "unrecorded then aaa",
    "jax": "unrecorded then 0.11.2",
    "jax-cuda13-plugin": "unrecorded then not installed",
  }
  later = {"step": 900, "code": None, "jax": "0.11.2", "numpy": "2.0"}
  assert versions.session_versions([{"step": 0, **one}, later]) == {
    "code": "aaa then unreadable",
    "jax": "0.11.2",
    "jax-cuda13-plugin": "not installed then unrecorded",
    "numpy": "unrecorded then 2.0",
  }


def test_a_checkpoint_from_before_sessions_were_recorded_reads_as_one_of_no_record():
  counters = {"episode_sum": [0.0], "episode_count": [0]}
  old = HostState.from_dict({"step": 200, **counters}, "ckpt/200")
  assert old.sessions == [{"step": 0}]
  assert HostState.from_dict({"step": 0, **counters}, "ckpt/0").sessions == []
  now = HostState.from_dict({"step": 200, **counters, "sessions": [{"step": 0, "code": "a"}]}, "c")
  assert now.sessions == [{"step": 0, "code": "a"}]
