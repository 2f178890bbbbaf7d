"""Ensembles on a Dask cluster (loopback only): the same bits as one process, nothing lost
when a worker dies, one-line errors for a cluster that cannot run taifric."""
import contextlib
import datetime
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import taifric as tf

pytest.importorskip("distributed")
from taifric import cluster  # noqa: E402
from taifric.cli import build_parser  # noqa: E402
from taifric.cli_simulate import simulation_from_args  # noqa: E402
from taifric.writers import CustomWriter  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = dict(os.environ, PYTHONPATH=ROOT)  # dask workers started by hand import this taifric


def assert_same_bits(a, b):
    """Every field of a Result, bitwise (NaN where NaN)."""
    for k in tf.Result._ARRAYS:
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y, equal_nan=True), k
    assert set(a.series) == set(b.series)
    for q in a.series:
        assert np.array_equal(a.series[q], b.series[q]), q
    assert len(a.events) == len(b.events)
    assert all(np.array_equal(x, y) for x, y in zip(a.events, b.events))
    assert a.status == b.status and a.parameters == b.parameters and a.run == b.run


@pytest.fixture(scope="module")
def client():
    with cluster.connect(workers=2, threads=1, timeout=120) as c:
        yield c


def test_the_local_cluster_listens_on_loopback_only(client):
    info = client.scheduler_info()
    addresses = [info["address"]] + list(info["workers"]) + [w["nanny"] for w in info["workers"].values()]
    assert len(info["workers"]) == 2 and all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses
    if client.dashboard_link:
        assert client.dashboard_link.startswith("http://127.0.0.1:")


def sweep16():
    base = tf.Scene(particles=2, height=1.46, velocity=0.03, perturb=0.08, seed=4)
    return tf.sweep(base, height=[1.44, 1.46, 1.5, 1.55], velocity=[0.01, 0.02, 0.03, 0.05])


def test_a_sixteen_replica_sweep_with_records_and_events_is_bitwise_one_process(client):
    scenes = sweep16()
    kw = dict(record=("position", "F"), record_every=0.5, collisions=True)
    proto = tf.Protocol(t_end=30.0)
    one = tf.Simulation(scenes, proto, **kw).run()
    lines = []
    many = cluster.run_simulation(tf.Simulation(scenes, proto, **kw), client, task_replicas=3, log=lines.append)
    assert sum(len(e) for e in one.events) > 0  # the comparison covers collision events
    assert_same_bits(one, many)
    assert not lines  # nothing was recomputed
    # the public entry: Simulation.run(client=...) with the task size chosen by cost
    assert_same_bits(one, tf.Simulation(scenes, proto, **kw).run(client=client))


def test_another_integrator_drive_and_tangential_forces_are_bitwise_one_process(client):
    # the first tasks hold only K_t = 0 replicas: they must run the ensemble's kernel (one
    # case only: each new model compiles in three processes; the sweep above is rk4-event)
    integrator, drive = "verlet", "force"
    base = tf.Scene(particles=2, height=1.46, velocity=0.02, drive=drive, force=0.05)
    scenes = [base.replace(kt=kt, perturb=0.05, stream=i) for i, kt in enumerate([0.0] * 4 + [5.0] * 2)]
    kw = dict(integrator=integrator, record=("velocity", "F"), record_every=1.0, collisions=True)
    proto = tf.Protocol(t_end=15.0)
    assert_same_bits(tf.Simulation(scenes, proto, **kw).run(),
                     cluster.run_simulation(tf.Simulation(scenes, proto, **kw), client, task_replicas=2))


def test_concatenated_parts_are_the_whole_ensemble_and_mismatched_parts_are_refused():
    scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), 5, perturb=0.05, seed=2)
    proto, kw = tf.Protocol(t_end=5.0), dict(record=("F",), record_every=0.5)
    whole = tf.Simulation(scenes, proto, **kw).run()
    parts = [tf.Simulation(scenes[a:b], proto, **kw).run() for a, b in ((0, 2), (2, 3), (3, 5))]
    assert_same_bits(whole, tf.Result.concatenate(parts))
    other = tf.Simulation(scenes[:2], tf.Protocol(t_end=6.0), **kw).run()
    with pytest.raises(tf.ParameterError, match="results"):
        tf.Result.concatenate([parts[0], other])
    with pytest.raises(tf.ParameterError, match="results"):
        tf.Result.concatenate([])


