"""Never lose a user's files (issue 28, the output side): ownership by format markers, one writer per output
directory, signals, damaged datasets, and a kill -9 at random points with resume compared bit for bit.

Every refusal is checked against the rule of the README: one line, exit code 2, and the directory tree
byte for byte as it was (:func:`snapshot`). Images are tiny (32 x 24) to keep the default run short."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import simsensors as ss
from simsensors._files import LOCK_FILE, LOCK_INFO_FILE, OutputError, output_lock
from simsensors.cli import main
from simsensors.dataset import DatasetError, write_dataset

SMALL = ["--param", "width=32", "--param", "height=24"]
ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def snapshot(root: Path) -> dict:
    """Every path below ``root`` (hidden ones included) with its bytes (files), its target (links) or None
    (directories): two equal snapshots mean nothing was created, removed or changed."""
    out = {}
    for p in sorted(Path(root).rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = os.readlink(p) if p.is_symlink() else (p.read_bytes() if p.is_file() else None)
    return out


def refused(argv, capsys) -> str:
    """Run the CLI in this process; assert exit code 2 and one line on stderr; return that line."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, (argv, rc, err)
    assert err.count("\n") == 1 and err.startswith("simsensors: error: "), (argv, err)
    return err.strip()


def render_argv(out, *extra, frames: int = 1, scene: str = "board_demo", sensor: str = "ideal"):
    return ["render", scene, "--sensor", sensor, *SMALL, "--frames", str(frames), "--out", str(out), "--quiet",
            *extra]


def cli_process(argv, **kw) -> subprocess.Popen:
    """``simsensors ARGV`` in a process of its own (SIGHUP at its default, whatever this one inherited)."""
    return subprocess.Popen([sys.executable, "-m", "simsensors.cli", *argv], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL), **kw)


def wait_for(predicate, timeout: float = 120.0, what: str = "") -> None:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


def frame_json(path: Path) -> dict:
    """A frame.json without its run times (the only bytes of a dataset that differ between two runs)."""
    meta = json.loads(path.read_text())
    meta["meta"].pop("timings_s", None)
    return meta


def assert_same_dataset(a: Path, b: Path) -> None:
    """The datasets in ``a`` and ``b`` hold the same files with the same bytes (frame.json: run times aside);
    hidden files (the lock, a damaged frame kept aside) are not part of a dataset."""
    def files(root):
        return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()
                      and not any(part.startswith(".") for part in p.relative_to(root).parts))
    assert files(a) == files(b)
    for rel in files(a):
        if rel.endswith("frame.json"):
            assert frame_json(a / rel) == frame_json(b / rel), rel
        else:
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


# --------------------------------------------------------------------------- 1. ownership by a format marker


USERS_FOLDERS = {
    "a web app's manifest": {"manifest.json": '{"name": "My PWA", "start_url": "/"}', "index.html": "<html>"},
    "only an index.html": {"index.html": "<html>"},
    "a manifest that is a JSON list": {"manifest.json": "[1, 2, 3]"},
    "a manifest that is not JSON": {"manifest.json": '{"format": "simsensors-da'},
    "another dataset format": {"manifest.json": '{"format": "simsensors-dataset/0"}', "frames/x.txt": "x"},
}


@pytest.mark.parametrize("case", sorted(USERS_FOLDERS))
def test_a_folder_that_is_no_dataset_is_refused_untouched(case, tmp_path, capsys):
    """Issue 28 case 1: a folder holding someone's manifest.json (or anything without the dataset's format
    marker) was taken over, and a failing first frame then deleted the user's manifest."""
    d = tmp_path / "site"
    for rel, text in USERS_FOLDERS[case].items():
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_text(text)
    before = snapshot(tmp_path)
    for argv in (render_argv(d), ["demo", "--out", str(d)]):
        assert str(d) in refused(argv, capsys)
        assert snapshot(tmp_path) == before, argv
    # an oversized image, whose first frame would fail: refused before any render (or by the image-size limit)
    refused(render_argv(d, "--param", "width=20000", "--param", "height=20000"), capsys)
    assert snapshot(tmp_path) == before
    with pytest.raises(DatasetError, match="not a simsensors dataset|format"):
        write_dataset(ss.load_scene("board_demo"), ss.make_sensor("ideal", width=32, height=24), d)
    assert snapshot(tmp_path) == before


