"""One benchmark job in a fresh process (Taichi is initialised once per process).

    python -m taifric.bench.worker NAME 'JSON params'   ->  last stdout line: JSON result

Jobs: peers, throughput, compile, workprecision, special, simd.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
import warnings

import numpy as np

from . import common


def _init(p):
    import taifric as tf
    arch = p.get("arch", "cpu")
    tf.init(arch=arch, threads=p.get("threads") if arch == "cpu" else None, precision=p.get("precision", "f64"))
    return tf


def _sim(tf, n, R, integrator, dt, n_steps, perturb=1e-3, **kw):
    kw.setdefault("chunk_steps", 10 ** 9)  # one kernel call: verlet refreshes dy/dt per call
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tf.Simulation(common.scenes(n, R, perturb), common.protocol_for(n_steps, dt), dt=dt,
                             integrator=integrator, **kw)


class _Kernel:
    """sim.run() timed as its kernel work only: ``advance`` to the end inside the timer,
    the Result (Python-side packing, ~23 µs per replica) built afterwards."""

    def __init__(self, sim):
        self.sim = sim

    def __call__(self):
        self.sim.advance(self.sim.n_steps)
        return self

    def result(self):
        return self.sim.result()


# ---------------------------------------------------------------------------- peers
def _peer_list(p, integ, n):
    """(name, C variant needed or None, availability check, problem kind, fn(problem)) for the
    peers that implement (integrator, N). Problem kinds: "n1" (PeerProblem), "model" (ModelProblem)."""
    from .peers import c_ref, jax_ref, numba_ref, numpy_ref, warp_ref
    from . import proto_kernel
    th = p["threads"]
    peers = []
    if n == 1 and integ in ("rk4", "verlet"):
        peers += [("C -O3", "c", None, "n1", lambda q: c_ref.run(q, th, "c")),
                  ("C -O3 -march=native", "c-native", None, "n1", lambda q: c_ref.run(q, th, "c-native")),
                  ("C SIMD lanes (native)", "c-native", None, "n1",
                   lambda q: c_ref.run(q, th, "c-native", simd=True, simd_width=p.get("simd_width", 8))),
                  ("Numba", None, (numba_ref.available, "numba not installed"), "n1", lambda q: numba_ref.run(q, th)),
                  ("Warp (CPU)", None, (warp_ref.available, "warp-lang not installed"), "n1",
                   lambda q: warp_ref.run(q, th)),
                  ("JAX (jit + vmap)", None, (jax_ref.available, "jax not installed"), "n1",
                   lambda q: jax_ref.run(q, th)),
                  ("taichi register-local prototype", None, None, "n1", lambda q: proto_kernel.run(q)),
                  ("NumPy", None, None, "n1", lambda q: numpy_ref.run(q, th))]
    if integ in c_ref.MODEL_CODES:
        peers.append(("C model (ref_model.c)", "model", None, "model", lambda q: c_ref.run_model(q, th)))
    if p.get("peers"):  # a subset by name (tests)
        peers = [peer for peer in peers if peer[0] in p["peers"]]
    return peers


#: taifric itself in other forms, timed beside the default engine (columns of the peers table)
ENGINE_VARIANTS = ("taifric lanes", "taifric former engine")


def _engine_variants(p, tf, integ, n, R):
    """{variant name: None, or why it does not serve this row} for ENGINE_VARIANTS."""
    from taifric import lanes
    out = {}
    for name in ENGINE_VARIANTS:
        if p.get("peers") is not None and name not in p["peers"]:
            continue
        if name == "taifric lanes":
            why = lanes.unsupported(_sim(tf, n, R, integ, p["dt"], 4).features)
            out[name] = f"lanes do not serve it ({why})" if why else None
        else:
            out[name] = None
    return out


def _engine_variant(make, name):
    """A Simulation from ``make(**kw)`` in one of the forms: "taifric" (the scalar register
    engine, lanes off), or one of ENGINE_VARIANTS."""
    if name == "taifric lanes":
        return make(lanes="on")
    sim = make(lanes="off")
    if name == "taifric former engine":  # kernels_v1, the engine before the register rewrite
        common.use_former_engine(sim)
    return sim


def job_peers(p):
    """taifric and every peer on one scene (N = 1, 2 or 10), same problem, side by side.

    The competitors are interleaved (A B C .. A B C ..) ``repeat`` times and each keeps
    its best wall time and its best CPU time: on a shared machine a process can be
    descheduled for part of a run, and interleaving spreads that over all of them.
    A peer whose compiler or package is missing is reported as skipped, with the reason.
    """
    tf = _init(p)
    from .peers import c_ref, model_problem_from_simulation, problem_from_simulation
    integ, dt, threads = p["integrator"], p["dt"], p["threads"]
    n = p.get("particles", 1)
    repeat = p.get("repeat", 2)
    _sim(tf, n, 1, integ, dt, 4).run()  # compile
    peers = _peer_list(p, integ, n)
    make = {"n1": problem_from_simulation, "model": model_problem_from_simulation}
    rows = []
    for R in p["replicas"]:
        n_steps = common.steps_for(p["budget"], R, n, p["min_steps"])
        sim_factory = lambda ns=n_steps, **kw: _sim(tf, n, R, integ, dt, ns, **kw)
        base = sim_factory()
        row = dict(R=R, N=n, n_steps=base.n_steps)
        tasks = {}
        for name, cvariant, check, kind, fn in peers:
            if check is not None and not check[0]():
                row[name] = dict(skipped=check[1])
                continue
            if cvariant and (c_ref.load_model() if cvariant == "model" else c_ref.load(cvariant)) is None:
                row[name] = dict(skipped=c_ref.last_error)
                continue
            q = make[kind](base)
            if name == "NumPy":
                if R > p["numpy_max_R"]:
                    continue
                q = make[kind](_sim(tf, n, R, integ, dt, common.steps_for(p["numpy_budget"], R, n, 200)))
            tasks[name] = (q, fn)
        variants = _engine_variants(p, tf, integ, n, R)
        for name, why in variants.items():
            if why:
                row[name] = dict(skipped=why)
        variants = [name for name, why in variants.items() if not why]
        best = {name: [math.inf, math.inf, None] for name in ["taifric"] + variants + list(tasks)}
        for k in range(repeat):
            for name in ["taifric"] + variants:
                run = _Kernel(_engine_variant(sim_factory, name))
                if k == 0 and name != "taifric":
                    _Kernel(_engine_variant(lambda **kw: sim_factory(4, **kw), name))()  # compile
                with common.Timer() as t:
                    run()
                res = run.result()
                b = best[name]
                b[0], b[1], b[2] = min(b[0], t.wall), min(b[1], t.cpu), np.asarray(res.F_mean, float)
            for name, (q, fn) in tasks.items():
                if k == 0:
                    fn(q)  # warm: JIT compiles (Numba, Warp, JAX, Taichi), page-in
                if name == "NumPy" and k > 0:
                    continue
                with common.Timer() as t:
                    st = fn(q)
                b = best[name]
                b[0], b[1], b[2] = min(b[0], t.wall), min(b[1], t.cpu), q.F_mean(st)
        F_tf = best["taifric"][2]
        for name, (w, c, F) in best.items():
            q = tasks[name][0] if name in tasks else base
            steps = q.n_steps
            d = dict(ns=w / (R * n * steps) * 1e9, cpu_ns=c / (R * n * steps) * 1e9, cpu=c / w)
            if name == "taifric":
                d["F"] = float(F[0])
            else:
                F_ref = F_tf
                if steps != base.n_steps:  # NumPy: its own (shorter) problem
                    F_ref = np.asarray(_sim(tf, n, R, integ, dt, steps).run().F_mean, float)
                d["dF"] = float(np.max(np.abs(F - F_ref) / np.maximum(np.abs(F_ref), 1e-300)))
            row[name] = d
        rows.append(row)
    return dict(integrator=integ, dt=dt, threads=threads, particles=n, rows=rows)


# ---------------------------------------------------------------------------- throughput
def _thread_ticks():
    """CPU clock ticks (user + system) of every thread of this process (Linux; {} elsewhere)."""
    out = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            out[tid] = int(fields[11]) + int(fields[12])
        except (OSError, IndexError, ValueError):
            pass
    return out


def _split(before, after):
    """(total ticks, ticks of the busiest thread) between two _thread_ticks() snapshots."""
    d = [after[k] - before.get(k, 0) for k in after]
    return sum(d), max(d) if d else 0


def job_throughput(p):
    tf = _init(p)
    integ, dt = p["integrator"], p["dt"]
    out = []
    for n in p["particles"]:
        _sim(tf, n, 1, integ, dt, 4).run()
        for R in p["replicas"]:
            n_steps = common.steps_for(p["budget"], R, n, p["min_steps"])
            sims = [_sim(tf, n, R, integ, dt, n_steps) for _ in range(p.get("repeat", 1))]
            best = None
            for sim in sims:
                before = _thread_ticks()
                run = _Kernel(sim)
                with common.Timer() as t:
                    run()
                res = run.result()
                total, busiest = _split(before, _thread_ticks())
                if best is None or t.wall < best["wall"]:
                    best = dict(wall=t.wall, cpu=t.cpu / t.wall, cpu_time=t.cpu,
                                split=(total / busiest) if busiest else float("nan"))
                best["cpu_time"] = min(best["cpu_time"], t.cpu)
            steps = sims[0].n_steps
            out.append(dict(N=n, R=R, n_steps=steps, wall=best["wall"], cpu=best["cpu"],
                            cpu_time=best["cpu_time"], rate=n * R * steps / best["wall"],
                            cpu_rate=n * R * steps / best["cpu_time"], split=best["split"],
                            ok=sum(s == "ok" for s in res.status)))
    return dict(integrator=integ, dt=dt, threads=p["threads"], rows=out)


# ---------------------------------------------------------------------------- compile time
def job_compile(p):
    t0 = time.perf_counter()
    tf = _init(p)
    t_init = time.perf_counter() - t0
    out = dict(init=t_init, offline_cache=os.environ.get("TI_OFFLINE_CACHE_FILE_PATH", "default"))
    for integ in p["integrators"]:
        n = p.get("particles", 1)
        dt = p["dt"][integ]
        t0 = time.perf_counter()
        _sim(tf, n, 1, integ, dt, 10).run()
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        _sim(tf, n, 1, integ, dt, 10).run()
        second = time.perf_counter() - t0
        out[integ] = dict(first=first, second=second, compile=first - second)
    return out


# ---------------------------------------------------------------------------- work-precision
def job_workprecision(p):
    """For each dt: trajectory (t <= t_traj, every rec) and <F> over [avg_from, t_long]; run times."""
    tf = _init(p)
    integ = p["integrator"]
    rows = []
    sc = tf.Scene(**common.SCENES[1])
    if p.get("bypass_limit"):
        # find the stability limit by running past the engine's refusal (3/4 of its measured limit)
        import taifric.simulation as S
        S.stability_limit = lambda scene, integrator: math.inf
    for dt in p["dts"]:
        row = dict(dt=dt)
        for kind in ("traj", "long"):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    if kind == "traj":
                        sim = tf.Simulation(sc, tf.Protocol(t_end=p["t_traj"]), dt=dt, integrator=integ,
                                            record=("position",), record_every=p["record_every"])
                    else:
                        sim = tf.Simulation(sc, tf.Protocol(t_end=p["t_long"], average_from=p["avg_from"]),
                                            dt=dt, integrator=integ)
                    if kind == "traj" and not rows:
                        tf.Simulation(sc, tf.Protocol(t_end=4 * dt), dt=dt, integrator=integ,
                                      record=("position",), record_every=dt).run()  # compile
                    t0 = time.perf_counter()
                    c0 = time.process_time()
                    res = sim.run()
                    wall = time.perf_counter() - t0
                    cpu = time.process_time() - c0
            except Exception as exc:  # noqa: BLE001 - ParameterError: dt above the engine's limit
                row[kind] = dict(error=f"{type(exc).__name__}: {exc}")
                continue
            status = res.status[0]
            d = dict(wall=wall, cpu=cpu, status=status, steps=sim.n_steps)
            if kind == "traj":
                d["pos"] = np.asarray(res.series["position"][0], float).tolist()
                d["times"] = np.asarray(res.times, float).tolist()
            else:
                d["F"] = float(res.F_mean[0])
                d["V"] = [float(v) for v in np.ravel(res.V[0])]
            row[kind] = d
        rows.append(row)
    return dict(integrator=integ, precision=p.get("precision", "f64"), rows=rows)


# ---------------------------------------------------------------------------- specialisation
def job_special(p):
    """Specialised kernel vs the generic one (tangential spring, rotation, pairs compiled in, set to 0)."""
    tf = _init(p)
    from taifric import kernels
    integ, dt, R = p["integrator"], p["dt"], p["replicas"]
    n_steps = common.steps_for(p["budget"], R, 1, p["min_steps"])
    out = dict(integrator=integ, dt=dt, R=R, threads=p["threads"], n_steps=n_steps)
    feats = None
    for label in ("specialised", "generic"):
        def make():
            nonlocal feats
            sim = _sim(tf, 1, R, integ, dt, n_steps)
            feats = sim.features
            if label == "generic":
                feats = dataclasses.replace(sim.features, tangential=True, tangential_spring=True,
                                            rotation=True, pairs=True)
                sim._advance = kernels.build(feats)["advance"]
            return sim
        t0 = time.perf_counter()
        s = make()
        s.advance(2)
        compile_s = time.perf_counter() - t0
        sims = [make() for _ in range(p.get("repeat", 2))]
        it = iter(sims)
        cpu_t = []
        wall, cpu, run = common.best_of(lambda: _Kernel(next(it))(), len(sims), cpu_t)
        res = run.result()
        out[label] = dict(ns=wall / (R * sims[0].n_steps) * 1e9, cpu_ns=cpu_t[0] / (R * sims[0].n_steps) * 1e9, F=[float(f) for f in res.F_mean],
                          compile=compile_s, features=str(feats))
    return out


# ---------------------------------------------------------------------------- SIMD experiment
def job_simd(p):
    """C scalar vs C lane groups of several widths, N = 1 scene, one thread."""
    tf = _init(p)
    from .peers import c_ref, problem_from_simulation
    out = dict(integrator=p["integrator"], dt=p["dt"], rows=[])
    if c_ref.load("c-native") is None:
        out["skipped"] = c_ref.last_error
        return out
    for R in p["replicas"]:
        n_steps = common.steps_for(p["budget"], R, 1, p["min_steps"])
        sim = _sim(tf, 1, R, p["integrator"], p["dt"], n_steps)
        prob = problem_from_simulation(sim)
        F_tf = np.asarray(sim.run().F_mean, float)
        row = dict(R=R)
        cases = [("scalar -O3", dict(variant="c")), ("scalar native", dict(variant="c-native"))]
        cases += [(f"lanes {w}", dict(variant="c-native", simd=True, simd_width=w)) for w in p["widths"]]
        for name, kw in cases:
            c_ref.run(prob, 1, **kw)
            cpu_t = []
            wall, cpu, st = common.best_of(lambda: c_ref.run(prob, p["threads"], **kw), 3, cpu_t)
            F = prob.F_mean(st)
            row[name] = dict(ns=wall / (R * prob.n_steps) * 1e9, cpu_ns=cpu_t[0] / (R * prob.n_steps) * 1e9,
                             dF=float(np.max(np.abs(F - F_tf) / np.abs(F_tf))))
        out["rows"].append(row)
    return out


# ---------------------------------------------------------------------------- Taichi lanes
def job_lanes(p):
    """Replicas in lanes in Taichi (taifric/bench/proto_kernel.build_lanes) against C and the engine.

    Taichi is initialised here directly, so that ``real_matrix_scalarize`` can be chosen
    (taifric.init does not expose it); taifric's runtime is told it is initialised.
    """
    import taichi as ti
    import taifric as tf
    from taifric import runtime
    ti.init(arch=ti.cpu, default_fp=ti.f64, cpu_max_num_threads=p["threads"], log_level=ti.WARN,
            real_matrix_scalarize=p["scalarize"])
    runtime._state.update(initialised=True, arch="cpu", precision="f64", threads=p["threads"])
    from . import proto_kernel
    from .peers import c_ref, problem_from_simulation
    rows = []
    for integ in p["integrators"]:
        dt = p["dt"][integ]
        for R in p["replicas"]:
            n_steps = common.steps_for(p["budget"], R, 1, p["min_steps"])
            mk = lambda: _sim(tf, 1, R, integ, dt, n_steps)
            prob = problem_from_simulation(mk())
            cases = [("taifric engine", None)]
            if c_ref.load("c") is not None:
                cases += [("C -O3 scalar", lambda: c_ref.run(prob, p["threads"], "c")),
                          ("C lanes 8 (native)", lambda: c_ref.run(prob, p["threads"], "c-native", simd=True))]
            cases += [("Taichi registers", lambda: proto_kernel.run(prob))]
            cases += [(f"Taichi lanes {w}", (lambda w=w: proto_kernel.run_lanes(prob, w))) for w in p["widths"]]
            err = {}
            for name, fn in cases:
                try:
                    mk().advance(2) if fn is None else fn()
                except Exception as exc:  # noqa: BLE001 - report, go on
                    err[name] = f"{type(exc).__name__}: {str(exc)[:120]}"
            best, F = _best_of([c for c in cases if c[0] not in err], mk, prob, p.get("repeat", 3),
                               cpu_clock=p["threads"] == 1)
            for name, _ in cases:
                if name in err:
                    rows.append(dict(integrator=integ, R=R, case=name, error=err[name]))
                    continue
                ref = F.get("taifric engine", F.get("C -O3 scalar"))
                rows.append(dict(integrator=integ, R=R, case=name, ns=best[name] / (R * prob.n_steps) * 1e9,
                                 dF=float(np.max(np.abs(F[name] - ref) / np.abs(ref)))))
    return dict(scalarize=p["scalarize"], threads=p["threads"], rows=rows)


# ---------------------------------------------------------------------------- anatomy
def _best_of(cases, mk, prob, repeat, cpu_clock):
    """Time the cases interleaved (engine when fn is None: a fresh Simulation each time).

    Returns ({name: best time}, {name: <F> per replica}); CPU time or wall time.
    """
    best, F = {}, {}
    for _ in range(repeat):
        for name, fn in cases:
            run = _Kernel(mk()) if fn is None else None
            with common.Timer() as t:
                if fn is None:
                    run()
                else:
                    st = fn()
            best[name] = min(best.get(name, math.inf), t.cpu if cpu_clock else t.wall)
            F[name] = np.asarray(run.result().F_mean, float) if fn is None else prob.F_mean(st)
    return best, F


def job_anatomy(p):
    """Where the engine's time goes: the register prototype with one engine trait added at a time."""
    tf = _init(p)
    from . import proto_kernel
    from .peers import problem_from_simulation
    R, out = p["replicas"], []
    for integ in p["integrators"]:
        dt = p["dt"][integ]
        n_steps = common.steps_for(p["budget"], R, 1, p["min_steps"])
        mk = lambda: _sim(tf, 1, R, integ, dt, n_steps)
        prob = problem_from_simulation(mk())
        mk().advance(2)
        cases = [("prototype: state in registers, wall by floor()", lambda: proto_kernel.run(prob)),
                 ("+ a per-step contact-flag pass (the engine's before 701f562)",
                  lambda: proto_kernel.run(prob, sync=True)),
                 ("+ the cell-table wall lookup (the engine's before e8ca351; irregular walls)",
                  lambda: proto_kernel.run(prob, table=True))]
        if integ == "rk4":
            cases.append(("state in ndarray slots (as the engine), wall by floor()",
                          lambda: proto_kernel.run_slots(prob)))
        cases.append(("taifric engine", None))
        for _, fn in cases:
            if fn is not None:
                fn()
        best, F = _best_of(cases, mk, prob, p.get("repeat", 3), cpu_clock=True)
        F_tf = F["taifric engine"]
        for name, _ in cases:
            out.append(dict(integrator=integ, case=name, cpu_ns=best[name] / (R * prob.n_steps) * 1e9,
                            dF=float(np.max(np.abs(F[name] - F_tf) / np.abs(F_tf)))))
    return dict(replicas=R, rows=out)