def test_tasks_are_contiguous_cover_every_replica_and_follow_the_cost_rule():
    scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), 400, perturb=0.05)
    short = tf.Simulation(scenes, tf.Protocol(t_end=1.0))
    assert cluster.plan_tasks(short, workers=2, threads=2) == [(0, 400)]  # below MIN_TASK_SECONDS: one task
    long = tf.Simulation(scenes, tf.Protocol(t_end=2e5))
    ranges = cluster.plan_tasks(long, workers=2, threads=2)
    assert ranges[0][0] == 0 and ranges[-1][1] == 400
    assert all(b == c for (_, b), (c, _) in zip(ranges, ranges[1:]))
    assert len(ranges) >= cluster.TASKS_PER_THREAD * 2 - 1
    per_task = cluster.replica_seconds(long) * (ranges[0][1] - ranges[0][0])
    assert cluster.min_task_seconds(2) <= per_task * 1.5 and per_task <= cluster.MAX_TASK_SECONDS * 1.5
    # more workers: the scheduler's floor on the task size rises
    assert cluster.min_task_seconds(1000) > cluster.min_task_seconds(10)
    with pytest.raises(tf.ParameterError, match="--task-replicas"):
        cluster.plan_tasks(long, 2, 2, task_replicas=0)


def test_the_paper_runner_uses_the_active_client(client):
    from taifric.paper.cli import Runner
    scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), 6, perturb=0.05, seed=9)
    proto = tf.Protocol(t_end=40.0)
    runner = Runner(total=6 * 8000, progress=False)
    cluster.activate(client, task_replicas=2)
    try:
        res = runner(scenes, proto, record=("F",))
    finally:
        cluster.deactivate()
    assert runner.done == pytest.approx(6 * 8000)  # progress reached the whole-run bar
    assert_same_bits(tf.Simulation(scenes, proto, record=("F",)).run(), res)


def _executing(dask_worker):
    """The indices of the taifric tasks a worker runs now (Dask keys f"{topic}-{index}")."""
    return [int(str(ts.key).rsplit("-", 1)[1]) for ts in dask_worker.state.executing]


def kill_a_worker_mid_run(client, sim, folder):
    """Run ``sim`` on the cluster, checkpointing into ``folder``, and SIGKILL a worker process
    while it runs a task with a checkpoint from the task's first half. Returns (the run's log
    lines, the killed process id, the Result, what the kill was chosen from)."""
    lines, out, started = [], {}, threading.Event()
    sim.writers.append(CustomWriter(lambda p: started.set()))

    def go():
        try:
            out["result"] = cluster.run_simulation(sim, client, task_replicas=1, checkpoint_dir=str(folder),
                                                   checkpoint_every=5000.0, log=lines.append)
        except BaseException as exc:  # pragma: no cover - reported below
            out["error"] = exc

    thread = threading.Thread(target=go)
    thread.start()
    while thread.is_alive() and not started.wait(0.1):
        pass
    assert started.is_set(), out
    # the worker to kill runs a task that has written a checkpoint (not only one that started after
    # another finished: that one is recomputed from the start), and from the task's first half, so that
    # seconds of its work are left (a task's last checkpoint is written at its end, while Dask still
    # lists it as executing)
    files = {i: folder / f"task-{cluster.task_key(sim, a, b)}.npz"
             for i, (a, b) in enumerate(cluster.plan_tasks(sim, 2, 2, task_replicas=1))}

    def early_checkpoint(i):
        try:
            with np.load(files[i]) as f:
                return json.loads(str(f["meta"]))["time"] <= sim.protocol.t_end / 2
        except FileNotFoundError:
            return False

    victim = None
    for _ in range(600):
        executing = client.run(_executing)
        victim = next((w for w, running in executing.items() if any(early_checkpoint(i) for i in running)), None)
        if victim:
            break
        time.sleep(0.05)
    assert victim, "no running task with a checkpoint from its first half"
    pid = client.run(os.getpid)[victim]
    os.kill(pid, signal.SIGKILL)  # the worker process dies with its task mid-run
    thread.join(300)
    assert "error" not in out, out.get("error")
    return lines, pid, out["result"], (executing, victim)


