"""train/distributed.py: the local pool (worker processes give the in-process results, a
dead worker is reported with its item) and the Ray backend on a real two-node Ray cluster
on this machine: episodes as tasks on both nodes with the local results, PPO's env actors
with SubprocVecEnv's rollouts, a node removed mid-evaluation, and bad addresses.

One cluster (``ray.cluster_utils.Cluster``: a head and a worker node, one CPU and 80 MB of
object store each) serves the whole module; the driver (this process) connects once, and
the tools' ``session`` reuses that connection. Episodes are 0.5 s (3 decisions).
"""

import json
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest

# Ray's nodes and workers on the loopback address only (Ray's switch for one-machine clusters;
# read when ray is imported, and inherited by the node processes started below)
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

from tests.helpers import ROOT, TINY, interrupt_after_first_episode, load_dataset  # noqa: E402
from train import distributed  # noqa: E402
from train.cli import main  # noqa: E402
from train.evaluate import run_episodes, spec_episode  # noqa: E402
from train.seeds import training_seed  # noqa: E402

KW = {"episode_seconds": 0.5}
MB = 1024 ** 2


@pytest.fixture(scope="module")
def cluster():
    import logging

    import ray
    from ray._private import ray_constants
    from ray.cluster_utils import Cluster

    ray_constants.ENABLE_RAY_CLUSTER = False   # the same switch, should ray have been imported already
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "object_store_memory": 80 * MB,
                                                      "include_dashboard": False})
    c.add_node(num_cpus=1, object_store_memory=80 * MB)
    c.wait_for_nodes()
    ray.init(address=c.address, log_to_driver=False, logging_level=logging.ERROR)
    yield c
    ray.shutdown()
    c.shutdown()


def _alive_nodes() -> set:
    import ray
    return {n["NodeID"] for n in ray.nodes() if n["Alive"]}


def _same(a: dict, b: dict) -> None:
    """Two episode dicts of train.evaluate equal, wall times aside."""
    strip = lambda e: {k: v for k, v in e.items() if k != "wall_s"}  # noqa: E731
    assert strip(a) == strip(b)


def _without_wall_times(doc: dict) -> dict:
    for by_suite in doc["results"].values():
        for m in by_suite.values():
            m.pop("wall_s")
    for by_suite in doc["episodes"].values():
        for eps in by_suite.values():
            for e in eps:
                e.pop("wall_s")
    return doc


# ============================================================================ the local pool
def _square_and_pid(x: int) -> tuple[int, int]:
    os.kill(os.getpid(), signal.SIGINT)   # a worker ignores Ctrl-C: the parent handles it
    time.sleep(0.3)                       # long enough for both workers to take items
    return x * x, os.getpid()


def _zero_fast_one_dies(x: int) -> int:
    if x == 1:
        time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.0 if x == 0 else 3.0)
    return x


def test_local_pool_runs_every_item_once_in_its_workers():
    got = dict(distributed.map_episodes(_square_and_pid, range(6), num_workers=2, progress=False))
    assert sorted(got) == list(range(6)) and all(got[i][0] == i * i for i in got)
    pids = {pid for _, pid in got.values()}
    assert len(pids) == 2 and os.getpid() not in pids
    with pytest.raises(RuntimeError, match="episode 'x' failed: ValueError"):   # the item and the first line
        list(distributed.map_local(int, ["1", "x"], num_workers=2, progress=False))
    with pytest.raises(ValueError):   # one worker: this process, the exception as it is
        list(distributed.map_local(int, ["x"], num_workers=1, progress=False))