def test_a_dataset_whose_frames_folder_is_a_file_is_refused_untouched(tmp_path, capsys):
    """Issue 28 case 4: exit 2, but the manifest and intrinsics this run did not write were deleted."""
    d = tmp_path / "ds"
    assert main(render_argv(d)) == 0
    shutil.rmtree(d / "frames")
    (d / "frames").write_text("not a folder")
    before = snapshot(tmp_path)
    assert "frames is not a directory" in refused(render_argv(d, frames=2), capsys)
    assert snapshot(tmp_path) == before


STUDY_FOLDERS = {
    ("thesis", "someone's run.json"): {"run.json": '{"name": "my run"}', "results.csv": "a,b\n1,2\n",
                                       "report.html": "<html>mine</html>"},
    ("pepper", "someone's study.json"): {"study.json": '{"study": "mine"}', "results.csv": "a\n1\n"},
    ("pepper", "someone's inputs.csv"): {"inputs.csv": "x,y\n", "report.html": "<html>"},
    ("thesis", "a status.csv and parts/"): {"status.csv": "key\n", "parts/a.json": "{}"},
    ("thesis", "the Pepper study's output"): {"study.json": '{"format": "simsensors-study/pepper/1"}'},
    ("pepper", "a simsensors dataset"): {"manifest.json": '{"format": "simsensors-dataset/1"}'},
}


@pytest.mark.parametrize("study, case", sorted(STUDY_FOLDERS))
def test_a_study_into_a_folder_without_its_marker_is_refused_untouched(study, case, tmp_path, capsys):
    """Issue 28 case 3: a folder that merely contained a run.json (Pepper: study.json or inputs.csv) was taken
    for an earlier study and the user's run.json, results.csv and report.html were overwritten."""
    d = tmp_path / "mine"
    for rel, text in STUDY_FOLDERS[study, case].items():
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_text(text)
    before = snapshot(tmp_path)
    line = refused(["study", study, "--quick", "--out", str(d)], capsys)
    assert str(d) in line and ("holds no" in line or "holds the" in line or "holds a" in line)
    assert snapshot(tmp_path) == before
    if study == "thesis":
        refused(["study", "thesis", "--report-only", "--out", str(d)], capsys)
        assert snapshot(tmp_path) == before
        from simsensors.studies.thesis import run_thesis_study
        with pytest.raises(OutputError):
            run_thesis_study(d, sensors=["ideal"], progress=False)
        assert snapshot(tmp_path) == before


def test_a_study_of_an_older_simsensors_is_refused_with_a_message_that_says_so(tmp_path, capsys):
    d = tmp_path / "old"
    (d / "parts").mkdir(parents=True)
    (d / "run.json").write_text(json.dumps({"config": {"quick": True}, "n_units": 3, "finished": "2026-12-01"}))
    (d / "status.csv").write_text("key\n")
    (d / "results.csv").write_text("sensor\n")
    before = snapshot(tmp_path)
    for argv in (["study", "thesis", "--quick", "--out", str(d)],
                 ["study", "thesis", "--report-only", "--out", str(d)]):
        assert "older simsensors" in refused(argv, capsys)
    assert "the thesis study's output" in refused(["study", "pepper", "--quick", "--out", str(d)], capsys)
    assert snapshot(tmp_path) == before


def test_a_study_writes_its_marker_first_so_an_interrupted_one_is_recognised(tmp_path, monkeypatch):
    from simsensors.cli import _check_study_out
    from simsensors.studies.thesis import run as thesis_run

    def stopped(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(thesis_run, "_run_units", stopped)
    out = tmp_path / "new" / "study"
    with pytest.raises(KeyboardInterrupt):
        thesis_run.run_thesis_study(out, sensors=["ideal"], progress=False)
    info = json.loads((out / "run.json").read_text())
    assert info["format"] == "simsensors-study/thesis/1" and info["status"] == "running"
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE, "parts", "run.json"]     # the lock released
    _check_study_out(out, "thesis")                                                    # recognised: resumable
    with pytest.raises(Exception, match="pepper|thesis"):
        _check_study_out(out, "pepper")