def test_a_worker_killed_mid_run_is_recomputed_from_its_checkpoint_with_the_same_bits(client, tmp_path):
    scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), 4, perturb=0.05, seed=11)
    # 180000 t.u. = 3.6e7 steps, ~6 s a replica with engine v2 (170 ns a step), 2 tasks a worker
    proto = tf.Protocol(t_end=180000.0)
    reference = tf.Simulation(scenes, proto).run()  # here: Taichi compiles on the thread of ti.init only
    # A kill can miss: 3 of ~40 runs, each the first of its process, on a VM loaded by two other jobs,
    # killed a worker whose task with an early checkpoint was nonetheless not recomputed (no line, and
    # the bits right), and a kill can take only a task that started after another ended, before its
    # first checkpoint ("recomputed ... from the start"). A miss is a run where no task resumed from a
    # checkpoint (the scheduler's log of the run's events has no start at a step > 0): then run again,
    # up to 3 runs. A resumed task must be reported. Every run must give the reference's bits.
    tries = []
    for attempt in range(3):
        topics_before = set(client.get_events())
        lines, pid, result, chosen = kill_a_worker_mid_run(client, tf.Simulation(scenes, proto), tmp_path / f"run{attempt}")
        assert_same_bits(reference, result)
        starts = [tuple(msg) for topic, events in client.get_events().items() if topic not in topics_before
                  for _, msg in events if isinstance(msg, (tuple, list)) and tuple(msg[:1]) == ("start",)]
        tries.append((lines, pid, chosen, starts))
        if any(step > 0 for _, _, step, _ in starts):
            break
    assert any("recomputed" in line and str(pid) in line and "from its checkpoint at step" in line
               for line in lines), tries
    print("\n".join(lines))


# ---------------------------------------------------------------------- command line
def taifric(*args, timeout=240, **kw):
    return subprocess.run([sys.executable, "-m", "taifric.cli", *args], cwd=ROOT, env=ENV, capture_output=True,
                          text=True, timeout=timeout, **kw)


SMALL = ["simulate", "--particles", "2", "--height", "1.46", "--velocity", "0.03", "--replicas", "4",
         "--perturb", "0.05", "--seed", "2", "--t-end", "20"]


def error_line(result):
    """The one line a failed command printed (Taichi's start-up line aside), exit status 2."""
    lines = [line for line in result.stderr.strip().splitlines() if not line.startswith("[Taichi]")]
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    return lines[0]


