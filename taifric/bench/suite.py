"""The benchmark suite: work-precision, throughput, compile time, peers, SIMD, specialisation.

Every section runs its measurements in fresh worker processes (``taifric.bench.worker``:
one ``ti.init`` per process, so 1 and 2 threads and float32 each get their own) and
returns (markdown, data). ``run_all`` writes ``RESULTS.md``, ``results.json`` and the plots.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
import time

import numpy as np

from ..bench_cli import SECTIONS  # one list of sections for the CLI and the suite
from . import common, startup

INTEGRATORS = ("verlet", "rk4", "rk4-event")
#: the engine's defaults for N = 1 (taifric.integrators.DEFAULT_DT)
ENGINE_DT = {"rk4-event": 5e-3, "rk4": 5e-4, "verlet": 2.5e-4}
#: dt grid: 0.04 / 2^k, so every dt divides the record interval 0.04 and the stage times
GRID_TOP = 0.04
#: accuracy targets for the recommendation
TOL_F = 1e-4       # relative error of <F>
TOL_TRAJ = 1e-3    # max position error over t <= 20 (units of the wall period)


def log(msg):
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _threads_list(quick):
    return [1, 2] if (os.cpu_count() or 1) >= 2 else [1]


# ============================================================================ work-precision
def grid_dts(smallest):
    out, k = [], 1
    while GRID_TOP / 2 ** k >= smallest * 0.999:
        out.append(GRID_TOP / 2 ** k)
        k += 1
    return out


def work_precision(quick=False):
    if quick:
        t_traj, t_long, avg_from = 4.0, 20.0, 10.0
        dts = {i: [0.01, 0.005, 0.0025] for i in INTEGRATORS}
        ref_dts = [0.04 / 2 ** 7, 0.04 / 2 ** 8]
        precisions = ["f64", "f32"]
    else:
        t_traj, t_long, avg_from = 20.0, 250.0, 50.0
        # 0.04 / k: every dt divides the record interval and the stage times; the odd k
        # probe the stability limit between the powers of two
        near = [GRID_TOP / k for k in (1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 16)]
        dts = {i: sorted(set(near + grid_dts(ENGINE_DT[i] / 16)), reverse=True) for i in INTEGRATORS}
        # finer than this, the reference drifts with the round-off of ~10^7 accumulated steps
        # (measured: dt 2e-5 vs 1e-5 differ by 2.5e-7 in <F>, dt 3e-4 ... 8e-5 agree to 3e-8)
        ref_dts = [0.04 / 2 ** 9, 0.04 / 2 ** 10]
        precisions = ["f64", "f32"]
    base = dict(t_traj=t_traj, t_long=t_long, avg_from=avg_from, record_every=0.04, threads=1,
                bypass_limit=True)
    log(f"work-precision reference: rk4-event dt = {ref_dts}")
    ref = common.run_job("workprecision", dict(base, integrator="rk4-event", dts=ref_dts, precision="f64"))
    fine, coarse = ref["rows"][-1], ref["rows"][-2]
    pos_ref = np.array(fine["traj"]["pos"])
    F_ref = fine["long"]["F"]
    ref_check = dict(dt_fine=fine["dt"], dt_coarse=coarse["dt"], F_fine=F_ref, F_coarse=coarse["long"]["F"],
                     dF=abs(coarse["long"]["F"] - F_ref) / abs(F_ref),
                     dtraj=float(np.max(np.linalg.norm((np.array(coarse["traj"]["pos"]) - pos_ref)
                                                       .reshape(len(pos_ref), -1, 2), axis=-1))),
                     V=fine["long"]["V"], wall_s=fine["long"]["wall"])
    log(f"reference <F> = {F_ref:.12g}; dt-independence: rel {ref_check['dF']:.2e}, traj {ref_check['dtraj']:.2e}")
    runs = [("verlet", 0.04 / 2 ** 9), ("rk4", 0.04 / 2 ** 9)] if quick else \
        [("verlet", 0.04 / 2 ** 12), ("verlet", 0.04 / 2 ** 15), ("rk4", 0.04 / 2 ** 13)]
    log(f"independent check of the reference: plain schemes in C at {runs}")
    chk = common.run_job("refcheck", dict(threads=1, t_long=t_long, avg_from=avg_from, runs=runs))
    for r in chk["rows"]:
        r["err_F"] = abs(r["F"] - F_ref) / abs(F_ref)
    ref_check["independent"] = chk
    # float64 sweeps of the plain schemes go down to where the C peers go (the cost table asks
    # each method for the dt that reaches 1e-6, and the plain schemes converge slowly)
    deep = {"verlet": 12 if quick else 15, "rk4": 11 if quick else 13}
    deep_dts = {i: sorted(set(dts[i] + [GRID_TOP / 2 ** k for k in range(1, deep[i] + 1)]), reverse=True)
                for i in deep}
    series = []
    for prec in precisions:
        for integ in INTEGRATORS:
            sweep = deep_dts[integ] if prec == "f64" and integ in deep_dts else dts[integ]
            log(f"work-precision {integ} {prec}: {len(sweep)} time steps")
            res = common.run_job("workprecision", dict(base, integrator=integ, dts=sweep, precision=prec))
            for row in res["rows"]:
                pt = dict(integrator=integ, precision=prec, dt=row["dt"])
                tr, lg = row.get("traj", {}), row.get("long", {})
                if "error" in tr or "error" in lg:
                    pt["status"] = "refused: " + (tr.get("error") or lg.get("error")).split(":", 1)[-1].strip()[:80]
                    series.append(pt)
                    continue
                pt["status"] = lg["status"] if lg["status"] != "ok" else tr["status"]
                # run time = CPU time of the one-thread run (a shared machine's descheduling excluded)
                pt["wall_long"], pt["wall_traj"] = lg["cpu"], tr["cpu"]
                pt["real_long"] = lg["wall"]
                pt["steps_long"] = lg["steps"]
                if pt["status"] == "ok":
                    pos = np.array(tr["pos"])
                    m = min(len(pos), len(pos_ref))
                    err = np.linalg.norm((pos[:m] - pos_ref[:m]).reshape(m, -1, 2), axis=-1)
                    pt["err_traj"] = float(np.max(err))
                    pt["err_F"] = abs(lg["F"] - F_ref) / abs(F_ref)
                    pt["F"] = lg["F"]
                    pt["V"] = lg["V"]
                series.append(pt)
    # the C peers (ref_model.c) on the same grids: plain verlet and rk4 at fixed steps down to
    # the dt where they converge, rk4-event on the engine's grid; <F> only (CPU time of the long run)
    c_runs = [(i, dt) for i in ("verlet", "rk4") for dt in deep_dts[i]]
    c_runs += [("rk4-event", dt) for dt in dts["rk4-event"]]
    log(f"work-precision C peers: {len(c_runs)} runs")
    c_series = []
    for r in common.run_job("refcheck", dict(threads=1, t_long=t_long, avg_from=avg_from, runs=c_runs))["rows"]:
        pt = dict(method=f"C {r['integrator']}", dt=r["dt"], status=r["status"], cpu=r["cpu"])
        if r["status"] == "ok":
            pt["err_F"] = abs(r["F"] - F_ref) / abs(F_ref)
        c_series.append(pt)
    rec = recommend(series)
    cost = cost_to_accuracy(series, c_series, t_long)
    md = (wp_markdown(series, ref_check, rec, t_traj, t_long, avg_from)
          + cost_markdown(cost, ref_check, t_long, avg_from, deep))
    return md, dict(points=series, c_points=c_series, cost=cost, reference=ref_check, recommendation=rec,
                    horizon=dict(t_traj=t_traj, t_long=t_long, avg_from=avg_from))


#: the accuracy levels of the cost table (relative <F> error)
COST_LEVELS = (1e-3, 1e-4, 1e-5, 1e-6)


def cost_to_accuracy(series, c_series, t_long):
    """Per method and level: the CPU time per simulated t.u. of the largest dt whose <F> error is
    <= level there and at every smaller dt of the sweep (a safe region, not a lucky point)."""
    methods = {}
    for p in series:
        if p["precision"] == "f64":
            methods.setdefault(f"taifric {p['integrator']}", []).append(
                dict(dt=p["dt"], ok=p.get("status") == "ok", err=p.get("err_F"), cpu=p.get("wall_long")))
    for p in c_series:
        methods.setdefault(p["method"], []).append(dict(dt=p["dt"], ok=p["status"] == "ok", err=p.get("err_F"),
                                                        cpu=p["cpu"]))
    out = {}
    for name, pts in methods.items():
        pts = sorted(pts, key=lambda q: q["dt"])
        row = {}
        for level in COST_LEVELS:
            safe = None
            for q in pts:
                if q["ok"] and q["err"] <= level:
                    safe = q
                else:
                    break
            row[str(level)] = None if safe is None else dict(dt=safe["dt"], cpu_per_tu=safe["cpu"] / t_long,
                                                             err=safe["err"])
        ok = [q for q in pts if q["ok"]]
        row["best"] = min(ok, key=lambda q: q["err"]) if ok else None
        row["finest"] = pts[0]["dt"] if pts else None
        out[name] = row
    return out


def cost_markdown(cost, ref, t_long, avg_from, deep):
    rows = []
    for name, row in cost.items():
        cells = [name]
        for level in COST_LEVELS:
            d = row[str(level)]
            if d is None:
                b = row["best"]
                cells.append(f"not reached (best {b['err']:.0e} at dt {b['dt']:.3g})" if b else "not reached")
            else:
                cells.append(f"{d['cpu_per_tu'] * 1e3:.3g} ms (dt {d['dt']:.3g})")
        rows.append(cells)
    indep = "; ".join(f"C {r['integrator']} at dt = {r['dt']:.3g}: {r['err_F']:.1e}"
                      for r in ref["independent"].get("rows", []))
    return "\n".join(["### What accuracy costs, per method", "",
                       "CPU time per simulated time unit (one replica, N = 1, one thread, kernels compiled) to reach "
                       f"a relative <F> error <= 1e-3 ... 1e-6 over [{avg_from:g}, {t_long:g}], at the largest dt of "
                       "the sweep that meets the level and at which every smaller dt meets it too (a safe region, "
                       "not a lucky point: the plain schemes' error is erratic, O(dt) at each contact onset and "
                       "end). Error against the converged reference above: taifric rk4-event, float64, dt = "
                       f"{ref['dt_fine']:.3g}, which differs from its run at dt = {ref['dt_coarse']:.3g} by "
                       f"{ref['dF']:.1e} (relative), 50x below the finest level; the C plain schemes at tiny dt, an "
                       f"independent check, approach it ({indep or 'not run'}). taifric: the engine's integrators "
                       "(float64 rows of the table above); C: ref_model.c, the same model and contact rule, "
                       "plain verlet and rk4 at fixed steps and the event-located rk4. The plain schemes (both "
                       f"codes) are swept down to dt = 0.04/2^{deep['verlet']} (verlet) and 0.04/2^{deep['rk4']} "
                       "(rk4), rk4-event on the engine's grid. 'not reached': no safe dt in the sweep (the best "
                       "error seen and its dt in brackets).", "",
                       common.table(["method"] + [f"<F> error <= {lv:g}" for lv in COST_LEVELS], rows), ""])


MARGIN = 4.0  # the recommended dt meets the targets with this factor to spare


def _passes(p, margin=1.0):
    return p.get("status") == "ok" and p["err_F"] * margin <= TOL_F and p["err_traj"] * margin <= TOL_TRAJ


def recommend(series):
    """Per integrator: the largest dt that meets both targets with a factor MARGIN to spare,
    and so does every smaller dt of the sweep (a safe region, not a lucky point)."""
    per = {}
    for integ in INTEGRATORS:
        pts = sorted([p for p in series if p["integrator"] == integ and p["precision"] == "f64"],
                     key=lambda p: p["dt"])
        safe = None
        for p in pts:
            if _passes(p, MARGIN):
                safe = p
            else:
                break
        if safe is not None:
            per[integ] = safe
    best = min(per.values(), key=lambda p: p["wall_long"]) if per else None
    stable = {}
    for p in series:
        if p["precision"] == "f64" and p.get("status") == "ok":
            stable[p["integrator"]] = max(stable.get(p["integrator"], 0), p["dt"])
    return dict(best=best, per_integrator=per, largest_stable_dt=stable, tol_F=TOL_F, tol_traj=TOL_TRAJ)


def wp_markdown(series, ref, rec, t_traj, t_long, avg_from):
    rows = []
    for p in series:
        if p.get("status") != "ok":
            rows.append([p["integrator"], p["precision"], f"{p['dt']:.4g}", p.get("status", "?"), "", "", ""])
            continue
        rows.append([p["integrator"], p["precision"], f"{p['dt']:.4g}", f"{p['err_traj']:.2e}",
                     f"{p['err_F']:.2e}", f"{p['wall_long']:.3g}", f"{p['F']:.10g}"])
    lines = ["## Work-precision", "",
             f"N = 1, h = 1.64, v = 0.02. Trajectory error: max |r - r_ref| over t <= {t_traj:g} "
             f"(sampled every 0.04); <F> error: relative, window [{avg_from:g}, {t_long:g}] "
             f"= {(t_long - avg_from) * 0.02:g} wall periods (1/v = 50). Run time: the long run, "
             "one replica, one thread, CPU seconds (kernels compiled).", "",
             f"Reference: rk4-event, float64, dt = {ref['dt_fine']:.4g}: <F> = {ref['F_fine']:.12g}, "
             f"V = {ref['V']} (V = 0: lower-wall trap, V = v: upper-wall trap). "
             f"dt-independence: against dt = {ref['dt_coarse']:.4g} the <F> differs by "
             f"{ref['dF']:.1e} (relative) and the trajectory by {ref['dtraj']:.1e}.", "",
             "Independent check (the C peer, plain schemes, no event location, far below the sweep): " +
             ("; ".join(f"{r['integrator']} dt = {r['dt']:.3g}: <F> = {r['F']:.12g} (rel. {r['err_F']:.1e})"
                        for r in ref["independent"]["rows"]) or ref["independent"].get("skipped", "")) +
             ". The plain schemes converge to the same <F>, but slowly and erratically (O(dt) at each "
             "contact onset and end).", "",
             common.table(["integrator", "precision", "dt", "traj error", "<F> rel. error", "run time (s)", "<F>"],
                          rows), "",
             "![work-precision](work_precision.png)", ""]
    b = rec["best"]
    lines += ["### Recommendation", ""]
    lines.append(f"Targets: <F> relative error <= {rec['tol_F']:g} and trajectory error <= {rec['tol_traj']:g} "
                 f"at float64, met with a factor {MARGIN:g} to spare at that dt and at every smaller dt of "
                 "the sweep; the cheapest long run wins.")
    for integ, p in sorted(rec["per_integrator"].items(), key=lambda kv: kv[1]["wall_long"]):
        lines.append(f"- {integ}: largest safe dt = {p['dt']:.4g} "
                     f"(traj {p['err_traj']:.1e}, <F> {p['err_F']:.1e}, {p['wall_long']:.3g} s); "
                     f"largest stable grid dt {rec['largest_stable_dt'].get(integ, float('nan')):.4g}")
    for integ in INTEGRATORS:
        if integ not in rec["per_integrator"]:
            lines.append(f"- {integ}: no safe dt in the sweep (largest stable grid dt "
                         f"{rec['largest_stable_dt'].get(integ, float('nan')):.4g})")
    if b:
        lines.append(f"\n**Default: {b['integrator']} at dt = {b['dt']:.4g}** "
                     f"({b['wall_long']:.3g} s for the long run).")
    else:
        lines.append("\nNo point met both targets.")
    lines.append("")
    return "\n".join(lines)


def plot_work_precision(data, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    colors = {"verlet": "tab:blue", "rk4": "tab:orange", "rk4-event": "tab:green"}
    for integ in INTEGRATORS:
        for prec, style in (("f64", "-o"), ("f32", "--s")):
            pts = [p for p in data["points"] if p["integrator"] == integ and p["precision"] == prec
                   and p.get("status") == "ok"]
            if not pts:
                continue
            dt = np.array([p["dt"] for p in pts])
            wall = np.array([p["wall_long"] for p in pts])
            for row, key in ((0, "err_traj"), (1, "err_F")):
                e = np.maximum([p[key] for p in pts], 1e-17)
                axes[row, 0].loglog(wall, e, style, color=colors[integ], label=f"{integ} {prec}", ms=4)
                axes[row, 1].loglog(dt, e, style, color=colors[integ], label=f"{integ} {prec}", ms=4)
                if prec == "f64" and integ == "rk4-event":
                    for x, y, d in zip(wall, e, dt):
                        axes[row, 0].annotate(f"{d:.2g}", (x, y), fontsize=6, xytext=(2, 2),
                                              textcoords="offset points")
    c_colors = {"C verlet": "tab:blue", "C rk4": "tab:orange", "C rk4-event": "tab:green"}
    for method, color in c_colors.items():
        pts = [p for p in data.get("c_points", []) if p["method"] == method and p["status"] == "ok"]
        if pts:
            e = np.maximum([p["err_F"] for p in pts], 1e-17)
            label = f"{method} (ref_model.c)"
            axes[1, 0].loglog([p["cpu"] for p in pts], e, ":^", color=color, label=label, ms=4, alpha=0.7)
            axes[1, 1].loglog([p["dt"] for p in pts], e, ":^", color=color, label=label, ms=4, alpha=0.7)
    h = data["horizon"]
    axes[0, 0].set_ylabel(f"trajectory error, t <= {h['t_traj']:g}")
    axes[1, 0].set_ylabel(f"<F> relative error, [{h['avg_from']:g}, {h['t_long']:g}]")
    for ax in axes[:, 0]:
        ax.set_xlabel("run time of the long run (CPU s, 1 thread)")
    for ax in axes[:, 1]:
        ax.set_xlabel("dt")
    axes[0, 0].axhline(TOL_TRAJ, color="grey", lw=0.8, ls=":")
    axes[0, 1].axhline(TOL_TRAJ, color="grey", lw=0.8, ls=":")
    axes[1, 0].axhline(TOL_F, color="grey", lw=0.8, ls=":")
    axes[1, 1].axhline(TOL_F, color="grey", lw=0.8, ls=":")
    for ax in axes.flat:
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 1].legend(fontsize=7)
    axes[1, 1].legend(fontsize=7)
    fig.suptitle("taifric work-precision: N = 1, h = 1.64, v = 0.02 (reference: rk4-event f64, small dt)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "work_precision.png"), dpi=72)
    plt.close(fig)


# ============================================================================ throughput
def throughput(quick=False, integrator="rk4-event", dt=None):
    dt = dt or ENGINE_DT[integrator]
    p = dict(integrator=integrator, dt=dt,
             particles=[1, 2] if quick else [1, 2, 10],
             replicas=[1, 8, 64] if quick else [1, 4, 16, 64, 256, 1024, 4096],
             budget=3e4 if quick else 1e6, min_steps=50 if quick else 200, repeat=1 if quick else 2)
    res = {}
    for th in _threads_list(quick):
        log(f"throughput {integrator} dt={dt}, {th} thread(s)")
        res[th] = common.run_job("throughput", dict(p, threads=th))
    rows = []
    for r1 in res[1]["rows"]:
        row = [r1["N"], r1["R"], f"{r1['cpu_rate'] / 1e6:.3g}", f"{r1['rate'] / 1e6:.3g}", f"{r1['cpu']:.2f}"]
        if 2 in res:
            r2 = next(r for r in res[2]["rows"] if r["N"] == r1["N"] and r["R"] == r1["R"])
            row += [f"{r2['rate'] / 1e6:.3g}", f"{r2['cpu']:.2f}", f"{r2['rate'] / r1['rate']:.2f}"]
        rows.append(row)
    head = ["N", "replicas", "M particle-steps per CPU-second", "1 thread: M particle-steps/s (wall)", "cpu/wall",
            "2 threads: M particle-steps/s (wall)", "cpu/wall", "2 vs 1 (wall)"]
    md = "\n".join(["## Throughput", "",
                    f"{integrator}, dt = {dt:g}, kernels compiled before timing, `Simulation.advance` timed (Result "
                    "packing excluded); best of the runs per point; "
                    "cpu/wall = process CPU time over wall time (how many cores the process got: "
                    "below 1 on one thread means the shared machine gave it part of a core, and the wall "
                    "rates are then low by that factor). Per CPU-second: the single-thread rate per core.", "",
                    common.table(head[:len(rows[0])], rows), "", "![throughput](throughput.png)", ""])
    return md, dict(integrator=integrator, dt=dt, by_threads={str(k): v for k, v in res.items()})


def plot_throughput(data, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
    for th, res in data["by_threads"].items():
        for k, n in enumerate(sorted({r["N"] for r in res["rows"]})):
            rows = [r for r in res["rows"] if r["N"] == n]
            ax.loglog([r["R"] for r in rows], [r["rate"] for r in rows], ("-o" if th == "1" else "--s"),
                      color=colors[k % 4], label=f"N = {n}, {th} thread(s) (wall)")
            if th == "1" and "cpu_rate" in rows[0]:
                ax.loglog([r["R"] for r in rows], [r["cpu_rate"] for r in rows], ":", color=colors[k % 4],
                          label=f"N = {n}, per CPU-second")
    ax.set_xlabel("replicas")
    ax.set_ylabel("particle-steps / s")
    ax.set_title(f"taifric throughput ({data['integrator']}, dt = {data['dt']:g})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "throughput.png"), dpi=110)
    plt.close(fig)


# ============================================================================ thread scaling
def scaling(quick=False, integrator="rk4-event", dt=None):
    """1 vs 2 threads, alternating fresh processes; each keeps its best wall time.

    On a shared machine a 2-thread run only scales when the other core is free during it:
    alternating several rounds and keeping the best of each makes that likely."""
    dt = dt or ENGINE_DT[integrator]
    rounds = 1 if quick else 4
    Ns = [1] if quick else [1, 2, 10]
    Rs = [8] if quick else [8, 64, 512]
    # 4e6 particle-steps a run (about 1 s on one thread): shorter runs (4e5 before) measured the
    # launch and the thread pool's wake-up as much as the stepping (R = 512 ran 781 steps)
    p = dict(integrator=integrator, dt=dt, particles=Ns, replicas=Rs, budget=2e4 if quick else 4e6,
             min_steps=50 if quick else 200, repeat=1)
    best = {}
    for k in range(rounds):
        for th in _threads_list(quick):
            log(f"scaling round {k + 1}/{rounds}, {th} thread(s)")
            for row in common.run_job("throughput", dict(p, threads=th))["rows"]:
                key = (th, row["N"], row["R"])
                if key not in best or row["rate"] > best[key]["rate"]:
                    best[key] = row
    rows = []
    for n in Ns:
        for R in Rs:
            a, b = best.get((1, n, R)), best.get((2, n, R))
            if a is None or b is None:
                continue
            rows.append([n, R, f"{a['rate'] / 1e6:.3g}", f"{b['rate'] / 1e6:.3g}", f"{b['rate'] / a['rate']:.2f}",
                         f"{b['cpu']:.2f}", f"{b['split']:.2f}"])
    md = "\n".join(["## Thread scaling", "",
                    f"{integrator}, dt = {dt:g}: 1 and 2 threads in alternating fresh processes, {rounds} round(s), "
                    "best wall-clock rate of each. cpu/wall of the best 2-thread run: 2.0 when both cores "
                    "worked for the whole run; less means the other core was busy with someone else's work, "
                    "and the ratio is then a lower bound. Work split: the 2-thread run's total CPU time over its "
                    "busiest thread's (from /proc/self/task): 2.00 when the replicas were shared evenly "
                    "between the two threads: the speed-up two free cores would give if the threads did not slow "
                    "each other (shared cache, clock), measured independently of the machine's other tenants.", "",
                    common.table(["N", "replicas", "1 thread M particle-steps/s", "2 threads M particle-steps/s",
                                  "2 vs 1 (wall)", "cpu/wall (2 threads)", "work split (2 threads)"], rows), ""])
    return md, {f"{k[0]}-{k[1]}-{k[2]}": v for k, v in best.items()}


# ============================================================================ compile time
def compile_time(quick=False):
    integs = list(INTEGRATORS)
    tmp = tempfile.mkdtemp(prefix="taifric-ticache-")
    out = {}
    for label in ("cold", "warm"):
        log(f"compile time, {label} offline cache ({tmp})")
        out[label] = common.run_job("compile", dict(threads=1, integrators=integs, dt=ENGINE_DT),
                                    env={"TI_OFFLINE_CACHE_FILE_PATH": tmp})
    rows = []
    for integ in integs:
        c, w = out["cold"][integ], out["warm"][integ]
        rows.append([integ, f"{c['compile']:.2f}", f"{w['compile']:.2f}", f"{c['second'] * 1e3:.1f}"])
    md = "\n".join(["## First-call compile time", "",
                    "N = 1, one replica, first Simulation run minus a second identical run in the same process "
                    "(the second call reuses the compiled kernels). cold: empty offline cache "
                    "(TI_OFFLINE_CACHE_FILE_PATH = a new temp dir); warm: a new process on that cache. "
                    f"ti.init: {out['cold']['init']:.2f} s cold, {out['warm']['init']:.2f} s warm.", "",
                    common.table(["integrator", "cold compile (s)", "warm compile (s)", "compiled call (ms)"], rows),
                    ""])
    return md, out


# ============================================================================ peers
PEER_NAMES = ["taifric lanes", "taifric former engine", "C -O3", "C model (ref_model.c)", "C -O3 -march=native", "C SIMD lanes (native)", "Numba",
              "Warp (CPU)", "JAX (jit + vmap)", "taichi register-local prototype", "NumPy"]
#: the engine's default dt with pair contacts (taifric.integrators.DEFAULT_DT_WITH_PAIRS)
ENGINE_DT_PAIRS = {"rk4-event": 2.5e-3, "rk4": 5e-4, "verlet": 2.5e-4}


def _metric(d, threads):
    """ns per particle-step: CPU time on one thread (robust to being descheduled), wall on two."""
    return d["cpu_ns"] if threads == 1 else d["ns"]


def peers(quick=False, integrators=("rk4", "verlet", "rk4-event"), dts=None):
    """taifric against every peer: N = 1 with all of them; N = 2 and 10 (rk4, rk4-event) against
    the C model, the only peer that implements pairs and the event-located RK4."""
    p = dict(replicas=[1, 8] if quick else [1, 8, 64, 512],
             budget=2e4 if quick else 1e6, min_steps=100 if quick else 400,
             numpy_max_R=64 if quick else 512, numpy_budget=2e3 if quick else 1e4, repeat=1 if quick else 3)
    jobs = [(integ, 1) for integ in integrators]
    if not quick:
        jobs += [(integ, n) for n in (2, 10) for integ in ("rk4", "rk4-event")]
    res = []
    for integ, n in jobs:
        dt = (dts or (ENGINE_DT if n == 1 else ENGINE_DT_PAIRS))[integ]
        for th in ([1] if quick else _threads_list(quick)):
            pn = dict(p, replicas=p["replicas"] if n == 1 else [8, 64])
            log(f"peers {integ} N={n} dt={dt}, {th} thread(s)")
            res.append(common.run_job("peers", dict(pn, integrator=integ, dt=dt, threads=th, particles=n)))
    md, worst, skipped = peers_markdown(res)
    return md, dict(runs=res, worst_dF=worst, skipped=skipped)


def peers_markdown(res):
    """The peers table from the jobs' results: (markdown, worst <F> difference, skipped peers)."""
    rows, worst, skipped, agree = [], 0.0, {}, {}
    for r in res:
        th = r["threads"]
        for row in r["rows"]:
            t = row["taifric"]
            cells = [r["integrator"], r.get("particles", 1), th, row["R"], f"{_metric(t, th):.1f}", f"{t['cpu']:.2f}"]
            for name in PEER_NAMES:
                d = row.get(name)
                if d is None:
                    cells.append("–")
                elif "skipped" in d:
                    cells.append("skipped")
                    skipped[name] = d["skipped"]
                else:
                    cells.append(f"{_metric(d, th):.1f} ({_metric(t, th) / _metric(d, th):.2f}×)")
                    worst = max(worst, d["dF"])
                    key = (r["integrator"], r.get("particles", 1))
                    agree[key] = max(agree.get(key, 0.0), d["dF"])
            rows.append(cells)
    head = ["integrator", "N", "threads", "replicas", "taifric ns/particle-step", "taifric cpu/wall"] + \
           [f"{n}: ns (taifric/peer)" for n in PEER_NAMES]
    notes = [f"- {name} skipped: {why}." for name, why in skipped.items()]
    md = "\n".join(["## Peers, side by side", "",
                    "Scenes: N = 1, h = 1.64, v = 0.02; N = 2, h = 1.46, v = 0.02, L = 2; N = 10, h = 1.3, v = 0.03, "
                    "L = 10. Same start (taifric's packed states, perturbed by 1e-3 per replica), "
                    "same integrator and dt (the engine's defaults), in one process, interleaved (taifric, C, ..., "
                    "taifric, C, ...) and best of the repeats. Entries: ns per particle-step and taifric's time over "
                    "the peer's (> 1: taifric is slower). taifric is timed as its kernel work (`Simulation.advance` "
                    "to the end); building the Result afterwards (Python, ~23 µs per replica) is not counted. 'taifric': "
                    "the scalar register engine (lanes off); 'taifric lanes': the same run with lanes='on' (W replicas "
                    "per thread in SIMD lanes, taifric.lanes; the same bits); 'taifric former engine': kernels_v1, the "
                    "engine before the register rewrite (state in ndarray slots; today the general path above "
                    "MAX_COMPILED_PARTICLES, so its N = 10 rows are the default engine). One "
                    "thread: CPU time (per core; a shared machine deschedules processes, CPU time does not count "
                    "that); two threads: wall clock. 'C model' is ref_model.c: the whole model (pairs, tangential, "
                    "the event-located RK4 with the engine's event rule), written from MODEL.md, scalar, OpenMP over "
                    "replicas. 'C SIMD lanes' pads R up to a multiple of 8 lanes (R = 1 does 8 replicas' work). "
                    "Warp runs on its CPU device (a launch of one Warp thread per replica; Warp has no setting for "
                    "the number of CPU threads), JAX as jit(vmap(fori_loop)) over replicas (XLA's CPU client; one "
                    "intra-op thread on the one-thread rows). 'taichi register-local prototype' is "
                    "taifric/bench/proto_kernel.py (not the engine). NumPy runs fewer steps (its own problem, "
                    "checked against taifric on that problem).", "",
                    "Agreement, worst relative <F> difference of any peer from taifric: " +
                    "; ".join(f"{i} N = {n}: {v:.1e}" for (i, n), v in agree.items()) + ". N = 1: float64 "
                    "round-off." + (" The N = 2 (h = 1.46) and N = 10 (h = 1.3) scenes are chaotic: over these runs "
                                   "(up to 150 t.u.) round-off differences grow (to 1e-4 with rk4-event, measured); "
                                   "in non-chaotic scenes the C model agrees to 1e-13 (tests/test_bench.py, over "
                                   "three wall periods)." if any(n > 1 for _, n in agree) else ""), ""] + notes + (["" ] if notes else []) +
                   [common.table(head, rows), ""])
    return md, worst, skipped