def test_a_demo_replaces_only_its_own_files(tmp_path, capsys):
    d = tmp_path / "demo"
    assert main(["demo", "--out", str(d)]) == 0
    capsys.readouterr()
    marker = json.loads((d / "demo.json").read_text())
    assert marker["format"] == "simsensors-demo/1"
    (d / "notes.txt").write_text("mine")
    (d / ".demo-tmp-dead").mkdir()                                   # a killed demo's, which its lock info names
    (d / LOCK_INFO_FILE).write_text(json.dumps({"pid": 1, "writing": [".demo-tmp-dead"]}))
    (d / ".mine").mkdir()
    assert main(["demo", "--out", str(d)]) == 0                      # its own output: rewritten
    assert (d / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in d.iterdir() if p.name.startswith(".")) == [".mine", LOCK_FILE]
    (d / "demo.json").unlink()                                       # without the marker: not a demo folder
    before = snapshot(tmp_path)
    assert "holds no simsensors demo" in refused(["demo", "--out", str(d)], capsys)
    assert snapshot(tmp_path) == before


# --------------------------------------------------------------------------- over-long names, wrong shapes


def test_over_long_out_names_are_refused_with_one_line(tmp_path, capsys):
    """An --out name longer than the file system's NAME_MAX (255 bytes on Linux), or a path longer than
    PATH_MAX (4096), was exit 1 with an OSError."""
    long_name = tmp_path / ("x" * 300)
    long_path = tmp_path.joinpath(*["y" * 200] * 25)
    for out, limit in ((long_name, "NAME_MAX"), (long_path, "PATH_MAX"), (long_name / "sub", "NAME_MAX")):
        for argv in (render_argv(out), ["demo", "--out", str(out)], ["study", "thesis", "--quick", "--out", str(out)],
                     ["study", "pepper", "--quick", "--out", str(out)]):
            assert limit in refused(argv, capsys), argv
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("change", [{"frames": "abc"}, {"frames": -1}, {"frame_seeds": "x"}, {"scene": 5},
                                    {"seed": 1.5}, {"stream": "yes"}])
def test_a_manifest_of_the_wrong_shape_is_refused(change, tmp_path, capsys):
    """Valid JSON of the wrong shape in a manifest was exit 1 (a TypeError in the resume)."""
    d = tmp_path / "ds"
    assert main(render_argv(d)) == 0
    m = json.loads((d / "manifest.json").read_text())
    (d / "manifest.json").write_text(json.dumps({**m, **change}))
    before = snapshot(tmp_path)
    line = refused(render_argv(d, frames=2), capsys)
    assert "manifest.json is damaged" in line and next(iter(change)) in line
    assert snapshot(tmp_path) == before
    with pytest.raises(DatasetError, match="manifest.json is damaged"):
        ss.open_dataset(d)


# --------------------------------------------------------------------------- 2. one writer at a time


HOLDER = """
import sys
from simsensors._files import output_lock
with output_lock(sys.argv[1], "render"):
    print("held", flush=True)
    sys.stdin.read()
"""


