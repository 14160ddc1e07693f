"""How the ``solostep`` tools run many episodes: this machine's worker processes
(``--backend local``, the default) or Ray tasks and actors (``--backend ray``) on a cluster
or on a Ray instance started in-process. ``evaluate``, ``collect`` and the DAgger labelling
of ``train dagger`` run their episodes through :func:`map_episodes`; ``train
ppo|residual-ppo`` runs its envs as Ray actors (:class:`RayVecEnv`).

``import ray`` happens only when a command asks for Ray, so the default backend needs no
cluster.

- :func:`add_backend_args` / :func:`backend_from_args`: ``--backend {local,ray}``,
  ``--ray-address`` (else the ``RAY_ADDRESS`` variable, else a local instance) and
  ``--num-workers``;
- :func:`session`: connect (:func:`connect`: an unreachable address is one ``ValueError``
  line within :data:`CONNECT_TIMEOUT_S`), and disconnect at the end;
- :func:`map_episodes`: ``episode(item)`` for every item, yielded as they finish, with a
  progress bar, on either backend: :func:`map_local` (a ``ProcessPoolExecutor``, or this
  process for one worker) or Ray tasks (a task whose worker or node dies is run again,
  ``max_retries``). A worker lost for good, or a cluster left without CPUs, raises
  :class:`WorkerDied`;
- :func:`worker_state`: what an episode function keeps in its process between episodes (its
  env and policy), one holder per process whichever backend started it;
- :class:`RayVecEnv`: SB3's ``SubprocVecEnv`` with one Ray actor per env instead of one
  process: the same commands, the same auto-reset, so the same rollouts for the same seeds.

Determinism: an episode is a function of its seed alone (every episode function resets its
env with the episode's seed and re-seeds whatever else draws, and runs torch on one thread),
so which worker, process or node ran it, and in which order, does not change its result.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import multiprocessing
import os
import queue
import signal
import socket
import sys
import threading
import time
import warnings
from collections.abc import Callable, Hashable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np
from gymnasium import spaces

from .checks import check_choice, check_number
from .interrupts import STOP_SIGNALS

__all__ = ["BACKENDS", "RayVecEnv", "WorkerDied", "add_backend_args", "backend_from_args", "connect",
           "map_episodes", "map_local", "probe", "release_worker_state", "session", "worker_state"]

BACKENDS = ("local", "ray")
#: seconds an unreachable ``--ray-address`` may take before its one-line error
CONNECT_TIMEOUT_S = 25.0
#: object store of an in-process local instance (bytes): episodes and observations are small,
#: and Ray's default (30 % of the memory) warns where ``/dev/shm`` is smaller than that
LOCAL_OBJECT_STORE_BYTES = 256 * 1024 ** 2
#: times a task is run again after its worker process or node died (not after an exception)
MAX_RETRIES = 3
#: seconds without any CPU in the cluster (every node gone) before the pending episodes are given up
NO_CPU_TIMEOUT_S = 60.0
#: seconds an env actor may take for one command (a step, a reset) before it counts as lost
ACTOR_TIMEOUT_S = 600.0


class WorkerDied(RuntimeError):
    """A worker (a process of the tools' own pool, a Ray worker, node or env actor) ended
    without its result, and it was not, or could no longer be, run again."""


# ============================================================================ options
def add_backend_args(parser: argparse.ArgumentParser, num_workers: bool = False) -> None:
    """``--backend`` and ``--ray-address`` (checked by :func:`backend_from_args`).

    :param num_workers: also ``--num-workers`` (default ``None``), whose meaning depends on
        the backend: worker processes (local, ``None``: 1) or episodes at once (Ray, ``None``:
        as many as the cluster's CPUs run); for the tools that run episodes.
    """
    if num_workers:
        parser.add_argument("--num-workers", type=int, default=None,
                            help="worker processes (default 1); --backend ray: episodes at once (default: as many "
                                 "as the cluster's CPUs run)")
    parser.add_argument("--backend", default="local", metavar="{local,ray}",
                        help="local: this machine's worker processes (default); ray: Ray tasks / env actors on "
                             "the cluster at --ray-address (else $RAY_ADDRESS, else a Ray instance started here)")
    parser.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                        help="--backend ray: the cluster's head (its GCS address, as `ray start --head` prints "
                             "it), or 'auto' for a cluster started on this machine (default $RAY_ADDRESS)")


def backend_from_args(args: argparse.Namespace) -> tuple[str, str | None]:
    """``(backend, address)`` of the parsed options; ``address`` is ``None`` for a local Ray
    instance (and for ``--backend local``).

    :raises ValueError: a ``--num-workers`` below 1, an unknown backend, ``--ray-address``
        without ``--backend ray``, or an address that is not ``HOST:PORT`` / ``auto``.
    """
    if getattr(args, "num_workers", None) is not None:
        check_number("--num-workers", args.num_workers, 1)
    backend = check_choice("--backend", getattr(args, "backend", "local") or "local", BACKENDS)
    address = getattr(args, "ray_address", None)
    if backend != "ray":
        if address:
            raise ValueError(f"--ray-address needs --backend ray (got --backend {backend})")
        return backend, None
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address not in (None, "auto"):
        _split_host_port(address)   # a malformed address fails here, before any work
    return backend, address


# ============================================================================ connection
def _split_host_port(address: str) -> tuple[str, int]:
    """``"host:port"`` / ``"[v6]:port"`` → ``(host, port)``; else ``ValueError`` naming the option."""
    if "://" in address:   # ray:// (Ray Client) needs the ray[client] extra, not installed here
        raise ValueError(f"--ray-address takes the head's HOST:PORT or 'auto' (Ray Client ray:// addresses "
                         f"are not supported), got {address!r}")
    host, sep, port = address.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--ray-address must be HOST:PORT (the head's address, e.g. 10.0.0.5:6379) or 'auto', "
                         f"got {address!r}")
    return host, int(port)


#: HTTP/2 client preface + an empty SETTINGS frame: a gRPC server (Ray's GCS) answers with its SETTINGS
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def probe(address: str, timeout_s: float = 5.0) -> None:
    """Check that something at ``address`` speaks gRPC, before ``ray.init``: Ray itself keeps
    retrying an unreachable address for minutes and logs every try.

    A TCP connect, then the HTTP/2 preface, whose answer must start with a SETTINGS frame
    (with ``RAY_USE_TLS`` set, only the connect).

    :raises ValueError: one line: refused, unreachable, no answer, or not a gRPC server.
    """
    host, port = _split_host_port(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
                return
            sock.sendall(_H2_PREFACE)
            head = sock.recv(9)
    except OSError as exc:
        why = (f"no answer within {timeout_s:g} s" if isinstance(exc, socket.timeout)
               else (exc.strerror or type(exc).__name__).lower())
        raise ValueError(f"--ray-address {address}: cannot reach a Ray cluster there ({why})") from None
    if len(head) < 9 or head[3] != 0x04:
        raise ValueError(f"--ray-address {address}: the server there is not a Ray cluster's head "
                         f"(no gRPC answer)")


def connect(address: str | None = None, *, num_cpus: int | None = None,
            object_store_bytes: int = LOCAL_OBJECT_STORE_BYTES, timeout_s: float = CONNECT_TIMEOUT_S) -> bool:
    """Connect this process to Ray.

    :param address: the cluster (``HOST:PORT``, ``auto``); ``None``: start a local instance
        in this process (``num_cpus`` CPUs, default all of them) that ends with it.
    :param timeout_s: the whole connection, probe included; a cluster that does not answer
        in time is reported, never waited for.
    :returns: ``True`` if this call connected (:func:`session` then disconnects), ``False``
        if the process was connected already (that connection is used, whatever ``address``).
    :raises ValueError: one line: a bad or unreachable address, or Ray's own refusal.

    The caller's SIGINT / SIGTERM handlers are kept: ``ray.init`` installs its own, and
    ``collect`` and ``train ppo`` need theirs to save what they have on Ctrl-C or SIGTERM.
    """
    import ray

    if ray.is_initialized():
        return False
    t0 = time.monotonic()
    if address not in (None, "auto"):
        probe(address, timeout_s=min(5.0, timeout_s))
    kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address is None:
        # "local" starts a new instance even where another one runs on this machine (a bare
        # ray.init() would join that one)
        kwargs.update(address="local", num_cpus=num_cpus, include_dashboard=False,
                      object_store_memory=int(object_store_bytes))
    else:
        kwargs["address"] = address
    main_thread = threading.current_thread() is threading.main_thread()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if main_thread else {}
    box: dict[str, BaseException | bool] = {}

    def init() -> None:
        try:
            ray.init(**kwargs)
            box["ok"] = True
        except Exception as exc:  # noqa: BLE001 - reported by the caller's thread (Ctrl-C passes)
            box["error"] = exc

    if address is None:
        # in this thread: the processes of the instance die with the thread that started them
        # (their parent-death signal), and a local start needs no timeout
        init()
    else:
        # ray.init has no overall timeout: run it aside and stop waiting (a daemon thread
        # does not keep the process alive)
        worker = threading.Thread(target=init, name="ray-init", daemon=True)
        worker.start()
        worker.join(max(timeout_s - (time.monotonic() - t0), 1.0))
    for sig, handler in handlers.items():
        if handler is not None:
            signal.signal(sig, handler)
    if "error" in box:
        exc = box["error"]
        text = str(exc).strip().splitlines()
        where = f"--ray-address {address}" if address else "--backend ray (local instance)"
        raise ValueError(f"{where}: {text[0] if text else type(exc).__name__}") from None
    if "ok" not in box:
        raise ValueError(f"--ray-address {address}: no Ray cluster answered within {timeout_s:g} s")
    return True


@contextlib.contextmanager
def session(backend: str, address: str | None = None, *, num_cpus: int | None = None) -> Iterator[None]:
    """The Ray connection of one command (nothing for ``backend="local"``): :func:`connect`
    on entry, ``ray.shutdown()`` at the end if this session connected.

    :param num_cpus: CPUs of a local instance (``address=None``); default all of them.
    """
    if backend != "ray":
        yield
        return
    started = connect(address, num_cpus=num_cpus)
    try:
        yield
    finally:
        if started:
            import ray
            ray.shutdown()


def _require_connection() -> None:
    import ray

    if not ray.is_initialized():
        raise RuntimeError("the Ray backend is used outside a train.distributed.session()")


# ============================================================================ worker state
#: this process's state of an episode function (an env, a policy): ``{"key": …, "state": …}``,
#: and ``"episode"``, the function of the pool this process serves (:func:`map_local`)
_WORKER: dict[str, Any] = {}


def worker_state(key: Hashable, build: Callable[[], Any]) -> Any:
    """This process's state for ``key``: ``build()`` at the first call with that key, kept
    for the next calls (worker processes and Ray workers run many episodes); a call with
    another key closes the old state (its ``close()``, if it has one) and builds anew.

    Torch, where loaded, runs on one thread, so that an episode's numbers do not depend on
    the process that ran it (nor compete with its sibling workers for the cores). It is set
    before ``build`` too: a worker forked from a parent whose torch had run its OpenMP threads
    spins forever in its first parallel operation (SB3's orthogonal weight init, building a
    policy) unless it runs on one thread.

    :param key: what the state is a function of (compared with ``==``: a dict of kwargs will do).
    :param build: makes the state; runs in the process that runs the episodes.
    """
    if "state" in _WORKER and _WORKER["key"] == key:
        return _WORKER["state"]
    release_worker_state()
    _torch_on_one_thread()
    state = build()
    _torch_on_one_thread()   # build may have loaded it
    _WORKER.update(key=key, state=state)
    return state


def _torch_on_one_thread() -> None:
    torch = sys.modules.get("torch")   # never imported for this: policies that need it load it
    if torch is not None:
        torch.set_num_threads(1)


def release_worker_state() -> None:
    """Close and forget this process's :func:`worker_state` (nothing if there is none)."""
    state = _WORKER.pop("state", None)
    _WORKER.pop("key", None)
    close = getattr(state, "close", None)
    if callable(close):
        close()


# ============================================================================ episodes in local processes
def _pool_init(episode: Callable[[Any], Any]) -> None:
    """A pool worker's start: the parent handles Ctrl-C (the terminal sends it to the whole
    process group) and SIGTERM; a worker ignores SIGINT and dies quietly of a SIGTERM sent to it.

    The stop signals were blocked across the fork (:func:`map_local`), so that none ran the
    parent's handlers in this process before these lines."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(STOP_SIGNALS))
    _WORKER["episode"] = episode


def _pool_call(item):
    """A pool worker's task: the pool's episode function (sent once, by the initializer) on ``item``."""
    return _WORKER["episode"](item)


@contextlib.contextmanager
def _stop_signals_blocked() -> Iterator[None]:
    """Hold SIGINT and SIGTERM in this thread while worker processes are forked (they start
    with the mask; :func:`_pool_init` lifts it once their own handlers are set)."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, set(STOP_SIGNALS))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _task_error(item, exc: BaseException) -> RuntimeError:
    """The one-line error of an episode that raised in a worker (its item, the exception's first line)."""
    return RuntimeError(f"episode {item!r} failed: {type(exc).__name__}: {_first_line(exc)}")


def map_local(episode: Callable[[Any], Any], items: Sequence, *, num_workers: int | None = 1,
              desc: str = "", progress: bool = True) -> Iterator[tuple[int, Any]]:
    """``(index, episode(items[index]))`` for every item, run by ``num_workers`` processes of
    this machine, yielded as they finish, each index exactly once.

    With one worker (``num_workers`` 1 or ``None``, or a single item) the episodes run in
    this process, in order, and an exception raised by ``episode`` propagates as it is. Otherwise a
    ``concurrent.futures.ProcessPoolExecutor`` (forked where the platform can) of at most
    ``len(items)`` processes runs them; ``episode`` (a module-level function or a
    ``functools.partial`` of one) reaches each process once, through its initializer.

    :raises WorkerDied: a worker process ended abruptly (killed, out of memory); the results
        that came back before are yielded first.
    :raises RuntimeError: ``episode`` raised in a worker (its item and first line; the cause chained).

    Closing the generator (an interrupt, an error, the end) cancels the episodes not started
    and kills the worker processes at once, without waiting for the running episodes.
    """
    from tqdm import tqdm

    items = list(items)
    workers = min(1 if num_workers is None else int(num_workers), len(items))
    if workers <= 1:
        with tqdm(total=len(items), desc=desc, unit="ep", disable=not progress, file=sys.stderr) as bar:
            for index, item in enumerate(items):
                result = episode(item)
                bar.update(1)
                yield index, result
        return
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    before = set(multiprocessing.active_children())
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init, initargs=(episode,))
    finished: queue.SimpleQueue = queue.SimpleQueue()   # (index, future), put by the pool's thread
    bar = None
    try:
        with _stop_signals_blocked():   # the processes are forked during the submits
            for index, item in enumerate(items):
                future = pool.submit(_pool_call, item)
                future.add_done_callback(lambda f, i=index: finished.put((i, f)))
        # the bar after the fork: its monitor thread is not copied into the workers
        bar = tqdm(total=len(items), desc=desc, unit="ep", disable=not progress, file=sys.stderr)
        for _ in items:
            # a short wait on a queue (never on the futures' locks), so that Ctrl-C and
            # SIGTERM handlers run at once and leave nothing of the pool's locked
            while True:
                try:
                    index, future = finished.get(timeout=0.5)
                    break
                except queue.Empty:
                    continue
            exc = future.exception()
            if isinstance(exc, BrokenProcessPool):
                raise WorkerDied(f"a worker process ended abruptly: episode {items[index]!r} did not come "
                                 f"back") from None
            if exc is not None:
                raise _task_error(items[index], exc) from exc
            bar.update(1)
            yield index, future.result()
    finally:
        if bar is not None:
            bar.close()
        pool.shutdown(wait=False, cancel_futures=True)
        _kill_children_since(before)   # not waiting for the running episodes: killed
        # The pool's thread may fork a replacement for a worker that died (CPython gh-90622):
        # once it has ended, nothing else starts a process, and what it started is killed too.
        manager = getattr(pool, "_executor_manager_thread", None)
        if manager is not None:
            manager.join(timeout=10.0)
        _kill_children_since(before)


def _kill_children_since(before: set) -> None:
    """Kill and reap every child process of this one that is not in ``before``."""
    while alive := [p for p in multiprocessing.active_children() if p not in before]:
        for process in alive:
            process.kill()
        for process in alive:
            process.join()


# ============================================================================ either backend
def map_episodes(episode: Callable[[Any], Any], items: Sequence, *, backend: str = "local",
                 num_workers: int | None = None, desc: str = "", progress: bool = True,
                 max_retries: int = MAX_RETRIES, nodes: dict[int, str] | None = None,
                 no_cpu_timeout_s: float = NO_CPU_TIMEOUT_S) -> Iterator[tuple[int, Any]]:
    """``(index, episode(items[index]))`` for every item, yielded as they finish, each index
    exactly once, with a progress bar (stderr) unless ``progress`` is false.

    ``episode`` must be picklable by reference (a module-level function, or a
    ``functools.partial`` of one): it is sent once to each worker process or to the cluster
    (``ray.put``), whose processes keep what it caches (:func:`worker_state`) for the next items.

    :param backend: ``"local"``: :func:`map_local`, ``num_workers`` processes (``None``: 1,
        this process); ``"ray"``: Ray tasks inside a :func:`session`, one CPU each, spread
        over the nodes, ``num_workers`` of them submitted at once (``None``: all; Ray runs
        as many as the cluster has CPUs).
    :param max_retries: Ray: runs again of a task whose worker process or node died (Ray's
        ``max_retries``); an exception raised by ``episode`` is not retried.
    :param nodes: Ray: filled with ``{index: node id}`` of the node each result came from.
    :param no_cpu_timeout_s: Ray: pending tasks with no CPU in the whole cluster for this long
        (every worker node gone) raise :class:`WorkerDied` instead of waiting forever.
    :raises WorkerDied: a worker lost (a local process ended abruptly; a Ray task lost beyond
        its retries, or no CPU left).
    :raises RuntimeError: ``episode`` raised in a worker (its item and first line; the cause
        chained); in this process (local, one worker) its own exception.

    Closing the generator (an interrupt, an error) cancels the episodes still pending.
    """
    check_choice("backend", backend, BACKENDS)
    if backend == "local":
        return map_local(episode, items, num_workers=num_workers, desc=desc, progress=progress)
    return _map_ray(episode, list(items), desc=desc, progress=progress, max_in_flight=num_workers,
                    max_retries=max_retries, nodes=nodes, no_cpu_timeout_s=no_cpu_timeout_s)


# ============================================================================ episodes as Ray tasks
def _call(episode: Callable, item) -> tuple[str, Any]:
    """The Ray task: ``episode(item)`` and the node it ran on."""
    import ray

    return ray.get_runtime_context().get_node_id(), episode(item)


#: what is built on first use (Ray and SB3 imported then): the remote task, the RayVecEnv class
_LAZY: dict[str, Any] = {}


def _remote_call():
    if "call" not in _LAZY:
        import ray
        _LAZY["call"] = ray.remote(_call)
    return _LAZY["call"]


def _first_line(exc: BaseException) -> str:
    lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
    return lines[0].strip() if lines else type(exc).__name__


def _map_ray(episode: Callable[[Any], Any], items: list, *, desc: str, progress: bool,
             max_in_flight: int | None, max_retries: int, nodes: dict[int, str] | None,
             no_cpu_timeout_s: float) -> Iterator[tuple[int, Any]]:
    """:func:`map_episodes` on Ray: one task (one CPU) per item, spread over the nodes."""
    import ray
    from tqdm import tqdm

    _require_connection()
    remote = _remote_call().options(max_retries=int(max_retries), scheduling_strategy="SPREAD")
    fn_ref = ray.put(episode)
    limit = len(items) if max_in_flight is None else max(1, int(max_in_flight))
    pending: dict[Any, int] = {}
    next_index, done = 0, set()
    bar = tqdm(total=len(items), desc=desc, unit="ep", disable=not progress, file=sys.stderr)
    no_cpu_since: float | None = None
    try:
        while len(done) < len(items):
            while next_index < len(items) and len(pending) < limit:
                pending[remote.remote(fn_ref, items[next_index])] = next_index
                next_index += 1
            # a short wait, so that Ctrl-C / SIGTERM handlers run and a dead cluster is noticed
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            if not ready:
                if ray.cluster_resources().get("CPU", 0) > 0:
                    no_cpu_since = None
                elif no_cpu_since is None:
                    no_cpu_since = time.monotonic()
                elif time.monotonic() - no_cpu_since > no_cpu_timeout_s:
                    raise WorkerDied(f"the Ray cluster has had no CPU for {no_cpu_timeout_s:g} s (its nodes are "
                                     f"gone); {len(items) - len(done)} episode(s) not run")
                continue
            for ref in ready:
                index = pending.pop(ref)
                try:
                    node, result = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                    raise _task_error(items[index], cause) from cause
                except ray.exceptions.RayError as exc:
                    raise WorkerDied(f"episode {items[index]!r} lost: its worker or node died at each of its "
                                     f"{max_retries + 1} tries ({type(exc).__name__}: {_first_line(exc)})") from None
                if index in done:  # never: Ray returns one result per task; guarded all the same
                    continue
                done.add(index)
                if nodes is not None:
                    nodes[index] = node
                bar.update(1)
                yield index, result
    finally:
        bar.close()
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)


