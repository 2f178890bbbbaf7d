"""Ensembles on a Dask cluster: the same bits as one process, nothing lost when a worker dies.

Replicas are independent and a replica gives the same bits alone or inside an ensemble
(tests/test_simulation.py), so an ensemble is split into contiguous tasks of replicas;
each task builds ``Simulation(scenes[a:b], protocol, **settings)`` on a worker with the
whole ensemble's compiled kernel (``Simulation.use_features``) and runs it, and the
client concatenates the tasks' Results in replica order (``Result.concatenate``).

    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1") as lc, Client(lc) as client:
        result = tf.Simulation(scenes, protocol).run(client=client)

Workers: a worker plugin calls ``taifric.init(arch, precision, threads=<the worker's
nthreads>)`` once per worker process, on the one thread of a worker executor named
"taifric" where every task then runs (Taichi compiles only on the thread of ti.init), so
tasks in one process take turns and a task's kernel spreads over the worker's threads.
Processes, not threads, hold Taichi. Taichi's offline cache (~/.cache/taichi) makes every
kernel set compile once per machine.

Task size (``plan_tasks``): estimated cost of a replica = steps × (per-step cost of N
particles) + records × (per-record cost); a task aims at
``clamp(total / (TASKS_PER_THREAD × threads), min_task_seconds(workers), MAX_TASK_SECONDS)``
of work, at least as many replicas as a worker has threads. min_task_seconds keeps the
per-task overhead (renders/bench/CLUSTER.md: 10-25 worker-ms) and the scheduler's
per-task cost (about 1.5 ms at saturation) below a few per cent even on 1000 workers.

Faults: a task lost with its worker is recomputed by Dask elsewhere (same bits: nothing in
a task depends on where it runs); with a checkpoint directory every task writes
``DIR/task-<key>.npz`` (``taifric.checkpoint``) every ``checkpoint_every`` time units and at
its end, so a recomputed task resumes from its last checkpoint and a whole interrupted
run (``--resume DIR``) recomputes nothing it finished.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import os
import signal
import sys
import threading
import time
import uuid

from .errors import ParameterError

#: tasks per worker thread when the ensemble is large: the last wave idles <= 1/4 task
TASKS_PER_THREAD = 4
#: a task is at least this much work (s), so the per-task overhead stays below ~2 %
MIN_TASK_SECONDS = 2.0
#: scheduler time per task (s): 1.4-1.7 ms measured at saturation here (taifric/bench/cluster.py),
#: doubled for the heartbeats of many real workers; min_task_seconds keeps it below 5 % busy
SCHEDULER_SECONDS_PER_TASK = 3e-3
#: a task is at most this much work (s): bounds what a lost task without checkpoints costs
MAX_TASK_SECONDS = 600.0
#: CPU seconds of one particle-step (rk4-event, N = 1, measured here: README "Performance")
STEP_SECONDS = 5e-7
#: one record row costs about this many time steps (an evaluate and a copy)
RECORD_STEPS = 2.0
#: in a checkpoint directory: the command line that ``--resume DIR`` runs again
COMMAND_FILE = "command.json"


class ClusterError(ParameterError):
    """A cluster cannot run the ensemble (bad address, no scheduler, a worker without
    taifric): one line naming the problem; the CLI exits with status 2."""


class ClusterLost(ClusterError):
    """The scheduler went away mid-run (the CLI adds how to resume)."""


# ---------------------------------------------------------------------- the active client
_ACTIVE = {"client": None, "options": {}}


def activate(client, **options):
    """Make ``Simulation.run()`` (without ``client=``) run on ``client``, with ``options`` of
    :func:`run_simulation` (checkpoint_dir, checkpoint_every, task_replicas). The CLI's
    ``--workers`` / ``--scheduler`` do this, so the paper runner uses the cluster unchanged."""
    _ACTIVE.update(client=client, options=dict(options))


def deactivate():
    _ACTIVE.update(client=None, options={})


def active_client():
    """The client set by :func:`activate`, or None (then runs stay in this process)."""
    return _ACTIVE["client"]


# ---------------------------------------------------------------------- worker side
#: the worker executor that holds Taichi: Taichi compiles only on the thread of ti.init
EXECUTOR = "taifric"


def _plugin_setup(plugin, worker):
    from concurrent.futures import ThreadPoolExecutor
    from . import runtime
    if EXECUTOR in worker.executors:  # registered again: keep the thread that holds Taichi
        return
    executor = ThreadPoolExecutor(1, thread_name_prefix="taifric-taichi")
    executor.submit(runtime.init, plugin.arch, plugin.precision, worker.state.nthreads).result()
    worker.executors[EXECUTOR] = executor


@functools.lru_cache(maxsize=None)
def _plugin_class():
    from distributed import WorkerPlugin

    class TaichiWorkerPlugin(WorkerPlugin):
        """Initialise Taichi once in every worker process, with the worker's thread count,
        on the one thread of the worker's ``taifric`` executor, where every task then runs
        (Taichi compiles only on the thread that called ti.init; tasks of a process take
        turns, and a task's kernel spreads over the worker's threads)."""

        name = "taifric-taichi"

        def __init__(self, arch: str = "cpu", precision: str = "f64"):
            self.arch = arch
            self.precision = precision

        setup = _plugin_setup

    TaichiWorkerPlugin.__module__ = __name__
    TaichiWorkerPlugin.__qualname__ = "TaichiWorkerPlugin"
    return TaichiWorkerPlugin


def __getattr__(name):
    # taifric.cluster.TaichiWorkerPlugin, built on first use: importing distributed costs
    # 0.4 s, which the command line (that imports this module for its options) need not pay
    if name == "TaichiWorkerPlugin":
        return _plugin_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclasses.dataclass(frozen=True)
class Task:
    """Replicas [first, stop) of an ensemble, and where the task checkpoints."""

    index: int
    first: int
    stop: int
    key: str
    topic: str
    checkpoint: str | None = None
    checkpoint_every: float | None = None


def _emit(topic, msg):
    try:
        from distributed import get_worker
        get_worker().log_event(topic, msg)
    except ValueError:  # not on a worker (a direct call)
        pass


def run_task(task: Task, scenes, protocol, settings: dict, features):
    """Worker side, on the worker's one Taichi thread (TaichiWorkerPlugin): run replicas
    ``task.first:task.stop`` with the whole ensemble's kernel ``features``; resume from
    ``task.checkpoint`` when it exists. Returns (Result, the worker's process id)."""
    from . import checkpoint, runtime
    from .simulation import Simulation
    from .triggers import Periodic
    from .writers import CustomWriter

    runtime.ensure_init()  # normally done: the plugin started Taichi on this thread
    sim = None
    if task.checkpoint and os.path.exists(task.checkpoint):
        sim, meta = checkpoint.load_checkpoint(task.checkpoint)
        if meta.get("task_key") != task.key:
            raise ParameterError("--checkpoint-dir", f"{task.checkpoint} belongs to another task",
                                 "a directory of this run")
    if sim is None:
        sim = Simulation(scenes, protocol, **settings)
    sim.use_features(features)
    _emit(task.topic, ("start", task.index, sim.step, os.getpid()))
    if task.checkpoint:  # every checkpoint_every time units, and at the end (finished: never recomputed)
        every = task.checkpoint_every
        trigger = Periodic(checkpoint.every_steps(sim, every)) if every else None
        sim.writers.append(checkpoint.Checkpointer(task.checkpoint, trigger, extra=dict(task_key=task.key)))
    sim.writers.append(CustomWriter(lambda s: _emit(task.topic, ("progress", task.index, s.step, os.getpid()))))
    return sim.run_in_process(), os.getpid()


# ---------------------------------------------------------------------- task size
def replica_seconds(sim) -> float:
    """Estimated CPU seconds of one replica of ``sim`` (cost model, see the module doc)."""
    n = sim.n_particles
    f = sim.features
    per_step = STEP_SECONDS * (n + (n * (n - 1) / 2 if f.pairs else 0))
    per_step *= 1.3 if (f.rotation or f.tangential) else 1.0
    records = sim.n_steps // sim.rec_every if sim.rec_every else 0
    return per_step * (sim.n_steps + RECORD_STEPS * records)


def min_task_seconds(workers: int) -> float:
    """Smallest task worth sending: overhead below ~2 % and the scheduler below 5 % busy
    (``workers`` tasks finishing every task-length, at SCHEDULER_SECONDS_PER_TASK each)."""
    return max(MIN_TASK_SECONDS, 20.0 * SCHEDULER_SECONDS_PER_TASK * workers)


def plan_tasks(sim, workers: int, threads: int, task_replicas: int | None = None):
    """Contiguous replica ranges [(first, stop)] for ``workers`` worker processes with
    ``threads`` threads in all. ``task_replicas`` forces the size (tests, benchmarks)."""
    R = len(sim.scenes)
    if task_replicas is None:
        per = replica_seconds(sim)
        target = min(max(R * per / (TASKS_PER_THREAD * threads), min_task_seconds(workers)),
                     MAX_TASK_SECONDS)
        size = max(int(round(target / per)) if per > 0 else R, -(-threads // max(workers, 1)))
    else:
        if int(task_replicas) != task_replicas or task_replicas < 1:
            raise ParameterError("--task-replicas", f"got {task_replicas!r}", "integers >= 1")
        size = int(task_replicas)
    size = max(1, min(size, R))
    return [(a, min(a + size, R)) for a in range(0, R, size)]


def task_key(sim, first: int, stop: int) -> str:
    """Content key of a task: its scenes, protocol, settings and compiled features."""
    blob = json.dumps(dict(scenes=[s.parameters() for s in sim.scenes[first:stop]],
                           protocol=dataclasses.asdict(sim.protocol), settings=sim.settings,
                           features=dataclasses.asdict(sim.features), first=first, stop=stop),
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


# ---------------------------------------------------------------------- client side
class ClusterProgress:
    """What a run's writers read in a cluster run (taifric.writers): ``step`` is the
    replica-average number of steps done (so ``step × replicas`` are the replica-steps
    done), ``n_steps`` the total, ``time`` = step × dt."""

    def __init__(self, n_steps: int, replicas: int, dt: float):
        self.n_steps = n_steps
        self.replicas = replicas
        self.dt = dt
        self.step = 0

    @property
    def time(self) -> float:
        return self.step * self.dt


def _progress_writers(sim):
    """``sim``'s writers, which a cluster run calls with a ClusterProgress; refuses those that
    read the state (it stays on the workers)."""
    for w in sim.writers:
        if w.needs_state:
            raise ParameterError("writers", f"{type(w).__name__} reads the state, which stays on the workers "
                                 "of a cluster run", "writers of the progress only (ProgressBar, CustomWriter); "
                                 "checkpoints: checkpoint_dir")
    return list(sim.writers)


def _stderr(msg):
    print(msg, file=sys.stderr, flush=True)


def workers_of(client) -> dict:
    """{address: nthreads} of the workers now connected."""
    return {a: w["nthreads"] for a, w in client.scheduler_info()["workers"].items()}


def run_simulation(sim, client, progress: bool = False, checkpoint_dir: str | None = None,
                   checkpoint_every: float | None = None, task_replicas: int | None = None, log=_stderr):
    """Run ``sim``'s replicas as tasks on ``client``'s workers; the same Result as
    ``sim.run()`` in one process, bitwise. ``sim`` itself is not advanced.

    progress: one bar over all replica-steps. ``sim.writers`` act with a ClusterProgress at
    every progress report, whatever their trigger (a request to stop is not honoured: the
    tasks run to their end); writers that need the state are refused. checkpoint_dir: every task checkpoints there (every
    ``checkpoint_every`` time units and at its end) and resumes from it. log(line): where
    recomputed tasks are reported (stderr).
    """
    from distributed import as_completed
    from .results import Result

    if checkpoint_every is not None and not checkpoint_every > 0:
        raise ParameterError("--checkpoint-every", f"got {checkpoint_every!r}", "(0, inf) time units")
    if checkpoint_every is not None and checkpoint_dir is None:
        raise ParameterError("--checkpoint-every", "needs --checkpoint-dir DIR with a cluster", "")
    if sim.step:
        raise ParameterError("client", "the simulation has already advanced", "a fresh Simulation")
    writers = _progress_writers(sim)
    prepare(client)
    workers = workers_of(client)
    if not workers:
        raise ClusterError("--scheduler", "the cluster has no workers", ">= 1 worker")
    ranges = plan_tasks(sim, len(workers), sum(workers.values()), task_replicas)
    if checkpoint_dir:
        os.makedirs(checkpoint_dir, exist_ok=True)
    topic = f"taifric-{uuid.uuid4().hex[:12]}"
    tasks = []
    for i, (a, b) in enumerate(ranges):
        key = task_key(sim, a, b)
        path = os.path.join(checkpoint_dir, f"task-{key}.npz") if checkpoint_dir else None
        tasks.append(Task(i, a, b, key, topic, path, checkpoint_every))
    if checkpoint_dir:
        found = sum(os.path.exists(t.checkpoint) for t in tasks)
        if found:
            log(f"taifric: {found} of {len(tasks)} tasks resume from their checkpoints in {checkpoint_dir}")

    state = dict(steps={}, starts={}, lines=[])
    lock = threading.Lock()

    def on_event(event):
        kind, index, step, pid = event[1]
        with lock:
            state["steps"][index] = max(state["steps"].get(index, 0), step)
            if kind == "start":
                starts = state["starts"].setdefault(index, [])
                starts.append((pid, step))
                if len(starts) > 1:
                    t = tasks[index]
                    where = f"from its checkpoint at step {step}" if step else "from the start"
                    state["lines"].append(f"taifric: task {index} ({_replicas(t)}) recomputed "
                                          f"on worker process {pid} {where}: its worker process "
                                          f"{starts[-2][0]} was lost")

    client.subscribe_topic(topic, on_event)
    scenes, settings, features = sim.scenes, sim.settings, sim.features
    total = len(sim.scenes) * sim.n_steps
    report = ClusterProgress(sim.n_steps, len(sim.scenes), sim.dt)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=total, unit="rep-step", unit_scale=True, desc="cluster", leave=False)
    futures = {}
    results = [None] * len(tasks)
    pids = [None] * len(tasks)
    started = []
    try:
        for w in writers:
            w.start(report)
            started.append(w)
        import dask
        with dask.annotate(executor=EXECUTOR):
            for t in tasks:
                futures[client.submit(run_task, t, scenes[t.first:t.stop], sim.protocol, settings, features,
                                      key=f"{topic}-{t.index}", pure=False)] = t.index
        finished = as_completed(list(futures), with_results=True, raise_errors=False)
        while not finished.is_empty():
            batch = finished.next_batch(block=False)
            if not batch:
                time.sleep(0.05)
            for f, value in batch:
                i = futures[f]
                if f.status == "cancelled" or isinstance(value, BaseException):
                    raise ClusterLost("--scheduler", f"lost the cluster: task {i} {f.status}", "")
                if f.status == "error":
                    exc = value[1]
                    if isinstance(exc, ParameterError):
                        raise exc
                    raise ClusterError("cluster", f"task {i} failed on its worker: {type(exc).__name__}: {exc}",
                                       "")
                results[i], pids[i] = value
                f.release()
                with lock:
                    state["steps"][i] = sim.n_steps
            with lock:
                lines, state["lines"] = state["lines"], []
                done_steps = sum((tasks[i].stop - tasks[i].first) * s for i, s in state["steps"].items())
            for line in lines:
                log(line)
            if bar is not None:
                bar.update(done_steps - bar.n)
            if writers and done_steps // len(sim.scenes) != report.step:
                report.step = done_steps // len(sim.scenes)
                for w in writers:
                    w.write(report)
        _finish_lines(state, lock, tasks, pids, log)
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(futures))
        raise
    finally:
        client.unsubscribe_topic(topic)
        if bar is not None:
            bar.close()
        for w in started:
            w.finish(report)
    return Result.concatenate(results)


def _replicas(task):
    return f"replica {task.first}" if task.stop == task.first + 1 else f"replicas {task.first}-{task.stop - 1}"


def _finish_lines(state, lock, tasks, pids, log):
    """A task whose only seen start was on another worker process than the one that
    returned it was recomputed too (its start event was lost with its worker)."""
    with lock:
        lines, state["lines"] = state["lines"], []
        for i, pid in enumerate(pids):
            starts = state["starts"].get(i, [])
            if len(starts) == 1 and starts[0][0] != pid:
                t = tasks[i]
                lines.append(f"taifric: task {i} ({_replicas(t)}) recomputed on worker "
                             f"process {pid}: its worker process {starts[0][0]} was lost")
    for line in lines:
        log(line)


def run_ensemble(client, scenes, protocol, progress: bool = False, checkpoint_dir=None, checkpoint_every=None,
                 task_replicas=None, **settings):
    """``Simulation(scenes, protocol, **settings)`` run on ``client`` (validated here first)."""
    from .simulation import Simulation
    sim = Simulation(scenes, protocol, **settings)
    return run_simulation(sim, client, progress=progress, checkpoint_dir=checkpoint_dir,
                          checkpoint_every=checkpoint_every, task_replicas=task_replicas)


def run_active(sim, progress=False):
    """``Simulation.run`` with the client of :func:`activate`. Every ensemble of a command
    (the paper's figures run many) shares the checkpoint directory: task files are named
    by their content key, so no two different tasks meet."""
    return run_simulation(sim, _ACTIVE["client"], progress=progress, **_ACTIVE["options"])


# ---------------------------------------------------------------------- connecting
def _security_for(address: str):
    from distributed.security import Security
    if not address.startswith("tls://"):
        return None
    sec = Security()  # from Dask's config: distributed.comm.tls.{ca-file, client.cert, client.key}
    if not (sec.tls_ca_file and sec.tls_client_cert):
        raise ClusterError("--scheduler", f"{address} is tls:// but no certificates are configured",
                           "distributed.comm.tls.ca-file / client.cert / client.key in --dask-config FILE")
    return sec


def _scheduler_address(text: str) -> str:
    if os.path.isfile(text):  # a scheduler file (dask scheduler --scheduler-file, dask-jobqueue)
        try:
            with open(text) as f:
                text = json.load(f)["address"]
        except (OSError, ValueError, KeyError):
            raise ClusterError("--scheduler", f"{text} is not a Dask scheduler file", "a JSON file with 'address'") \
                from None
    scheme, sep, rest = text.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or scheme not in ("tcp", "tls") or not colon or not host or not port.isdigit():
        raise ClusterError("--scheduler", f"bad address {text!r}", "tcp://HOST:PORT, tls://HOST:PORT or a scheduler file")
    return text


def check_workers(client):
    """Every worker imports this taifric (same version) and initialised Taichi; else one line."""
    from . import __version__
    # eval is a builtin, so the probe reaches a worker that cannot import taifric
    answers = client.run(eval, "__import__('taifric.cluster').__version__", on_error="return")
    for address, answer in answers.items():
        if isinstance(answer, BaseException):
            raise ClusterError("worker", f"{address} cannot import taifric.cluster "
                               f"({type(answer).__name__}: {answer})", "taifric installed on every worker")
        version = answer
        if version != __version__:
            raise ClusterError("worker", f"{address} has taifric {version}, this client {__version__}",
                               "the same taifric on every worker")


_PREPARED = set()


def prepare(client):
    """Check the workers (:func:`check_workers`) and start Taichi on them (the worker
    plugin, with this process's backend and precision); once per client."""
    from . import runtime
    if client.id in _PREPARED:
        return
    check_workers(client)
    runtime.ensure_init()
    rt = runtime.settings()
    try:
        client.register_plugin(_plugin_class()(rt["arch"], rt["precision"]))
    except Exception as exc:  # the plugin failed on a worker (e.g. ParameterError of runtime.init)
        raise ClusterError("worker", f"Taichi did not start on a worker: {type(exc).__name__}: {exc}", "") from None
    _PREPARED.add(client.id)


@contextlib.contextmanager
def connect(workers: int | None = None, scheduler: str | None = None, threads: int | None = None,
            timeout: float | None = None, dask_config: str | None = None, log=_stderr):
    """A Client on a LocalCluster of ``workers`` processes (127.0.0.1 only, dashboard too) or
    on the running ``scheduler``; workers checked and their Taichi started. Closes on exit.
    ``timeout``: seconds to reach the scheduler (None: CONNECT_TIMEOUT_S)."""
    import dask
    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
    if dask_config:
        import yaml
        try:
            with open(dask_config) as f:
                dask.config.update(dask.config.config, yaml.safe_load(f) or {}, priority="new")
        except (OSError, yaml.YAMLError) as exc:
            raise ClusterError("--dask-config", f"cannot read {dask_config}: {type(exc).__name__}", "a YAML file") \
                from None
    if not timeout > 0:
        raise ParameterError("--connect-timeout", f"got {timeout!r}", "(0, inf) seconds")
    from distributed import Client, LocalCluster
    with contextlib.ExitStack() as stack:
        if workers is not None:
            if int(workers) != workers or workers < 1:
                raise ParameterError("--workers", f"got {workers!r}", "integers >= 1")
            per = threads or max(1, (os.cpu_count() or 1) // int(workers))
            local = stack.enter_context(LocalCluster(
                n_workers=int(workers), threads_per_worker=per, processes=True, host="127.0.0.1",
                dashboard_address="127.0.0.1:0", silence_logs=40))
            client = stack.enter_context(Client(local, timeout=timeout))
        else:
            address = _scheduler_address(scheduler)
            security = _security_for(address)
            try:
                client = stack.enter_context(Client(address, security=security, timeout=timeout))
            except (OSError, TimeoutError) as exc:
                raise ClusterError("--scheduler", f"cannot reach {address} within {timeout:g} s "
                                   f"({type(exc).__name__})", "a running dask scheduler") from None
            try:
                client.wait_for_workers(1, timeout=timeout)
            except TimeoutError:
                raise ClusterError("--scheduler", f"no worker joined {address} within {timeout:g} s",
                                   ">= 1 dask worker") from None
        prepare(client)
        services = client.scheduler_info().get("services", {})
        if "dashboard" in services:
            log(f"taifric: dask dashboard at {client.dashboard_link}")
        yield client


# ---------------------------------------------------------------------- command line
#: seconds a client waits to reach the scheduler unless --connect-timeout says otherwise
CONNECT_TIMEOUT_S = 30.0

#: options that only mean something with --workers or --scheduler (their defaults: None, so
#: a given one is seen and refused without a cluster instead of being ignored)
CLUSTER_ONLY = ("checkpoint_dir", "dask_config", "connect_timeout", "task_replicas")


def add_cluster_arguments(parser, resume: bool = False, checkpoint_every: bool = False):
    """The cluster options of an ensemble command (``resume``/``checkpoint_every``: also add
    ``--resume`` and ``--checkpoint-every``, for commands that do not have them yet)."""
    g = parser.add_argument_group("cluster (Dask; README: On a cluster)")
    g.add_argument("--workers", type=int, default=None,
                   help="run on a LocalCluster of N worker processes on this machine (127.0.0.1 only); "
                        "--threads is then per worker (default: cores / N)")
    g.add_argument("--scheduler", default=None,
                   help="run on a running cluster: tcp://HOST:PORT, tls://HOST:PORT or a scheduler file")
    g.add_argument("--dask-config", default=None, help="YAML of Dask settings (TLS certificates for tls://)")
    g.add_argument("--connect-timeout", type=float, default=None,
                   help=f"seconds to reach the scheduler (default {CONNECT_TIMEOUT_S:g})")
    g.add_argument("--checkpoint-dir", default=None,
                   help="shared folder: every task checkpoints there and resumes from it")
    g.add_argument("--task-replicas", type=int, default=None, help="replicas per task (default: by cost)")
    if checkpoint_every:
        g.add_argument("--checkpoint-every", type=float, default=None, help="simulation time between checkpoints")
    if resume:
        g.add_argument("--resume", default=None, help="continue the cluster run of a --checkpoint-dir DIR")
    return g


def wanted(args) -> bool:
    """Whether the options ask for a cluster run (else the single-process path, unchanged)."""
    resume = getattr(args, "resume", None)
    return bool(args.workers is not None or args.scheduler or (resume and os.path.isdir(resume))
                or any(getattr(args, name, None) is not None for name in CLUSTER_ONLY))


def _write_command(directory, command, argv):
    import tempfile
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(dict(command=command, argv=argv), f)
    os.replace(tmp, os.path.join(directory, COMMAND_FILE))


def resolve(args, command):
    """``args`` itself, or for ``--resume DIR`` the stored command's (see _resumed_args)."""
    resume = getattr(args, "resume", None)
    if resume and os.path.isdir(resume):
        return _resumed_args(args, command)
    if resume and (args.workers is not None or args.scheduler):
        raise ParameterError("--resume", f"{resume} is not a directory: a checkpoint FILE resumes in one process",
                             "a --checkpoint-dir DIR of a cluster run")
    return args


def _resumed_args(args, command):
    """The namespace of the command that wrote ``args.resume`` (a --checkpoint-dir), with the
    cluster options given now in place of the stored ones."""
    from .cli import build_parser
    path = os.path.join(args.resume, COMMAND_FILE)
    try:
        with open(path) as f:
            stored = json.load(f)
    except (OSError, ValueError):
        raise ParameterError("--resume", f"{args.resume} has no readable {COMMAND_FILE}",
                             "a --checkpoint-dir of a cluster run") from None
    if stored.get("command") != command:
        raise ParameterError("--resume", f"{args.resume} is a run of taifric {stored.get('command')}",
                             f"a taifric {command} run")
    new = build_parser().parse_args(stored["argv"])
    defaults = build_parser().parse_args([command])
    if args.workers is not None or args.scheduler:
        new.workers, new.scheduler = args.workers, args.scheduler
    for name in ("dask_config", "connect_timeout", "progress", "no_progress"):
        if hasattr(args, name) and getattr(args, name) != getattr(defaults, name):
            setattr(new, name, getattr(args, name))
    new.checkpoint_dir = args.resume
    new.argv = stored["argv"]
    return new


def check_options(args):
    """The cluster options, checked before anything starts (one line each)."""
    if args.workers is not None and args.scheduler:
        raise ParameterError("--workers", "given with --scheduler", "one of --workers N, --scheduler ADDRESS")
    if args.workers is None and not args.scheduler:
        given = next((name for name in CLUSTER_ONLY if getattr(args, name, None) is not None), "checkpoint_dir")
        raise ParameterError("--" + given.replace("_", "-"), "needs a cluster", "--workers N or --scheduler ADDRESS")
    if args.workers is not None and (int(args.workers) != args.workers or args.workers < 1):
        raise ParameterError("--workers", f"got {args.workers!r}", "integers >= 1")
    if args.scheduler:
        _scheduler_address(args.scheduler)
    if getattr(args, "checkpoint_every", None) is not None and not args.checkpoint_dir:
        raise ParameterError("--checkpoint-every", "needs --checkpoint-dir DIR with a cluster", "")
    if args.task_replicas is not None and args.task_replicas < 1:
        raise ParameterError("--task-replicas", f"got {args.task_replicas}", "integers >= 1")


@contextlib.contextmanager
def session(args, command: str):
    """Connect as the options say, make the client active, and turn Ctrl-C / SIGTERM / a lost
    scheduler into one line saying how to resume (exit 130; a lost scheduler: exit 2)."""
    check_options(args)
    every = getattr(args, "checkpoint_every", None)
    def on_term(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term) if threading.current_thread() is threading.main_thread() else None
    # Dask logs its own tracebacks when the scheduler goes away (reconnect attempts, cancelled
    # futures); the lines that say what happened and how to resume are taifric's
    dask_logs = [logging.getLogger(name) for name in ["distributed"] + [
        n for n in list(logging.root.manager.loggerDict) if n.startswith("distributed.")]]
    dask_levels = [log.level for log in dask_logs]
    for log in dask_logs:
        log.setLevel(logging.CRITICAL)
    hint = (f"; continue with: taifric {command} --resume {args.checkpoint_dir}" if args.checkpoint_dir
            else " (use --checkpoint-dir DIR to keep finished tasks)")
    try:
        with connect(args.workers, args.scheduler, getattr(args, "threads", None), args.connect_timeout,
                     args.dask_config) as client:
            if args.checkpoint_dir:  # what --resume DIR re-runs (written once the cluster is up)
                _write_command(args.checkpoint_dir, command, _argv_of(args, command))
            activate(client, checkpoint_dir=args.checkpoint_dir, checkpoint_every=every,
                     task_replicas=args.task_replicas)
            try:
                yield client
            except KeyboardInterrupt:
                _stderr(f"taifric {command}: interrupted; tasks checkpointed so far are kept{hint}")
                raise SystemExit(130)
            except ClusterLost as exc:
                raise ClusterError("--scheduler", f"{str(exc).split(': ', 1)[1]}{hint}", "") from None
            except (OSError, TimeoutError) as exc:  # the scheduler went away mid-run
                raise ClusterError("--scheduler", f"lost the cluster ({type(exc).__name__}: {exc}){hint}", "") \
                    from None
            finally:
                deactivate()
    finally:
        for log, level in zip(dask_logs, dask_levels):
            log.setLevel(level)
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def _argv_of(args, command):
    """The command line that ``--resume DIR`` re-runs (``args.argv``, set by taifric.cli)."""
    argv = list(getattr(args, "argv", None) or sys.argv[1:])
    if "--checkpoint-dir" not in argv and not any(a.startswith("--checkpoint-dir=") for a in argv):
        argv += ["--checkpoint-dir", args.checkpoint_dir]
    return argv


def simulate_command(args, simulation_from_args, report) -> int:
    """``taifric simulate`` on a cluster: ``simulation_from_args(args)`` builds (and
    validates) the ensemble here, ``report(args, result)`` prints and saves it."""
    from . import runtime
    args = resolve(args, "simulate")
    check_options(args)
    runtime.init(args.arch, args.precision, None)
    sim = simulation_from_args(args)
    with session(args, "simulate"):
        result = run_active(sim, progress=args.progress)
    return report(args, result)
