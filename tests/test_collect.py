"""collect: provenance metadata, interruption inside an episode write, and --resume repair."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from tests.helpers import ROOT, TINY, load_dataset, start_until_first_episode
from train.cli import main
from train.collect import collection_seeds
from train.seeds import TRAINING_SEED_BASE, training_seed

ID = "solostep/tiny-v0"
#: the reset seeds of episodes 0, 1, 2 of a collection from --seed 0
T0, T1, T2 = (training_seed(k) for k in range(3))

#: Runs ``python -m train.collect ARGS`` but sends itself SIG right inside the write of episode
#: AT: after its observations and actions are on disk, before its rewards, terminations,
#: truncations and infos (``python KILL_IN_WRITE SIG AT ARGS...``).
KILL_IN_WRITE = """
import os, re, signal, sys, time
from minari.dataset._storages import hdf5_storage as h
orig = h._add_episode_to_group
SIG, AT = getattr(signal, sys.argv[1]), int(sys.argv[2])
def cut(buf, group, spaces=None):
    m = re.fullmatch(r"/episode_(\\d+)", group.name)
    if not (m and int(m.group(1)) == AT):
        return orig(buf, group, spaces)
    items = list(buf.items())
    orig(dict(items[:2]), group, spaces)
    group.file.flush()                # the half-written group reaches the disk
    os.kill(os.getpid(), SIG)
    time.sleep(0.5)
    orig(dict(items[2:]), group, spaces)