# ============================================================================ VecEnv of actors
class _EnvWorker:
    """One env in a Ray actor: the commands of SB3's ``SubprocVecEnv`` worker (SB3 2.9,
    ``stable_baselines3.common.vec_env.subproc_vec_env._worker``), one method each."""

    def __init__(self, env_fn: Callable):
        self.env = env_fn()

    def node_id(self) -> str:
        import ray
        return ray.get_runtime_context().get_node_id()

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        # SB3's VecEnv API, as SubprocVecEnv: done, TimeLimit.truncated, auto-reset
        done = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        reset_info: dict = {}
        if done:
            info["terminal_observation"] = observation
            observation, reset_info = self.env.reset()
        return observation, reward, done, info, reset_info

    def reset(self, seed, options):
        return self.env.reset(seed=seed, **({"options": options} if options else {}))

    def render(self):
        return self.env.render()

    def spaces(self):
        return self.env.observation_space, self.env.action_space

    def env_method(self, name: str, args, kwargs):
        return self.env.get_wrapper_attr(name)(*args, **kwargs)

    def get_attr(self, name: str):
        return self.env.get_wrapper_attr(name)

    def has_attr(self, name: str) -> bool:
        try:
            self.env.get_wrapper_attr(name)
            return True
        except AttributeError:
            return False

    def set_attr(self, name: str, value) -> None:
        setattr(self.env, name, value)

    def is_wrapped(self, wrapper_class) -> bool:
        from stable_baselines3.common.env_util import is_wrapped
        return is_wrapped(self.env, wrapper_class)

    def close(self) -> None:
        self.env.close()