# ============================================================================ SIMD
def simd(quick=False, integrators=("rk4", "verlet")):
    out = []
    for integ in (integrators[:1] if quick else integrators):
        p = dict(threads=1, integrator=integ, dt=ENGINE_DT[integ], replicas=[64] if quick else [64, 512],
                 budget=2e4 if quick else 1e6, min_steps=100, widths=[4, 8] if quick else [2, 4, 8, 16])
        log(f"SIMD lanes {integ}")
        out.append(common.run_job("simd", p))
    rows = []
    for r in out:
        if "skipped" in r:
            rows.append([r["integrator"], "skipped: " + r["skipped"]])
            continue
        for row in r["rows"]:
            base = row["scalar -O3"]["cpu_ns"]
            for k, v in row.items():
                if k == "R":
                    continue
                rows.append([r["integrator"], row["R"], k, f"{v['cpu_ns']:.1f}", f"{base / v['cpu_ns']:.2f}",
                             f"{v['dF']:.1e}"])
    md = "\n".join(["## Beyond the peers: replicas in SIMD lanes", "",
                    "C, one thread, CPU time per particle-step (best of 3). 'lanes W': W replicas advanced together in structure-of-arrays form, "
                    "every contact candidate computed in every lane and masked (no branches), "
                    "`#pragma omp simd` over the lanes, -O3 -march=native -fno-math-errno.", "",
                    common.table(["integrator", "replicas", "variant", "ns/particle-step", "speed-up vs scalar -O3",
                                  "<F> rel. diff vs taifric"], rows), ""])
    return md, out


