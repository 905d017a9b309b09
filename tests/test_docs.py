"""The worked examples of ``docs/architecture.md`` run, so the docs cannot rot.

Every fenced ``python`` block that directly follows a line ``<!-- run -->`` is executed, each in a fresh
module of its own (registered in ``sys.modules``, so a block may register a sensor as ``f"{__name__}:Class"``),
in a temporary working directory. What a block registers (sensors, object kinds, materials) is removed
again afterwards, so the examples leave no trace in the other tests.
"""
from __future__ import annotations

import importlib.machinery
import re
import sys
import types
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"
MARK = "<!-- run -->"


def runnable_blocks(text: str) -> list[tuple[int, str]]:
    """``(line number of the opening fence, code)`` of every ```python block marked runnable."""
    lines = text.splitlines()
    blocks, i = [], 0
    while i < len(lines):
        if lines[i].strip() == MARK:
            j = i + 1
            if j >= len(lines) or lines[j].strip() != "```python":
                raise AssertionError(f"{DOC.name}:{i + 1}: {MARK} must be followed directly by a ```python fence")
            k = j + 1
            while k < len(lines) and lines[k].strip() != "```":
                k += 1
            if k == len(lines):
                raise AssertionError(f"{DOC.name}:{j + 1}: unclosed ```python block")
            blocks.append((j + 1, "\n".join(lines[j + 1:k]) + "\n"))
            i = k
        i += 1
    return blocks


def _registries() -> list[dict]:
    """The package's name registries a block may add to (whichever exist in this layout)."""
    out = []
    for mod, attr in (("simsensors.sensors", "_REGISTRY"), ("simsensors.scene.objects", "_KINDS"),
                      ("simsensors.scene.materials", "_REGISTRY")):
        try:
            d = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError):
            continue
        if isinstance(d, dict):
            out.append(d)
    return out


BLOCKS = runnable_blocks(DOC.read_text(encoding="utf-8")) if DOC.is_file() else []
_BEFORE = [(d, dict(d)) for d in _registries()]     # the registries before any example ran


def test_the_architecture_doc_has_its_four_worked_examples():
    assert DOC.is_file(), f"{DOC} is missing"
    assert len(BLOCKS) >= 4, f"expected at least 4 runnable examples in {DOC.name}, found {len(BLOCKS)}"


def test_block_extraction():
    text = "x\n<!-- run -->\n```python\na = 1\n```\n```python\nnot run\n```\n<!-- run -->\n```python\nb = 2\n```\n"
    assert runnable_blocks(text) == [(3, "a = 1\n"), (10, "b = 2\n")]
    with pytest.raises(AssertionError):
        runnable_blocks("<!-- run -->\ntext\n```python\n```\n")


def _block_id(line: int) -> str:
    """The heading above a block (``adding-a-sensor``), for readable test ids."""
    lines = DOC.read_text(encoding="utf-8").splitlines()[:line]
    heading = next((t for t in reversed(lines) if t.startswith("#")), f"line {line}")
    return re.sub(r"[^a-z0-9]+", "-", heading.lstrip("#").strip().lower()).strip("-")


@pytest.mark.parametrize("line, code", BLOCKS, ids=[_block_id(n) for n, _ in BLOCKS])
def test_worked_example_runs(line, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    name = f"simsensors_docs_example_{line}"
    mod = types.ModuleType(name)
    mod.__spec__ = importlib.machinery.ModuleSpec(name, None)
    mod.__file__ = f"{DOC}:{line}"
    saved = [(d, dict(d)) for d in _registries()]
    sys.modules[name] = mod
    try:
        exec(compile(code, f"{DOC.name}:{line}", "exec"), mod.__dict__)
    finally:
        sys.modules.pop(name, None)
        for d, before in saved:
            d.clear()
            d.update(before)


def test_the_examples_leave_the_registries_as_they_found_them():
    for d, before in _BEFORE:
        assert d == before


def test_no_work_log_or_machine_paths_in_the_docs():
    """The docs are for people: no session diary ("stop N") and no paths of one machine."""
    root = DOC.parent.parent
    pattern = re.compile(r"\bstop[ -]?\d+\b|/tmp/|/work/|/home/")
    for p in [*sorted((root / "docs").glob("*.md")), root / "NOTES.md", root / "CHANGELOG.md"]:
        if not p.is_file():
            continue
        for n, text in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            assert not pattern.search(text), f"{p.name}:{n}: {text.strip()}"