def _hold_lock(d: Path) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(d)], env=ENV, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_writer_fails_at_once_naming_the_first_and_a_dead_ones_lock_is_no_obstacle(tmp_path, capsys):
    """Issue 28 case 2: the loser's clean-up removed the winner's manifest and intrinsics. Now the directory's
    lock refuses the second run at once, naming the first (pid, start time), and changes nothing; the lock of a
    killed run (kill -9: no clean-up ran) is released by the kernel, so it blocks nobody."""
    ds, st, demo = tmp_path / "ds", tmp_path / "st", tmp_path / "demo"
    assert main(render_argv(ds)) == 0
    st.mkdir()
    demo.mkdir()
    holders = {d: _hold_lock(d) for d in (ds, st, demo)}
    try:
        before = snapshot(tmp_path)
        info = json.loads((ds / LOCK_INFO_FILE).read_text())
        assert info["pid"] == holders[ds].pid and info["started"]
        for d, argv in ((ds, render_argv(ds, frames=2)), (demo, ["demo", "--out", str(demo)]),
                        (st, ["study", "thesis", "--quick", "--sensors", "ideal", "--out", str(st)]),
                        (st, ["study", "pepper", "--quick", "--out", str(st)])):
            t0 = time.monotonic()
            line = refused(argv, capsys)
            assert time.monotonic() - t0 < 10, "the second run waited for the lock"
            assert "in use by another simsensors run" in line and f"pid {holders[d].pid}" in line
            assert f"started {info['started']}" in line or d != ds
            assert snapshot(tmp_path) == before, argv
        with pytest.raises(DatasetError, match=f"pid {holders[ds].pid}"):
            write_dataset(ss.load_scene("board_demo"), ss.make_sensor("ideal", width=32, height=24), ds)
    finally:
        for p in holders.values():
            p.kill()
            p.wait()
    # killed holders: their info files are left, their locks gone with them
    assert json.loads((ds / LOCK_INFO_FILE).read_text())["pid"] == holders[ds].pid
    assert main(render_argv(ds, frames=2)) == 0
    assert len(ss.open_dataset(ds)) == 2 and not (ds / LOCK_INFO_FILE).exists()
    assert main(["demo", "--out", str(demo)]) == 0
    with output_lock(st, "test") as lock:
        assert lock.previous["pid"] == holders[st].pid


def test_two_renders_into_one_directory(tmp_path, capsys):
    """The race of issue 28: a larger render in the background and a small one started while it runs. The
    second is refused naming the first; the first completes its dataset."""
    d = tmp_path / "ds"
    first = cli_process(["render", "board_demo", "--sensor", "ideal", "--param", "width=160", "--param", "height=120",
                         "--frames", "5", "--out", str(d), "--quiet"])
    try:
        wait_for(lambda: (d / LOCK_INFO_FILE).exists() or first.poll() is not None, what="the first run's lock")
        line = refused(render_argv(d), capsys)
        assert f"pid {first.pid}" in line
        assert first.wait(timeout=120) == 0, first.stderr.read()
    finally:
        if first.poll() is None:
            first.kill()
    ds = ss.open_dataset(d)
    assert len(ds) == 5 and ds.manifest["sensor"]["params"]["width"] == 160
    assert all(f.depth_m.shape == (120, 160) for f in ds)


# --------------------------------------------------------------------------- 3. signals


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_a_signal_during_the_first_frame_leaves_nothing(sig, tmp_path):
    """SIGTERM or SIGHUP during the first frame left a manifest and an empty frames/ (SIGINT cleaned up): now
    each stops the run as Ctrl-C does (exit 128 + the signal) and the new dataset, with the folder the run
    created above it, is removed."""
    out = tmp_path / "new" / "ds"
    p = cli_process(["render", "board_demo", "--sensor", "ideal", "--param", "width=640", "--param", "height=480",
                     "--frames", "3", "--out", str(out)])
    try:
        # the manifest is written just before the first capture starts (whose first render compiles kernels)
        wait_for(lambda: (out / "manifest.json").exists() or p.poll() is not None, what="the manifest")
        assert not (out / "frames" / "000000").exists(), "the first frame was done before the signal: too fast"
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + sig, err
    assert err.strip().splitlines()[-1] == f"simsensors: interrupted ({signal.Signals(sig).name})"
    assert not (tmp_path / "new").exists(), sorted(str(q) for q in tmp_path.rglob("*"))