def lanes(quick=False):
    """Replicas in Taichi lanes (W-vectors), with and without real_matrix_scalarize."""
    res = []
    for scal in (True, False):
        for th in ([1] if quick else _threads_list(quick)):
            p = dict(threads=th, scalarize=scal, integrators=["rk4", "verlet"], dt=ENGINE_DT,
                     replicas=[16] if quick else [64, 512], widths=[8] if quick else [4, 8, 16],
                     budget=2e4 if quick else 5e5, min_steps=100, repeat=1 if quick else 3)
            log(f"Taichi lanes, real_matrix_scalarize={scal}, {th} thread(s)")
            res.append(common.run_job("lanes", p))
    rows, worst = [], 0.0
    for r in res:
        base = {}
        for row in r["rows"]:
            if row["case"] == "C -O3 scalar" and "ns" in row:
                base[(row["integrator"], row["R"])] = row["ns"]
        for row in r["rows"]:
            cb = base.get((row["integrator"], row["R"]))
            if "error" in row:
                rows.append([row["integrator"], r["threads"], row["R"], str(r["scalarize"]), row["case"],
                             "failed: " + row["error"], "", ""])
                continue
            worst = max(worst, row["dF"])
            rows.append([row["integrator"], r["threads"], row["R"], str(r["scalarize"]), row["case"],
                         f"{row['ns']:.1f}", f"{cb / row['ns']:.2f}" if cb else "–", f"{row['dF']:.1e}"])
    md = "\n".join(["## Beyond the peers in Taichi: replicas in vector lanes", "",
                    "taifric/bench/proto_kernel.py `build_lanes`: W replicas per lane group, every quantity a "
                    "W-vector (`ti.types.vector(W, f64)`), contacts masked with `ti.select`, the padded replica "
                    "loop of the engine over lane groups. Taichi initialised with `real_matrix_scalarize` True "
                    "(Taichi's default: vectors become W scalars) or False (vector IR kept, so LLVM can emit "
                    "SIMD). ns per particle-step: CPU time on one thread, wall on two; speed-up against C -O3 "
                    "scalar in the same process. The engine row is taifric's kernel compiled under the same "
                    f"setting. <F> agreement with the engine: worst {worst:.1e}.", "",
                    common.table(["integrator", "threads", "replicas", "scalarize", "kernel", "ns/particle-step",
                                  "speed-up vs C -O3", "<F> vs engine"], rows), ""])
    return md, res