h._add_episode_to_group = cut
from train.collect import main
sys.exit(main(sys.argv[3:]))
"""


def _collect_cut(tmp_path, sig, at, *args):
    cmd = [sys.executable, "-c", KILL_IN_WRITE, sig, str(at), "--dataset-id", ID, "--env-kwargs", TINY,
           "--root", str(tmp_path), "--quiet", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def _h5(root):
    return os.path.join(root, ID, "data", "main_data.hdf5")


def _check_whole(root, n):
    """``n`` episodes, each readable with consistent lengths, unique seeds, counts right."""
    ds = load_dataset(root, ID)
    assert ds.total_episodes == n
    seeds = [m["seed"] for m in ds.storage.get_episode_metadata(range(n))]
    assert len(set(seeds)) == n, seeds
    steps = 0
    for ep in ds:
        k = len(ep.actions)
        assert len(ep.rewards) == len(ep.terminations) == len(ep.truncations) == k > 0
        assert ep.observations.shape[0] == ep.infos["t"].shape[0] == k + 1
        steps += k
    assert ds.total_steps == steps
    return sorted(seeds)


@pytest.mark.slow
def test_metadata_filled(dataset):  # noqa: F811
    from importlib.metadata import version

    from packaging.requirements import Requirement

    ds = load_dataset(dataset, ID)
    meta = ds.storage.metadata
    assert meta["algorithm_name"].startswith("MPCExpert")
    assert "suite 'flat'" in meta["description"] and '{"episode_seconds": 0.5}' in meta["description"]
    assert meta["author"] and all(isinstance(a, str) and a for a in meta["author"])
    assert meta["code_permalink"].startswith(("solostep==" + version("solostep"), "https://"))
    reqs = {Requirement(r).name: str(Requirement(r).specifier) for r in meta["requirements"]}
    for name in ("solostep", "pybullet", "numpy", "gymnasium", "minari", "osqp", "pin"):
        assert reqs[name] == "==" + version(name), name
    own = meta["solostep"]
    assert own["suite"] == "flat" and own["env_kwargs"] == {"episode_seconds": 0.5}
    assert own["expert"]["class"] == "agents.policies.MPCExpert" and own["expert"]["mpc_params"]["w_state"]
    assert len(own["collections"]) == 2        # the fixture collects, then resumes
    # each episode: its seed and its scenario, as a fresh env draws it for that seed
    from train.suites import make_env

    env = make_env({"episode_seconds": 0.5})
    try:
        for m in ds.storage.get_episode_metadata(range(ds.total_episodes)):
            want = env.reset(seed=m["seed"])[1]["scenario"]
            got = m["scenario"]
            assert set(got) == set(want)
            for key in want:
                np.testing.assert_allclose(np.asarray(got[key]).reshape(-1), np.asarray(want[key], float).reshape(-1))
    finally:
        env.close()


@pytest.mark.slow
def test_sigkill_inside_write_then_resume(tmp_path, caplog):
    proc = _collect_cut(tmp_path, "SIGKILL", 1, "--episodes", "3")
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    with h5py.File(_h5(tmp_path)) as fh:            # the state the kill left: a half episode_1
        assert sorted(fh["episode_1"].keys()) == ["actions", "observations"]
    rc = main(["collect", "--dataset-id", ID, "--episodes", "2", "--env-kwargs", TINY, "--root", str(tmp_path),
               "--resume", "--quiet"])
    assert rc == 0
    assert "dropped 1 incomplete episode group(s) (episode_1)" in caplog.text   # a warning: --quiet shows it
    assert _check_whole(tmp_path, 3) == [T0, T1, T2]    # seed T1 collected again, once


@pytest.mark.slow
def test_sigterm_inside_write_finishes_the_episode(tmp_path):
    proc = _collect_cut(tmp_path, "SIGTERM", 1, "--episodes", "3")
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "interrupted by SIGTERM: kept 2 new episode(s); dataset solostep/tiny-v0 has 2" in proc.stdout
    assert _check_whole(tmp_path, 2) == [T0, T1]


def _start_workers(tmp_path):
    """``collect`` of 30 tiny episodes on 2 workers, once its first episode is written (its
    note on stderr, beside the progress bar)."""
    cmd = [sys.executable, "-m", "train.collect", "--dataset-id", ID, "--episodes", "30", "--env-kwargs", TINY,
           "--root", str(tmp_path), "--num-workers", "2"]
    return start_until_first_episode(cmd, {"PYTHONPATH": str(ROOT)}, 120, start_new_session=True)


@pytest.mark.slow
def test_sigterm_with_workers(tmp_path):
    proc = _start_workers(tmp_path)
    os.killpg(proc.pid, signal.SIGTERM)              # parent and workers, as a service manager does
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert "interrupted by SIGTERM" in out
    n = load_dataset(tmp_path, ID).total_episodes
    assert 1 <= n < 30
    _check_whole(tmp_path, n)


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="reads /proc/<pid>/task/<pid>/children")
def test_worker_killed(tmp_path):
    proc = _start_workers(tmp_path)
    with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as fh:
        workers = [int(p) for p in fh.read().split()]
    assert len(workers) == 2
    os.kill(workers[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    assert "error: a worker process ended abruptly: episode " in err and "did not come back: kept" in err
    n = load_dataset(tmp_path, ID).total_episodes
    assert 1 <= n < 30
    _check_whole(tmp_path, n)


def _copy(dataset, tmp_path):  # noqa: F811
    shutil.copytree(dataset, tmp_path, dirs_exist_ok=True)
    return os.path.join(tmp_path, ID, "data", "metadata.json")


@pytest.mark.slow
def test_resume_repairs_dataset_broken_before_the_fix(dataset, tmp_path, caplog):  # noqa: F811
    """The state the old collect left after a kill and a --resume: a half episode_1 (seed 1)
    followed by a whole episode_2 of the same seed, and counts of 3."""
    meta_path = _copy(dataset, tmp_path)
    with h5py.File(_h5(tmp_path), "a") as fh:
        fh.move("episode_1", "episode_2")
        fh["episode_2"].attrs["id"] = 2
        half = fh.create_group("episode_1")
        half.attrs.update(id=1, seed=T1, total_steps=3)
        half.create_dataset("observations", data=np.zeros((4, 67), np.float32))
    meta = json.load(open(meta_path))
    meta["total_episodes"] = 3
    json.dump(meta, open(meta_path, "w"))
    with pytest.raises(KeyError):                   # what Minari made of it
        list(load_dataset(tmp_path, ID))
    rc = main(["collect", "--dataset-id", ID, "--episodes", "1", "--env-kwargs", TINY, "--root", str(tmp_path),
               "--resume", "--quiet"])
    assert rc == 0 and "dropped 1 incomplete episode group(s) (episode_1)" in caplog.text
    assert _check_whole(tmp_path, 3) == [T0, T1, T2]


@pytest.mark.slow
def test_resume_fixes_lagging_counts_and_fills_old_metadata(dataset, tmp_path, caplog):  # noqa: F811
    """Killed between the HDF5 write and metadata.json (counts lag), and collected before
    the provenance was recorded (no author, requirements, scenario)."""
    meta_path = _copy(dataset, tmp_path)
    meta = json.load(open(meta_path))
    for key in ("author", "author_email", "code_permalink", "requirements", "solostep"):
        meta.pop(key, None)
    meta["total_episodes"], meta["total_steps"] = 1, 1
    json.dump(meta, open(meta_path, "w"))
    with h5py.File(_h5(tmp_path), "a") as fh:
        for key in [k for k in fh["episode_0"].attrs if k.startswith("scenario/")]:
            del fh["episode_0"].attrs[key]
    rc = main(["collect", "--dataset-id", ID, "--episodes", "1", "--env-kwargs", TINY, "--root", str(tmp_path),
               "--resume", "--quiet"])
    assert rc == 0 and "counts set to 2 episodes" in caplog.text
    assert _check_whole(tmp_path, 3) == [T0, T1, T2]
    ds = load_dataset(tmp_path, ID)
    meta = ds.storage.metadata
    assert meta["author"] and meta["code_permalink"] and meta["requirements"]
    assert len(meta["solostep"]["collections"]) == 1
    assert meta["solostep"]["collections"][0]["host"]["cpu"]
    assert all("friction" in m["scenario"] for m in ds.storage.get_episode_metadata(range(3)))


@pytest.mark.slow
@pytest.mark.parametrize("damage, needle", [
    (lambda data: open(os.path.join(data, "metadata.json"), "w").write('{"total_epi'), "metadata.json unreadable"),
    (lambda data: open(os.path.join(data, "main_data.hdf5"), "wb").write(b"\0" * 64), "main_data.hdf5 unreadable"),
    (lambda data: os.remove(os.path.join(data, "metadata.json")), "has no metadata.json"),
])
def test_resume_refuses_unreadable_dataset(damage, needle, dataset, tmp_path, capsys):  # noqa: F811
    _copy(dataset, tmp_path)
    damage(os.path.join(tmp_path, ID, "data"))
    rc = main(["collect", "--dataset-id", ID, "--episodes", "1", "--env-kwargs", TINY, "--root", str(tmp_path),
               "--resume", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "error: --resume" in err[0] and needle in err[0] and "delete" in err[0], err


def test_suite_sets_env_kwargs_and_episodes_reset_from_the_training_stream(tmp_path):
    assert main(["collect", "--dataset-id", ID, "--episodes", "1", "--seed", "7", "--suite", "heavy",
                 "--env-kwargs", TINY, "--root", str(tmp_path), "--quiet"]) == 0
    ds = load_dataset(tmp_path, ID)
    assert ds.storage.metadata["solostep"]["suite"] == "heavy"
    collection = ds.storage.metadata["solostep"]["collections"][0]
    assert collection["first_seed"] == 7 and collection["first_reset_seed"] == TRAINING_SEED_BASE + 7
    m = next(iter(ds.storage.get_episode_metadata([0])))
    assert m["seed"] == TRAINING_SEED_BASE + 7      # the reset seed, above every evaluation seed
    assert 0.3 <= m["scenario"]["added_mass"] <= 0.8
    assert main(["collect", "--dataset-id", "solostep/x-v0", "--suite", "moon", "--root", str(tmp_path)]) == 2


def test_collection_seeds_skip_those_in_the_dataset():
    """--resume: the lowest training seeds from --seed on that the dataset lacks."""
    assert collection_seeds(3, 2, set()) == [training_seed(3), training_seed(4)]
    used = {training_seed(0), training_seed(2), 5}   # 5: a plain seed of an older dataset, not in the stream
    assert collection_seeds(0, 3, used) == [training_seed(1), training_seed(3), training_seed(4)]
    assert all(s >= TRAINING_SEED_BASE for s in collection_seeds(0, 4, used))
