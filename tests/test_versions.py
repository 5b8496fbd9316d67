import pathlib
import shutil

import snac_jax
from snac_jax import versions


def test_the_code_digest_follows_the_sources_alone(tmp_path):
  package = pathlib.Path(snac_jax.__file__).parent
  copy = tmp_path / "snac_jax"
  shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
  (copy / "notes.txt").write_text("not a source")
  (copy / ".#run.py").symlink_to("nowhere")  # an editor's lock: a link to nothing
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