# ============================================================================ specialisation
def specialisation(quick=False):
    out = []
    for integ in (("rk4",) if quick else ("rk4", "rk4-event")):
        p = dict(threads=1, integrator=integ, dt=ENGINE_DT[integ], replicas=8 if quick else 64,
                 budget=2e4 if quick else 1e6, min_steps=100, repeat=1 if quick else 2)
        log(f"specialisation {integ}")
        out.append(common.run_job("special", p))
    rows = []
    for r in out:
        s, g = r["specialised"], r["generic"]
        same = s["F"] == g["F"]
        dF = max(abs(a - b) / abs(a) for a, b in zip(s["F"], g["F"]))
        rows.append([r["integrator"], r["R"], f"{s['cpu_ns']:.1f}", f"{g['cpu_ns']:.1f}",
                     f"{g['cpu_ns'] / s['cpu_ns']:.2f}",
                     "bitwise" if same else f"{dF:.1e}", f"{s['compile']:.2f} / {g['compile']:.2f}"])
    md = "\n".join(["## Specialisation", "",
                    "N = 1 normal-force scene, one thread, CPU time per particle-step (best of the repeats). generic: the same Simulation with its advance kernel "
                    "replaced by the one compiled with tangential forces, tangential springs, rotation and "
                    "particle pairs all on (K_t = η_t = 0, so the physics is the same).", "",
                    common.table(["integrator", "replicas", "specialised ns/particle-step", "generic ns/particle-step",
                                  "generic / specialised", "<F> identical", "compile s (spec / generic)"], rows), ""])
    return md, out