@pytest.mark.slow
def test_two_workers_evaluate_a_ppo_checkpoint(tmp_path):
    """Workers forked from a parent whose torch had run its threads spun forever building the
    policy (SB3's orthogonal init): an evaluation with --num-workers 2 never finished."""
    cmd = [sys.executable, "-m", "train.evaluate", "--checkpoint", str(ROOT / "baselines" / "residual_mpc_pushes_hard_s0"),
           "--suite", "flat", "--episodes", "2", "--num-workers", "2",
           "--out", str(tmp_path / "ev"), "--quiet"]
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}   # as users run it
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT,
                         env={**env, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert len(doc["episodes"]["residual"]["flat"]) == 2


def test_local_pool_dead_worker_is_reported_after_the_finished_results():
    got = []
    before = set(multiprocessing.active_children())   # other tests' pools may still be winding down
    t0 = time.monotonic()
    with pytest.raises(distributed.WorkerDied, match=r"a worker process ended abruptly: episode \d+ did not come back"):
        for index, result in distributed.map_local(_zero_fast_one_dies, range(4), num_workers=2, progress=False):
            got.append((index, result))
    assert got == [(0, 0)]
    assert time.monotonic() - t0 < 2.5   # the other worker's running episode was not waited for
    assert not [p for p in multiprocessing.active_children() if p not in before and p.exitcode is None]


def test_evaluate_in_two_processes_equals_in_this_one():
    spec = {"name": "random", "env_kwargs": KW, "seed": 3}
    seeds = [4, 5, 6]
    done = []
    two = run_episodes(spec, seeds, 2, progress=False, on_episode=lambda i, res: done.append(res["seed"]))
    one = run_episodes(spec, seeds, 1, progress=False)
    assert sorted(done) == seeds and [e["seed"] for e in two] == seeds
    for a, b in zip(two, one):
        _same(a, b)


# ============================================================================ episodes as tasks
def test_episodes_run_on_both_nodes_as_locally(cluster):
    spec = {"name": "heuristic", "env_kwargs": KW}
    seeds = [0, 1, 2, 3]
    nodes: dict = {}
    got = dict(distributed.map_episodes(partial(spec_episode, spec, None), seeds, backend="ray", progress=False,
                                        nodes=nodes))
    assert sorted(got) == [0, 1, 2, 3]
    assert set(nodes.values()) == _alive_nodes() and len(set(nodes.values())) == 2   # both nodes ran episodes
    local = run_episodes(spec, seeds, 1, progress=False)
    for i, seed in enumerate(seeds):
        assert got[i]["seed"] == seed
        _same(got[i], local[i])


def test_evaluate_cli_ray_equals_local(cluster, tmp_path):
    common = ["evaluate", "--policy", "random", "mpc", "--episodes", "2", "--seed", "5", "--env-kwargs", TINY,
              "--quiet"]
    assert main(common + ["--out", str(tmp_path / "local")]) == 0
    assert main(common + ["--out", str(tmp_path / "ray"), "--backend", "ray", "--ray-address", cluster.address]) == 0
    local, ray_ = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("local", "ray"))
    assert _without_wall_times(ray_) == _without_wall_times(local)