# ---------------------------------------------------------------------------- reference check
def job_refcheck(p):
    """<F> of the N = 1 scene (h = 1.64, v = 0.02, docs/MODEL.md's start) over [avg_from, t_long] in C
    at each (integrator, dt) of ``runs``, all three schemes in ref_model.c (the whole model, the
    same contact rule as taifric: plain verlet and rk4 at fixed steps, rk4-event with event
    location), with the CPU time of each run. An independent check of the rk4-event reference
    at tiny dt, and the C series of the work-precision diagram. Needs no taifric Simulation."""
    from .peers import c_ref
    from .peers.scene import ModelProblem
    if c_ref.load_model("c") is None:
        return dict(skipped=c_ref.last_error, rows=[])
    sc = common.SCENES[1]
    h, v = sc["height"], sc["velocity"]
    rows = []
    for integ, dt in p["runs"]:
        n_steps, n_window = int(round(p["t_long"] / dt)), int(round(p["avg_from"] / dt))
        prob = ModelProblem(integ, np.array([[[1.05, h / 2]]]), np.array([[[-0.05, -0.05]]]), dt,
                            n_steps, n_window, h, v, 1.0)
        with common.Timer() as t:
            st = c_ref.run_model(prob, 1, "c")
        F = float(prob.F_mean(st)[0])
        rows.append(dict(integrator=integ, dt=dt, F=F, wall=t.wall, cpu=t.cpu,
                         status="ok" if math.isfinite(F) and abs(F) < 1e12 else "unstable"))
    return dict(rows=rows)