# ============================================================================ anatomy
def anatomy(quick=False):
    p = dict(threads=1, replicas=8 if quick else 64, integrators=["rk4", "verlet"], dt=ENGINE_DT,
             budget=2e4 if quick else 5e5, min_steps=100, repeat=1 if quick else 3)
    log("anatomy of the engine's cost")
    res = common.run_job("anatomy", p)
    rows = [[r["integrator"], r["case"], f"{r['cpu_ns']:.1f}", f"{r['dF']:.1e}"] for r in res["rows"]]
    md = "\n".join(["## Where the engine's time goes", "",
                    f"N = 1, {res['replicas']} replicas, one thread, CPU ns per particle-step (best of the repeats). "
                    "taifric/bench/proto_kernel.py with one trait of the engine's kernel added at a time; "
                    "every variant gives taifric's <F> (last column: relative difference).", "",
                    common.table(["integrator", "kernel", "ns/particle-step", "<F> vs taifric"], rows), ""])
    return md, res


# ============================================================================ all


def replot(out="renders/bench"):
    """Redraw the plots from ``out``/results.json."""
    with open(os.path.join(out, "results.json")) as f:
        data = json.load(f)
    if "workprecision" in data:
        plot_work_precision(data["workprecision"], out)
    if "throughput" in data:
        plot_throughput(data["throughput"], out)


