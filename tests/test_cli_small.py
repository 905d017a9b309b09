"""Small command-line behaviours: --version, a closed pipe, a hint for a mistyped sensor name."""
from __future__ import annotations

import subprocess
import sys

import pytest

import simsensors as ss
from simsensors.cli import main
from simsensors.provenance import code_fingerprint


def test_version_names_the_package_version_and_the_code(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"simsensors {ss.__version__} (code fingerprint {code_fingerprint()})"


def test_a_closed_pipe_ends_the_listing_quietly():
    """`simsensors scenes | head -1`: the reader closes the pipe after one line; no traceback, exit 128 + SIGPIPE."""
    # far more names than a pipe buffer holds, so the writer is still writing when the reader leaves
    code = ("import sys, simsensors.cli as c; c.list_scenes = lambda: [f'scene_{i}' for i in range(300000)]; "
            "sys.exit(c.main(['scenes', '--quiet']))")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = p.stdout.readline()
    p.stdout.close()                                   # the reader goes away after one line
    err = p.stderr.read().decode()
    rc = p.wait(timeout=120)
    assert first.strip() and "Traceback" not in err and "BrokenPipeError" not in err, err
    assert rc == 141


def test_a_mistyped_sensor_name_gets_a_suggestion(tmp_path, capsys):
    assert main(["render", "board_demo", "--sensor", "d451", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did you mean 'd415'?" in err[0]
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match="did you mean 'oak_d_lite'"):
        ss.make_sensor("oak_d_lit")