def _stack_obs(obs: Sequence, space):
    """Observations of the envs stacked along a first axis (Dict / Tuple spaces per key)."""
    if isinstance(space, spaces.Dict):
        return {k: np.stack([o[k] for o in obs]) for k in space.spaces}
    if isinstance(space, spaces.Tuple):
        return tuple(np.stack([o[i] for o in obs]) for i in range(len(space.spaces)))
    return np.stack(obs)


def __getattr__(name: str):
    # RayVecEnv subclasses SB3's VecEnv: built on first use, so that importing this module
    # (every tool does, for the options) imports neither SB3 nor torch nor Ray
    if name == "RayVecEnv":
        return _ray_vec_env_cls()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _ray_vec_env_cls():
    if "vecenv" in _LAZY:
        return _LAZY["vecenv"]
    import ray
    from stable_baselines3.common.vec_env import VecEnv

    actor_cls = ray.remote(_EnvWorker)

    class _RayVecEnv(VecEnv):
        """SB3 ``VecEnv`` with each env in a Ray actor (one CPU each, spread over the nodes).

        It does what ``SubprocVecEnv`` does, command for command: ``seed`` (``seed + i`` for
        env ``i`` at the next ``reset``), ``reset`` with the seeds and options, ``step_async``
        / ``step_wait`` (done = terminated or truncated, ``TimeLimit.truncated``, auto-reset
        with ``terminal_observation`` in the info and the new ``reset_infos``),
        ``env_method``, ``get_attr``, ``set_attr``, ``has_attr``, ``env_is_wrapped``,
        ``get_images`` and ``close``; so with the same env functions and seeds it gives the
        same rollouts.

        :param env_fns: one function per env, building it (picklable: it runs in the actor).
        :param timeout_s: seconds one command may take (the actors' start included).
        :raises ValueError: the cluster has fewer CPUs than envs (the actors could never start).
        :raises WorkerDied: an actor (or its node) died, or did not answer in time; an env
            cannot be restarted in the middle of its episodes, so it is reported, not retried.
        """

        def __init__(self, env_fns: Sequence[Callable], timeout_s: float = ACTOR_TIMEOUT_S):
            _require_connection()
            n = len(env_fns)
            cpus = ray.cluster_resources().get("CPU", 0)
            if cpus < n:
                raise ValueError(f"--num-envs {n} needs {n} CPUs in the Ray cluster, it has {cpus:g} (a node can "
                                 f"offer more than it has: ray start --num-cpus N)")
            self.waiting, self.closed, self.timeout_s = False, False, float(timeout_s)
            self._refs: list = []
            self.actors = [actor_cls.options(num_cpus=1, scheduling_strategy="SPREAD", max_restarts=0).remote(fn)
                           for fn in env_fns]
            try:
                #: the node id of each env's actor
                self.node_ids: list[str] = self._gather([a.node_id.remote() for a in self.actors])
                observation_space, action_space = self._gather([self.actors[0].spaces.remote()])[0]
            except BaseException:
                self._kill()
                raise
            super().__init__(n, observation_space, action_space)

        # ---------------------------------------------------------------- plumbing
        def _gather(self, refs: list, indices: Sequence[int] | None = None) -> list:
            indices = list(range(len(refs))) if indices is None else list(indices)
            try:
                return ray.get(refs, timeout=self.timeout_s)
            except ray.exceptions.GetTimeoutError:
                raise WorkerDied(f"env actors {indices} did not answer within {self.timeout_s:g} s") from None
            except ray.exceptions.RayTaskError as exc:
                cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                raise RuntimeError(f"an env actor failed: {type(cause).__name__}: {_first_line(cause)}") from cause
            except ray.exceptions.RayError as exc:
                raise WorkerDied(f"an env actor died ({type(exc).__name__}: {_first_line(exc)})") from None

        def _call(self, method: str, indices, *args) -> list:
            idx = list(self._get_indices(indices))
            return self._gather([getattr(self.actors[i], method).remote(*args) for i in idx], idx)

        def _kill(self) -> None:
            for a in self.actors:
                with contextlib.suppress(Exception):
                    ray.kill(a)

        # ---------------------------------------------------------------- VecEnv
        def step_async(self, actions: np.ndarray) -> None:
            self._refs = [a.step.remote(action) for a, action in zip(self.actors, actions, strict=True)]
            self.waiting = True

        def step_wait(self):
            results = self._gather(self._refs)
            self.waiting, self._refs = False, []
            obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
            return _stack_obs(obs, self.observation_space), np.stack(rews), np.stack(dones), infos

        def reset(self):
            results = self._gather([a.reset.remote(self._seeds[i], self._options[i])
                                    for i, a in enumerate(self.actors)])
            obs, self.reset_infos = zip(*results, strict=True)
            self._reset_seeds()   # seeds and options are used once, as in SubprocVecEnv
            self._reset_options()
            return _stack_obs(obs, self.observation_space)

        def close(self) -> None:
            if self.closed:
                return
            try:
                if self.waiting:
                    with contextlib.suppress(WorkerDied, RuntimeError):
                        self._gather(self._refs)
                with contextlib.suppress(WorkerDied, RuntimeError):
                    self._gather([a.close.remote() for a in self.actors])
            finally:
                self._kill()
                self.closed = True

        def get_images(self):
            if self.render_mode != "rgb_array":
                warnings.warn(f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` "
                              f"to obtain images.")
                return [None for _ in self.actors]
            return self._call("render", None)

        def has_attr(self, attr_name: str) -> bool:
            return all(self._call("has_attr", None, attr_name))

        def get_attr(self, attr_name: str, indices=None) -> list:
            return self._call("get_attr", indices, attr_name)

        def set_attr(self, attr_name: str, value, indices=None) -> None:
            self._call("set_attr", indices, attr_name, value)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
            return self._call("env_method", indices, method_name, method_args, method_kwargs)

        def env_is_wrapped(self, wrapper_class, indices=None) -> list:
            return self._call("is_wrapped", indices, wrapper_class)

    _RayVecEnv.__name__ = _RayVecEnv.__qualname__ = "RayVecEnv"
    _RayVecEnv.__module__ = __name__
    _LAZY["vecenv"] = _RayVecEnv
    return _RayVecEnv
