"""Generation jobs (simsensors.generate, `simsensors generate`): the schema, per-scene seeds, the same bits for
any executor and worker count, resume, failed units. The Ray tests (a simulated two-node cluster) are slow."""
from __future__ import annotations

import json
import os
import shutil
import tomllib
from pathlib import Path

import pytest

import simsensors as ss
from simsensors.cli import main
from simsensors.generate import JobError, job_from_dict, load_job, resolve_scene
from simsensors.generate.run import CRASH_ONCE_ENV
from simsensors.resources import data_dir

SMOKE = data_dir("scenes") / "jobs" / "smoke.toml"


def _smoke() -> dict:
    return tomllib.loads(SMOKE.read_text())


def _bits(out: Path) -> dict:
    """{dataset/frame/file: sha256} of every frame file, as each frame.json records it, plus the manifests."""
    got = {}
    for fj in sorted(out.glob("datasets/*/*/frames/*/frame.json")):
        meta = json.loads(fj.read_text())
        for name, rec in meta["files"].items():
            got[f"{fj.parent.relative_to(out)}/{name}"] = rec["sha256"]
    for m in sorted(out.glob("datasets/*/*/manifest.json")):
        got[str(m.relative_to(out))] = json.loads(m.read_text())
    return got


def _index(out: Path) -> dict:
    """index.json less what differs between runs (the runs' record, timings)."""
    idx = json.loads((out / "index.json").read_text())
    idx.pop("runs")
    for u in idx["units"]:
        u.pop("elapsed_s")
    return idx