def test_collect_ray_equals_local_and_resumes(cluster, tmp_path):
    ds_id = "solostep/ray-v0"
    args = ["collect", "--dataset-id", ds_id, "--episodes", "2", "--env-kwargs", TINY, "--quiet"]
    assert main(args + ["--root", str(tmp_path / "local")]) == 0
    ray_args = args + ["--root", str(tmp_path / "ray"), "--backend", "ray", "--ray-address", cluster.address]
    assert main(ray_args) == 0
    assert main(ray_args[:4] + ["1"] + ray_args[5:] + ["--resume"]) == 0   # --episodes 1 more

    def by_seed(root):
        ds = load_dataset(root, ds_id)
        metas = ds.storage.get_episode_metadata(range(ds.total_episodes))
        return {int(m["seed"]): ep for m, ep in zip(metas, ds.iterate_episodes())}, ds

    local, _ = by_seed(tmp_path / "local")
    ray_, ds = by_seed(tmp_path / "ray")
    t0, t1, t2 = (training_seed(k) for k in range(3))
    assert sorted(ray_) == [t0, t1, t2]         # seeds t0, t1, then the resumed t2: each once
    assert [c["backend"] for c in ds.storage.metadata["solostep"]["collections"]] == ["ray", "ray"]
    for seed in (t0, t1):
        a, b = local[seed], ray_[seed]
        for key in ("observations", "actions", "rewards", "terminations", "truncations"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
        for key in a.infos:
            if key != "mpc_wall_time":          # a wall time
                np.testing.assert_array_equal(a.infos[key], b.infos[key], err_msg=key)


def test_dagger_labelling_ray_equals_local(cluster, tmp_path):
    # two rounds: the second mixes the expert and the learner (beta 0.5), drawn per episode
    args = ["train", "dagger", "--iterations", "2", "--episodes-per-iteration", "2", "--epochs", "2",
            "--env-kwargs", TINY, "--seed", "3", "--quiet"]
    assert main(args + ["--out", str(tmp_path / "local")]) == 0
    assert main(args + ["--out", str(tmp_path / "ray"), "--backend", "ray", "--ray-address", cluster.address]) == 0
    a, b = (np.load(tmp_path / d / "labels.npz") for d in ("local", "ray"))
    for key in ("obs", "actions", "masks"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    ha, hb = (json.loads((tmp_path / d / "history.json").read_text()) for d in ("local", "ray"))
    assert ha == hb


def test_a_task_that_keeps_dying_is_reported(cluster):
    """Its worker process dies at every try: retried, then WorkerDied (no hang)."""
    t0 = time.monotonic()
    with pytest.raises(distributed.WorkerDied, match="died at each of its 2 tries"):
        list(distributed.map_episodes(os._exit, [3], backend="ray", progress=False, max_retries=1))
    with pytest.raises(RuntimeError, match="episode 'x' failed: ValueError"):   # an exception: not retried
        list(distributed.map_episodes(int, ["x"], backend="ray", progress=False))
    assert time.monotonic() - t0 < 60


def test_backend_options_are_checked(capsys):
    from types import SimpleNamespace

    with pytest.raises(ValueError, match="--backend must be one of local, ray, got 'dask'"):
        distributed.backend_from_args(SimpleNamespace(backend="dask", ray_address=None))
    with pytest.raises(ValueError, match="--ray-address needs --backend ray"):
        distributed.backend_from_args(SimpleNamespace(backend="local", ray_address="1.2.3.4:6379"))
    assert distributed.backend_from_args(SimpleNamespace(backend="local", ray_address=None)) == ("local", None)
    old = os.environ.get("RAY_ADDRESS")
    os.environ["RAY_ADDRESS"] = "10.0.0.5:6379"
    try:
        assert distributed.backend_from_args(SimpleNamespace(backend="ray", ray_address=None)) == \
            ("ray", "10.0.0.5:6379")
        assert distributed.backend_from_args(SimpleNamespace(backend="ray", ray_address="h:1"))[1] == "h:1"
    finally:
        os.environ.pop("RAY_ADDRESS") if old is None else os.environ.__setitem__("RAY_ADDRESS", old)
    with pytest.raises(ValueError, match="--ray-address must be HOST:PORT"):
        distributed.probe("no-port")
    assert main(["train", "bc", "--backend", "ray"]) == 2
    assert "train bc runs no episodes" in capsys.readouterr().err


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_address_one_line_exit_2(tmp_path):
    """Nothing listening, and a listener that is not a Ray head: one line, exit 2, well within 30 s."""
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(1)
    try:
        with pytest.raises(ValueError, match="not a Ray cluster's head|cannot reach"):
            distributed.probe(f"127.0.0.1:{silent.getsockname()[1]}", timeout_s=2.0)
        cmd = [sys.executable, "-m", "train.evaluate", "--backend", "ray", "--ray-address",
               f"127.0.0.1:{_closed_port()}", "--episodes", "1", "--env-kwargs", TINY, "--out", str(tmp_path)]
        t0 = time.monotonic()
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
        took = time.monotonic() - t0
    finally:
        silent.close()
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]
    assert len(lines) == 1 and "cannot reach a Ray cluster" in lines[0], proc.stderr
    assert took < 30


@pytest.mark.slow
def test_collect_interrupted_on_ray_keeps_episodes_and_resumes(cluster, tmp_path):
    """A fresh driver (``python -m train.collect``) finds the cluster through ``RAY_ADDRESS``;
    SIGTERM after the first written episode: exit 130, the written episodes kept, the pending
    tasks cancelled, and ``--resume`` goes on with new seeds."""
    ds_id = "solostep/ray-int-v0"

    def interrupted_run(root):
        cmd = [sys.executable, "-m", "train.collect", "--dataset-id", ds_id, "--episodes", "20", "--env-kwargs", TINY,
               "--root", str(root), "--backend", "ray"]
        return interrupt_after_first_episode(cmd, {"RAY_ADDRESS": cluster.address}, signal.SIGTERM, wait_s=180)

    returncode, out, err = interrupted_run(tmp_path)
    for attempt in range(2):
        if returncode == 130 or "discovered a bug in Ray" not in err:
            break
        # Ray 2.60's core worker can abort on its own check while the driver cancels its
        # pending tasks ("Tried to complete task that was not pending"; twice in a row on a
        # loaded 2-core host); that is Ray's, not this package's: the run is repeated, in full
        tmp_path = tmp_path / f"again{attempt}"
        returncode, out, err = interrupted_run(tmp_path)
    assert returncode == 130, err
    assert "interrupted by SIGTERM" in out and "Traceback" not in err
    ds = load_dataset(tmp_path, ds_id)
    kept = sorted(int(m["seed"]) for m in ds.storage.get_episode_metadata(range(ds.total_episodes)))
    assert 1 <= len(kept) < 20 and len(set(kept)) == len(kept)
    assert main(["collect", "--dataset-id", ds_id, "--episodes", "1", "--env-kwargs", TINY, "--root", str(tmp_path),
                 "--backend", "ray", "--ray-address", cluster.address, "--resume", "--quiet"]) == 0
    ds = load_dataset(tmp_path, ds_id)
    seeds = [int(m["seed"]) for m in ds.storage.get_episode_metadata(range(ds.total_episodes))]
    assert len(seeds) == len(kept) + 1 and len(set(seeds)) == len(seeds)


# ============================================================================ env actors
def _rollout(venv, steps: int, seed: int = 0):
    """Observations, rewards, dones, terminal observations and reset infos of ``steps``
    seeded random actions."""
    rng = np.random.default_rng(seed)
    venv.seed(7)
    out = {"obs": [venv.reset()], "reward": [], "done": [], "terminal": [], "reset_scenarios": []}
    for _ in range(steps):
        actions = rng.uniform(-1, 1, size=(venv.num_envs, 8)).astype(np.float32)
        obs, reward, done, infos = venv.step(actions)
        out["obs"].append(obs)
        out["reward"].append(reward)
        out["done"].append(done)
        for i in np.flatnonzero(done):
            out["terminal"].append(infos[i]["terminal_observation"])
            assert infos[i]["TimeLimit.truncated"] in (True, False)
            out["reset_scenarios"].append(json.dumps(venv.reset_infos[i]["scenario"], sort_keys=True))
    return out


def test_ray_vecenv_matches_subprocvecenv(cluster):
    from gymnasium.wrappers import RecordEpisodeStatistics
    from stable_baselines3.common.monitor import Monitor

    from train.ppo import make_vec_env

    steps = 50   # per env: 100 env steps, 16 episodes each with their auto-resets

    def queries(venv):
        venv.set_attr("probe_value", 3, indices=[1])
        return {"max_decisions": venv.get_attr("max_decisions"),
                "probe": venv.get_attr("probe_value", indices=1), "has": venv.has_attr("max_decisions"),
                "monitor": venv.env_is_wrapped(Monitor), "stats": venv.env_is_wrapped(RecordEpisodeStatistics, 1),
                "episode_rewards": venv.env_method("get_episode_rewards")}

    subproc = make_vec_env(2, KW, False, "mpc", 0.3, seed=0)
    try:
        want = _rollout(subproc, steps)
        want_queries = queries(subproc)
    finally:
        subproc.close()
    venv = make_vec_env(2, KW, False, "mpc", 0.3, seed=0, backend="ray")
    try:
        assert type(venv).__name__ == "RayVecEnv"
        assert set(venv.node_ids) == _alive_nodes() and len(set(venv.node_ids)) == 2   # one actor per node
        got = _rollout(venv, steps)
        got_queries = queries(venv)
        import ray
        ray.kill(venv.actors[0])          # an env actor lost: reported, not waited for
        with pytest.raises(distributed.WorkerDied, match="env actor"):
            venv.step(np.zeros((2, 8), np.float32))
    finally:
        venv.close()
    assert venv.closed
    for key in ("obs", "reward", "done", "terminal"):
        np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(want[key]), err_msg=key)
    assert got["reset_scenarios"] == want["reset_scenarios"] and len(got["terminal"]) >= 20
    assert got_queries == want_queries
    assert got_queries["monitor"] == [True, True] and got_queries["probe"] == [3]