# ---------------------------------------------------------------------------- CUDA throughput
def job_cuda_throughput(p):
    """Throughput on ``arch`` (cuda or cpu) for each N and R, and <F> of the first ``check``
    replicas (their starts are those of ``tf.replicate``; the rest of the ensemble repeats the
    unperturbed scene, so building a 1e6-replica ensemble costs one Scene, not 1e6).
    R is skipped when building its Simulation would take longer than ``max_setup`` seconds
    (projected from the previous R: packing is Python work per replica)."""
    tf = _init(p)
    integ, check = p["integrator"], p["check"]
    out = []
    for n in p["particles"]:
        base = tf.Scene(**common.SCENES[n])
        head = tf.replicate(base.replace(perturb=1e-3, seed=5), check)
        dt = p["dt"][str(n)]
        n_steps = p["steps"][str(n)]
        setup_per_replica = 0.0
        for R in p["replicas"]:
            R = int(R)
            if setup_per_replica * R > p.get("max_setup", math.inf):
                out.append(dict(N=n, R=R, skipped=f"building the ensemble would take ~{setup_per_replica * R:.0f} s "
                                                  f"(Simulation packing, {setup_per_replica * 1e3:.2f} ms per replica)"))
                continue
            scenes = head + [base] * max(0, R - check) if R >= check else head[:R]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                make = lambda: tf.Simulation(scenes, common.protocol_for(n_steps, dt), dt=dt, integrator=integ,
                                             chunk_steps=10 ** 9)
                sim = make()
                setup = time.perf_counter() - t0
            setup_per_replica = setup / R
            if not out or out[-1].get("N") != n:
                tf.Simulation(scenes[:1], common.protocol_for(4, dt), dt=dt, integrator=integ).run()  # compile
            best = math.inf
            res = None
            for k in range(p.get("repeat", 1) if R <= 1000 else 1):  # a new ensemble each repeat: setup
                run = _Kernel(sim if k == 0 else make())
                with common.Timer() as t:
                    run()
                best = min(best, t.wall)
                res = run.result()
            out.append(dict(N=n, R=R, n_steps=sim.n_steps, dt=dt, wall=best, setup=setup,
                            rate=n * R * sim.n_steps / best, F=[float(f) for f in res.F_mean[:check]],
                            ok=int(sum(s == "ok" for s in res.status))))
    return dict(arch=p.get("arch", "cpu"), integrator=integ, rows=out)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    name, params = argv[0], json.loads(argv[1])
    result = globals()["job_" + name](params)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