def test_sigterm_during_the_demo_and_sighup_during_a_study(tmp_path):
    demo = tmp_path / "demo"
    p = cli_process(["demo", "--out", str(demo)])
    try:
        wait_for(lambda: (demo / LOCK_INFO_FILE).exists() or p.poll() is not None, what="the demo's lock")
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + signal.SIGTERM, err
    assert not demo.exists()
    st = tmp_path / "study"
    p = cli_process(["study", "thesis", "--quick", "--sensors", "ideal", "--experiments", "board", "--out", str(st)])
    try:
        wait_for(lambda: (st / "run.json").exists() or p.poll() is not None, what="the study's run.json")
        p.send_signal(signal.SIGHUP)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + signal.SIGHUP, err
    assert json.loads((st / "run.json").read_text())["format"] == "simsensors-study/thesis/1"
    assert not (st / LOCK_INFO_FILE).exists()                  # the lock released by the clean-up
    from simsensors.cli import _check_study_out
    _check_study_out(st, "thesis")                             # an interrupted study: resumable


# --------------------------------------------------------------------------- 4. damaged datasets


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A 3-frame dataset of a noisy sensor (each frame's seed matters), written in one go."""
    d = tmp_path_factory.mktemp("ref") / "ds"
    write_dataset(ss.load_scene("board_demo"), ss.make_sensor("basler_tof", width=32, height=24), d, frames=3,
                  seed=7)
    return d


def _truncate(p: Path):
    p.write_bytes(p.read_bytes()[:-7])


def _flip(p: Path):
    b = bytearray(p.read_bytes())
    b[-1] ^= 0xFF
    p.write_bytes(bytes(b))


DAMAGE = {  # name: (damage frames/000001, what the reader says, does a resume capture it again)
    "npy deleted": (lambda f: (f / "depth_m.npy").unlink(), "depth_m.npy is missing", True),
    "npy truncated": (lambda f: _truncate(f / "truth_depth_m.npy"), "truth_depth_m.npy is damaged", True),
    "png truncated": (lambda f: _truncate(f / "invalid_reason.png"), "invalid_reason.png is damaged", True),
    "png emptied": (lambda f: (f / "instance_id.png").write_bytes(b""), "instance_id.png is damaged", True),
    "frame.json garbage": (lambda f: (f / "frame.json").write_text("{nope"), "frame.json cannot be read", True),
    "frame.json deleted": (lambda f: (f / "frame.json").unlink(), "frame.json is missing", True),
    "frame.json a list": (lambda f: (f / "frame.json").write_text("[]"), "not a JSON object", True),
    "frame deleted": (lambda f: shutil.rmtree(f), "frame 1 is missing", True),
    "frame is a file": (lambda f: (shutil.rmtree(f), f.write_text("x")), "frame 1 is missing", True),
    # same size, other bytes: the hash on reading finds it; a resume checks sizes only (for speed)
    "npy bytes flipped": (lambda f: _flip(f / "depth_m.npy"), "depth_m.npy is damaged (its SHA-256", False),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_a_damaged_frame_is_named_on_reading_and_captured_again_on_resume(case, reference, tmp_path):
    damage, message, recaptured = DAMAGE[case]
    d = tmp_path / "ds"
    shutil.copytree(reference, d)
    damage(d / "frames" / "000001")
    ds = ss.open_dataset(d)
    assert len(ds) == 3                               # what the dataset holds; frame 1 is damaged, not absent
    with pytest.raises(DatasetError, match="frame 1") as e:
        ds[1]
    assert message in str(e.value) and str(d) in str(e.value)
    with pytest.raises(DatasetError, match="frame 1"):
        list(ds)
    with pytest.raises(IndexError):
        ds[3]
    assert ds[0].seed == 7 and ds[-1].seed == 9 and ds[2].seed == 9
    sensor = ss.make_sensor("basler_tof", width=32, height=24)
    res = write_dataset(ss.load_scene("board_demo"), sensor, d, frames=3, seed=7)
    if not recaptured:
        assert res["written"] == 0
        return
    assert (res["written"], res["skipped"]) == (1, 2)
    assert_same_dataset(reference, d)
    for i in range(3):
        np.testing.assert_array_equal(ss.open_dataset(d)[i].depth_m, ss.open_dataset(reference)[i].depth_m)
    kept = [p.name for p in (d / "frames").iterdir() if p.name.startswith(".")]
    assert kept == ([".000001.damaged-1"] if case != "frame deleted" else [])      # kept aside, not deleted


def test_damaged_manifests_raise_dataset_errors(reference, tmp_path):
    d = tmp_path / "ds"
    shutil.copytree(reference, d)
    for text, message in (('{"format": "simsensors-da', "cannot be read"), ("[1, 2, 3]", "unsupported dataset format"),
                          (json.dumps({"format": "simsensors-dataset/1", "frames": "abc"}), "'frames' is 'abc'")):
        (d / "manifest.json").write_text(text)
        with pytest.raises(DatasetError, match=message):
            ss.open_dataset(d)
    (d / "manifest.json").unlink()
    with pytest.raises(DatasetError, match="no manifest.json"):
        ss.open_dataset(d)


# --------------------------------------------------------------------------- kill -9 at random points


KILL_SEEDS_FAST = (0, 1, 2, 3)          # the default run: four kill points
KILL_SEEDS_SLOW = tuple(range(4, 24))
KILL_FRAMES = 6


def _kill_and_resume(tmp_path, seeds) -> dict:
    """kill -9 ``simsensors render --frames 6`` at points drawn from ``numpy.random.default_rng(seed)``, resume
    it, and compare the result bit for bit with an uninterrupted run. Half the points fall anywhere between the
    run taking its lock and its end (most of which is the first frame, whose render compiles the kernels), half
    between its first frame and its last, as timed on the uninterrupted run. Returns what the kills left:
    {"nothing" | "no frame" | "some frames" | "all frames": count}."""
    argv = lambda out: ["render", "board_demo", "--sensor", "basler_tof", *SMALL, "--frames", str(KILL_FRAMES),  # noqa: E731
                        "--seed", "3", "--out", str(out), "--quiet"]
    first = lambda out: out / "frames" / "000000"  # noqa: E731
    ref = tmp_path / "ref"
    p = cli_process(argv(ref))
    wait_for(lambda: (ref / LOCK_INFO_FILE).exists() or p.poll() is not None, what="the lock")
    t_lock = time.monotonic()
    wait_for(lambda: first(ref).exists() or p.poll() is not None, what="the first frame")
    t_first = time.monotonic()
    wait_for(lambda: (ref / "frames" / f"{KILL_FRAMES - 1:06d}").exists() or p.poll() is not None, what="the end")
    spans = {False: time.monotonic() - t_lock, True: time.monotonic() - t_first}
    assert p.wait(timeout=120) == 0, p.stderr.read()
    left = {}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        after_first = bool(rng.integers(2))
        delay = float(rng.uniform(0.0, spans[after_first]))
        out = tmp_path / f"k{seed}" / "ds"
        p = cli_process(argv(out))
        try:
            wait_for(lambda: (first(out) if after_first else out / LOCK_INFO_FILE).exists() or p.poll() is not None,
                     what="the kill point's start")
            time.sleep(delay)
            p.kill()
        finally:
            p.wait(timeout=60)
        n = len(ss.open_dataset(out).frame_dirs()) if (out / "manifest.json").exists() else -1
        state = ("nothing" if n < 0 else "no frame" if n == 0 else "all frames" if n == KILL_FRAMES
                 else "some frames")
        left[state] = left.get(state, 0) + 1
        assert main(argv(out)) == 0, seed
        assert_same_dataset(ref, out)
        assert sorted(q.name for q in out.iterdir() if q.name.startswith(".")) == [LOCK_FILE], seed
        assert not [q for q in (out / "frames").iterdir() if q.name.startswith(".")], seed
    return left


def test_kill_9_at_random_points_then_resume_equals_an_uninterrupted_run(tmp_path):
    left = _kill_and_resume(tmp_path, KILL_SEEDS_FAST)
    assert sum(left.values()) == len(KILL_SEEDS_FAST)


@pytest.mark.slow
def test_kill_9_at_more_random_points(tmp_path):
    left = _kill_and_resume(tmp_path, KILL_SEEDS_SLOW)
    assert left.get("some frames", 0) >= 1 and left.get("no frame", 0) >= 1, left