@pytest.mark.slow
def test_ppo_learn_ray_equals_subproc(cluster, tmp_path):
    """``train ppo --backend ray`` learns the same weights as the SubprocVecEnv run."""
    import zipfile

    import torch

    args = ["train", "ppo", "--timesteps", "32", "--num-envs", "2", "--n-steps", "16", "--batch-size", "32",
            "--n-epochs", "1", "--eval-every", "1000000", "--eval-episodes", "1", "--checkpoint-every", "1000000",
            "--env-kwargs", TINY, "--quiet"]
    assert main(args + ["--out", str(tmp_path / "local")]) == 0
    assert main(args + ["--out", str(tmp_path / "ray"), "--backend", "ray", "--ray-address", cluster.address]) == 0

    def weights(d):
        with zipfile.ZipFile(tmp_path / d / "model.zip") as z, z.open("policy.pth") as fh:
            return torch.load(fh, weights_only=True)

    a, b = weights("local"), weights("ray")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    sa, sb = (np.load(tmp_path / d / "model_vecnormalize.npz") for d in ("local", "ray"))
    for k in sa.files:
        np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)


# ============================================================================ a node lost
def marked_episode(marks: str, spec: dict, seed: int) -> dict:
    """:func:`spec_episode`, leaving a file ``<seed>_<node id>_<pid>`` as the task starts."""
    import ray

    Path(marks, f"{seed}_{ray.get_runtime_context().get_node_id()}_{os.getpid()}").touch()
    return spec_episode(spec, None, seed)


