import pathlib
import shutil

import snac_jax
from snac_jax import versions


def test_the_code_digest_follows_the_sources_alone(tmp_path):
  package = pathlib.Path(snac_jax.__file__).parent
  copy = tmp_path / "snac_jax"
  shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
  (copy / "notes.txt").write_text("not a source")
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
  assert all(isinstance(v, str) for v in recorded.values())