# --------------------------------------------------------------------------- the schema


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d["job"].pop("seed"), "[job] key 'seed': missing required key"),
    (lambda d: d["job"].update(sede=1), "[job] key 'sede': unknown key (did you mean 'seed'?)"),
    (lambda d: d["job"].update(frames=0), "[job] key 'frames': expected a whole number in [1,"),
    (lambda d: d["camera"].update(mode="orbit"), "[camera] key 'mode': unknown value 'orbit'"),
    (lambda d: d["camera"].update(distance_m=[2.0, 1.0]), "[camera] key 'distance_m'"),
    (lambda d: d["sensors"][0].update(name="idael"), "key 'name': unknown value 'idael' (did you mean 'ideal'?)"),
    (lambda d: d["sensors"][0]["params"].update(widht=3), "[[sensors]] 1 key 'params'"),
    (lambda d: d["scenes"][0]["random"]["objects"][0].update(kind="bord"), "(did you mean 'board'?)"),
    (lambda d: d["scenes"][0]["random"]["objects"][0].update(materials=["woood"]), "unknown material 'woood'"),
    (lambda d: d["scenes"][0]["random"]["objects"][0].update(cont=2), "key 'cont': unknown key (did you mean"),
    (lambda d: d["scenes"][0]["random"]["objects"][0].update(size_m={"min": [1, 1, 1], "max": [0, 0, 0]}),
     "key 'size_m': min must not exceed max"),
    (lambda d: d["scenes"][0]["random"]["lights"][0].update(intensity_w_sr=1.0),
     "lights 1 key 'intensity_w_sr': unknown key"),
    (lambda d: d["scenes"].append({"builtin": "board_dem"}), "(did you mean 'board_demo'?)"),
    (lambda d: d["scenes"].append({"builtin": "board_demo", "file": "x.toml"}), "takes exactly one of"),
    (lambda d: d["scenes"].append({"file": "nowhere.toml"}), "key 'file': no such scene file"),
])
def test_schema_errors_are_one_line_naming_the_key(edit, needle):
    d = _smoke()
    edit(d)
    with pytest.raises(JobError) as e:
        job_from_dict(d, source="smoke.toml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("smoke.toml: ") and needle in msg, msg


def test_a_template_that_cannot_be_placed_is_refused_with_a_clear_error():
    d = _smoke()
    d["scenes"][0]["random"]["objects"][2].update(count=40, region_min_m=[0, 0, 0.9], region_max_m=[0.01, 0.01, 0.9])
    d["scenes"][0]["random"]["max_tries"] = 5
    job = job_from_dict(d, source="smoke.toml")
    with pytest.raises(JobError, match=r"cannot place sphere \d+ of 40 without overlapping .* in 5 tries"):
        for k in range(job.n_scenes):
            resolve_scene(job, k)


def test_scene_k_is_the_same_whatever_the_other_scenes():
    four, six = _smoke(), _smoke()
    six["scenes"][0]["random"]["count"] = 6
    six["scenes"].append({"builtin": "board_demo"})
    j4, j6 = job_from_dict(four), job_from_dict(six)
    assert j6.n_scenes == 7
    for k in range(4):
        assert resolve_scene(j4, k) == resolve_scene(j6, k)
    assert resolve_scene(j6, 4) != resolve_scene(j6, 5)
    data, poses = resolve_scene(j6, 6)           # a built-in scene with sampled poses as its trajectory
    assert data["name"] == "board_demo" and poses == [0, 1]
    assert len(data["trajectory"]["poses_T_world_cam"]) == 2


def test_shipped_jobs_load_and_resolve():
    assert load_job("smoke").n_scenes >= 4
    demo = load_job("randomised_demo")
    assert demo.n_scenes == 20 and [s.sensor for s in demo.sensors] == ["ideal", "d415", "basler_tof"]
    kinds = {o["kind"] for k in range(demo.n_scenes) for o in resolve_scene(demo, k)[0]["objects"]}
    assert {"sphere_holder", "board", "cutout_cuboid"} <= kinds


# --------------------------------------------------------------------------- runs


@pytest.fixture(scope="module")
def smoke_x1(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "x1"
    res = ss.generate("smoke", out, executor="local", workers=1, progress=False)
    assert res["failed"] == 0 and res["done"] == res["units"] >= 4
    return out


def test_local_x1_and_x2_give_the_same_bits_and_index(smoke_x1, tmp_path, capsys):
    out = tmp_path / "x2"
    assert main(["generate", "smoke", "--out", str(out), "--workers", "2"]) == 0
    err = capsys.readouterr().err
    assert "generate: [4/4]" in err and "frames/s" in err
    assert _bits(out) == _bits(smoke_x1)
    assert _index(out) == _index(smoke_x1)
    idx = json.loads((out / "index.json").read_text())
    assert idx["format"] == "simsensors-generate/1"
    for u in idx["units"]:
        assert u["status"] == "done"
        ds = ss.open_dataset(out / u["dataset"])
        assert len(ds) == 2
        scene = ss.scene_from_dict(json.loads((out / u["scene_file"]).read_text()))
        assert scene.name == idx["scenes"][u["scene"]]["name"]


def test_resume_completes_an_interrupted_run_to_the_same_bits(smoke_x1, tmp_path):
    out = tmp_path / "resumed"
    shutil.copytree(smoke_x1, out)
    idx = json.loads((out / "index.json").read_text())
    # as a run killed mid-job leaves it: one unit without its dataset, one missing its last frame
    shutil.rmtree(out / idx["units"][1]["dataset"])
    shutil.rmtree(out / idx["units"][2]["dataset"] / "frames" / "000001")
    res = ss.generate("smoke", out, workers=2, progress=False)
    assert res["failed"] == 0 and res["skipped"] == res["units"] - 2
    assert _bits(out) == _bits(smoke_x1)
    assert _index(out) == _index(smoke_x1)


def test_resume_after_kill_9_of_the_driver_equals_an_uninterrupted_run(smoke_x1, tmp_path):
    """The driver (`simsensors generate`, a local pool of 2) killed with SIGKILL once a unit is done: its workers
    die with it, the lock goes with the process, and a re-run finishes the job to the same bits."""
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "simsensors.cli", "generate", "smoke", "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            idx = (out / "index.json")
            try:
                units = json.loads(idx.read_text())["units"]
            except (OSError, ValueError, KeyError):
                units = []
            if any(u.get("status") == "done" for u in units):
                break
            time.sleep(0.05)
        killed = proc.poll() is None
        if killed:
            proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed, "the job finished before it could be killed"
    done = sum(u.get("status") == "done" for u in json.loads((out / "index.json").read_text())["units"])
    assert done < len(json.loads((smoke_x1 / "index.json").read_text())["units"])
    time.sleep(0.5)                                    # the pool's workers notice their driver is gone
    res = ss.generate("smoke", out, workers=2, progress=False)
    assert res["failed"] == 0 and res["done"] == res["units"] and res["skipped"] >= 1
    assert _bits(out) == _bits(smoke_x1)
    assert _index(out) == _index(smoke_x1)


def test_a_failed_unit_is_recorded_the_rest_goes_on_and_the_exit_code_counts_it(smoke_x1, tmp_path, capsys):
    out = tmp_path / "failing"
    shutil.copytree(smoke_x1, out)
    idx = json.loads((out / "index.json").read_text())
    bad = out / idx["units"][1]["dataset"]
    shutil.rmtree(bad)
    shutil.rmtree(out / idx["units"][3]["dataset"])
    bad.mkdir()
    (bad / "notes.txt").write_text("a user's file")         # the unit's dataset folder holds something else
    assert main(["generate", "smoke", "--out", str(out), "--workers", "1", "--quiet"]) == 1
    after = json.loads((out / "index.json").read_text())
    u1, u3 = after["units"][1], after["units"][3]
    assert u1["status"] == "failed" and "DatasetError" in u1["error"] and "\n" not in u1["error"]
    assert u3["status"] == "done" and ss.open_dataset(out / u3["dataset"])[1] is not None
    assert (bad / "notes.txt").read_text() == "a user's file"
    assert after["runs"][-1]["failed"] == 1


def os_listdir_names(p: Path) -> list:
    return [q.name for q in p.iterdir()]


def test_an_output_folder_of_something_else_is_refused_untouched(tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "data.csv").write_text("x")
    assert main(["generate", "smoke", "--out", str(other)]) == 2
    assert "holds no simsensors generate output" in capsys.readouterr().err
    assert os_listdir_names(other) == ["data.csv"]
    d = _smoke()
    d["job"]["seed"] = 1
    job = job_from_dict(d)
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "index.json").write_text(json.dumps({"format": "simsensors-generate/1",
                                                           "job": {"name": "smoke", "fingerprint": "0"}}))
    with pytest.raises(ss.generate.GenerateError, match="holds the output of another job"):
        ss.generate(job, tmp_path / "x", progress=False)


def test_a_worker_that_dies_is_retried_by_the_local_pool(smoke_x1, tmp_path, monkeypatch):
    out = tmp_path / "crash"
    shutil.copytree(smoke_x1, out)
    idx = json.loads((out / "index.json").read_text())
    shutil.rmtree(out / idx["units"][2]["dataset"])
    marker = tmp_path / "crashed"
    monkeypatch.setenv(CRASH_ONCE_ENV, f"{idx['units'][2]['key']}:{marker}")
    res = ss.generate("smoke", out, workers=1, progress=False)
    assert marker.exists() and res["failed"] == 0
    assert _bits(out) == _bits(smoke_x1)


def test_the_ray_executor_without_ray_names_the_extra(monkeypatch, tmp_path, capsys):
    from simsensors._optional import LazyModule
    from simsensors.generate import executors

    monkeypatch.setitem(__import__("sys").modules, "ray", None)
    monkeypatch.setattr(executors, "_ray_module", LazyModule("ray", "pip install 'simsensors[ray]'"))
    assert main(["generate", "smoke", "--out", str(tmp_path / "r"), "--executor", "ray"]) == 2
    assert "pip install 'simsensors[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


# --------------------------------------------------------------------------- Ray (slow)


@pytest.fixture(scope="module")
def ray_cluster():
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")   # before Ray's import: loopback only
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1)
        ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
        yield cluster
    finally:
        ray.shutdown()
        cluster.shutdown()


@pytest.mark.slow
def test_a_two_node_ray_cluster_gives_the_same_bits_as_local(smoke_x1, ray_cluster, tmp_path):
    out = tmp_path / "ray"
    res = ss.generate("smoke", out, executor="ray", workers=2, progress=False)
    assert res["failed"] == 0
    assert _bits(out) == _bits(smoke_x1)
    assert _index(out) == _index(smoke_x1)
    assert json.loads((out / "index.json").read_text())["runs"][-1]["executor"] == "ray"


@pytest.mark.slow
def test_a_ray_worker_killed_mid_job_is_retried(smoke_x1, ray_cluster, tmp_path, monkeypatch):
    out = tmp_path / "ray_crash"
    marker = tmp_path / "crashed"
    monkeypatch.setenv(CRASH_ONCE_ENV, f"scene_0001/ideal:{marker}")
    res = ss.generate("smoke", out, executor="ray", workers=2, progress=False)
    assert marker.exists() and res["failed"] == 0
    assert _bits(out) == _bits(smoke_x1)