@pytest.mark.slow
def test_node_removed_mid_evaluation_loses_no_episode(cluster, tmp_path):
    spec = {"name": "heuristic", "env_kwargs": KW}
    seeds = list(range(6))
    extra = cluster.add_node(num_cpus=1, object_store_memory=80 * MB)
    cluster.wait_for_nodes()
    doomed = extra.node_id
    marks = tmp_path / "marks"
    marks.mkdir()
    nodes: dict = {}
    results: list = []
    failure: list = []

    def evaluate():
        try:
            results.extend(distributed.map_episodes(partial(marked_episode, str(marks), spec), seeds, backend="ray",
                                                    progress=False, nodes=nodes))
        except BaseException as exc:  # noqa: BLE001 - re-raised by the test
            failure.append(exc)

    runner = threading.Thread(target=evaluate)
    runner.start()
    deadline = time.monotonic() + 120
    while not any(doomed in p.name for p in marks.iterdir()):   # a task has started on the extra node
        assert time.monotonic() < deadline and runner.is_alive(), "no task reached the extra node"
        time.sleep(0.05)
    cluster.remove_node(extra)
    runner.join(300)
    assert not runner.is_alive() and not failure, failure
    started_there = {int(p.name.split("_")[0]) for p in marks.iterdir() if doomed in p.name}
    # every seed exactly once; those that started on the removed node finished elsewhere
    assert sorted(i for i, _ in results) == list(range(len(seeds)))
    assert started_there and all(nodes[seeds.index(s)] != doomed for s in started_there)
    got = dict(results)
    local = run_episodes(spec, seeds, 1, progress=False)
    for i in range(len(seeds)):
        _same(got[i], local[i])
