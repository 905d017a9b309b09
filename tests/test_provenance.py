"""Version and code fingerprint: one version source, bumped with the changelog; the fingerprint tells code apart."""
from __future__ import annotations

import re
import shutil
import tomllib
from importlib import metadata
from pathlib import Path

import simsensors as ss
from simsensors.provenance import code_fingerprint, source_fingerprint

ROOT = Path(__file__).resolve().parents[1]


def test_version_has_one_source_and_the_changelog_names_it():
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert ss.__version__ == metadata.version("simsensors") == declared, \
        "the installed metadata lags pyproject.toml: reinstall (bash setup.sh --no-demo)"
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\]", (ROOT / "CHANGELOG.md").read_text(), flags=re.M)
    assert releases and releases[0] == declared, f"CHANGELOG.md's newest release {releases[:1]} is not {declared}"


def test_fingerprint_changes_with_any_source_edit_and_only_then(tmp_path):
    copy = tmp_path / "simsensors"
    shutil.copytree(ROOT / "simsensors", copy, ignore=shutil.ignore_patterns("__pycache__"))
    original = source_fingerprint(copy)
    assert re.fullmatch(r"[0-9a-f]{16}", original)
    assert original == source_fingerprint(ROOT / "simsensors")
    assert len(code_fingerprint()) == 16                            # this process's (cached once per process)
    (copy / "README.txt").write_text("not code")                    # non-Python files do not count
    assert source_fingerprint(copy) == original
    f = copy / "sensors" / "ideal.py"
    f.write_text(f.read_text() + "\n# an edit\n")
    edited = source_fingerprint(copy)
    assert edited != original
    f.rename(copy / "sensors" / "ideal2.py")                        # same bytes, another file name
    assert source_fingerprint(copy) not in (edited, original)