def reference(argv):
    args = build_parser().parse_args(argv)
    return simulation_from_args(args).run()


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def self_signed(folder):
    """A CA and a certificate for 127.0.0.1 signed by it (PEM files)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID
    import ipaddress

    now = datetime.datetime.now(datetime.timezone.utc)

    def cert(subject, key, issuer, issuer_key, ca):
        b = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(key.public_key())
             .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(hours=1))
             .not_valid_after(now + datetime.timedelta(days=1))
             .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
        if not ca:
            b = b.add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
                                                             x509.DNSName("localhost")]), critical=False)
        return b.sign(issuer_key, hashes.SHA256())

    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "taifric test CA")])
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")])
    ca = cert(ca_name, ca_key, ca_name, ca_key, True)
    leaf = cert(name, key, ca_name, ca_key, False)
    files = {}
    for fname, data in (("ca.pem", ca.public_bytes(serialization.Encoding.PEM)),
                        ("cert.pem", leaf.public_bytes(serialization.Encoding.PEM)),
                        ("key.pem", key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                      serialization.NoEncryption()))):
        (folder / fname).write_bytes(data)
        files[fname] = str(folder / fname)
    return files


@contextlib.contextmanager
def dask_cluster(folder, workers=2, tls=None, worker_env=ENV):
    """``dask scheduler`` and ``dask worker`` subprocesses on 127.0.0.1; yields the address."""
    sched_file = folder / "scheduler.json"
    tls_args = ["--tls-ca-file", tls["ca.pem"], "--tls-cert", tls["cert.pem"], "--tls-key", tls["key.pem"]] \
        if tls else []
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sched_file),
                               "--protocol", "tls" if tls else "tcp", *tls_args],
                              cwd=folder, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(600):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(workers):
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nworkers", "1",
                                           "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard", *tls_args],
                                          cwd=folder, env=worker_env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from distributed import Client
        from distributed.security import Security
        sec = Security(tls_ca_file=tls["ca.pem"], tls_client_cert=tls["cert.pem"], tls_client_key=tls["key.pem"],
                       require_encryption=True) if tls else None
        with Client(address, security=sec, timeout=60) as c:
            c.wait_for_workers(workers, timeout=180)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()


def test_scheduler_over_tls_with_dask_command_line_workers_gives_the_same_bits(tmp_path):
    tls = self_signed(tmp_path)
    config = tmp_path / "dask.yaml"
    config.write_text(json.dumps({"distributed": {"comm": {"require-encryption": True, "tls": {
        "ca-file": tls["ca.pem"], "client": {"cert": tls["cert.pem"], "key": tls["key.pem"]}}}}}))
    out = tmp_path / "out.npz"
    with dask_cluster(tmp_path, tls=tls) as address:
        assert address.startswith("tls://127.0.0.1:")
        refused = taifric(*SMALL, "--scheduler", address, "--output", str(out))  # no certificates
        assert "no certificates" in error_line(refused) and not out.exists()
        done = taifric(*SMALL, "--scheduler", address, "--dask-config", str(config), "--task-replicas", "1",
                       "--output", str(out))
    assert done.returncode == 0, done.stderr
    assert_same_bits(reference(SMALL), tf.load(str(out)))


def _default_sigint():
    """SIGINT as a shell gives it: a child inherits an ignored disposition and a blocked mask
    (both survive exec; Python then keeps ignoring the signal). In the whole suite, though not
    alone, the child ran to its end after the SIGINT (exit 0), twice; this rules both out."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def test_an_interrupted_cluster_run_resumes_from_its_checkpoint_dir_with_the_same_bits(tmp_path):
    # long enough (8e6 steps a task) that the run cannot end between its first checkpoint and the
    # signal: at 5000 t.u. engine v2 sometimes finished first (exit 0, a race, not a bug)
    argv = ["simulate", "--replicas", "4", "--perturb", "0.05", "--seed", "5", "--t-end", "40000"]
    ckpt, out = tmp_path / "ckpt", tmp_path / "out.npz"
    run = subprocess.Popen([sys.executable, "-m", "taifric.cli", *argv, "--workers", "2", "--task-replicas", "1",
                            "--checkpoint-dir", str(ckpt), "--checkpoint-every", "1000", "--output", str(out)],
                           cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=_default_sigint)
    for _ in range(2400):
        if ckpt.exists() and any(p.name.startswith("task-") for p in ckpt.iterdir()) or run.poll() is not None:
            break
        time.sleep(0.05)
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    assert f"--resume {ckpt}" in err and not out.exists()
    resumed = taifric("simulate", "--resume", str(ckpt))
    assert resumed.returncode == 0, resumed.stderr
    assert "resume from their checkpoints" in resumed.stderr
    assert_same_bits(reference(argv), tf.load(str(out)))


def test_a_bad_scheduler_address_is_one_line_and_exit_2(tmp_path):
    out = tmp_path / "out.npz"
    r = taifric(*SMALL, "--scheduler", "127.0.0.1:8786", "--output", str(out))
    assert "--scheduler: bad address" in error_line(r) and not out.exists()


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path):
    out = tmp_path / "out.npz"
    r = taifric(*SMALL, "--scheduler", f"tcp://127.0.0.1:{free_port()}", "--connect-timeout", "3",
                "--output", str(out), "--checkpoint-dir", str(tmp_path / "ckpt"))
    assert "cannot reach" in error_line(r) and not out.exists() and not (tmp_path / "ckpt").exists()


def test_a_worker_that_cannot_import_taifric_is_one_line_and_exit_2(tmp_path):
    stub = tmp_path / "stub" / "taifric"
    stub.mkdir(parents=True)
    (stub / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'taifric'\", name='taifric')\n")
    out = tmp_path / "out.npz"
    with dask_cluster(tmp_path, workers=1, worker_env=dict(os.environ, PYTHONPATH=str(stub.parent))) as address:
        r = taifric(*SMALL, "--scheduler", address, "--output", str(out))
    assert "cannot import taifric" in error_line(r) and not out.exists()