def run_all(out="renders/bench", quick=False, only=None):
    os.makedirs(out, exist_ok=True)
    t0 = time.time()
    info = common.machine()
    parts, data = {}, {"machine": info, "quick": quick, "md": {}}
    if only:
        # keep the other sections of an earlier full run in the same folder
        try:
            with open(os.path.join(out, "results.json")) as f:
                old = json.load(f)
            if old.get("quick") == quick and "md" in old:
                data.update({k: v for k, v in old.items() if k not in ("machine", "quick")})
                parts.update(old["md"])
                earlier = old.get("machine", {})
                for k in old["md"]:  # sections kept from that run say which run made them
                    data.setdefault("provenance", {}).setdefault(k, dict(
                        engine=earlier.get("taifric engine", "?"), load=earlier.get("load", "?"), when="earlier run"))
                    # and on which CPU (runs before the CPU was recorded per section: that file's machine)
                    data["provenance"][k].setdefault("cpu", earlier.get("cpu", "?"))
        except (OSError, ValueError):
            pass
    provenance = data.setdefault("provenance", {})
    for name in SECTIONS:
        if only and name not in only:
            continue
        fn = {"workprecision": work_precision, "throughput": throughput, "compile": compile_time,
              "peers": peers, "simd": simd, "special": specialisation, "anatomy": anatomy,
              "scaling": scaling, "lanes": lanes, "startup": startup.section}[name]
        md, d = fn(quick=quick)
        parts[name], data[name] = md, d
        data["md"][name] = md
        provenance[name] = dict(engine=info.get("taifric engine", "?"), load=info.get("load", "?"),
                                when=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), cpu=info.get("cpu", "?"))
        print(md, flush=True)
        if name == "workprecision":
            plot_work_precision(d, out)
        if name == "throughput":
            plot_throughput(d, out)
    head = ["# taifric benchmarks" + (" (--quick: sizes for CI, not for reading)" if quick else ""), "",
            "Machine: " + ", ".join(f"{k} {v}" for k, v in info.items()), "",
            f"Generated by `taifric bench{' --quick' if quick else ''}` in {time.time() - t0:.0f} s. "
            "The machine is shared: timings are noisy, compare within a table (same run).", "",
            "Sections and the run that made each (engine, load average, CPU; compare only within one CPU): " +
            "; ".join(f"{k}: {provenance[k]['engine']}, load {provenance[k]['load']}, {provenance[k]['when']}, "
                      f"{provenance[k].get('cpu', '?')}"
                      for k in SECTIONS if k in parts and k in provenance) + ".", ""]
    text = "\n".join(head + [parts[k] for k in SECTIONS if k in parts])
    with open(os.path.join(out, "RESULTS.md"), "w") as f:
        f.write(text)
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(data, f, indent=1, default=float)
    log(f"wrote {out}/RESULTS.md in {time.time() - t0:.0f} s")
    return data
