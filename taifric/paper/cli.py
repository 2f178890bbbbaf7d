"""``taifric paper``: regenerate every experiment of the paper, its figures and REPORT.md.

    taifric paper --quick                 # minutes on 2 cores (CI, README)
    taifric paper --full                  # the paper's lengths (2500 t.u. per stage)
    taifric paper --quick --only fig5,fig7 --out renders/paper
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from ..errors import ParameterError


class Runner:
    """Runs one ensemble (one :class:`taifric.Simulation`) and moves the whole-run progress bar,
    whose total is the estimated cost of every selected figure (replica-steps × weight)."""

    def __init__(self, total: float, progress: bool = True, noise: float = 0.0):
        self.noise = float(noise)  # σ > 0: every scene of every ensemble gets this white noise
        self.total = total
        self.done = 0.0
        self.ensembles = 0
        self.bar = None
        if progress:
            from tqdm import tqdm
            self.bar = tqdm(total=round(total / 1e6, 1), unit="M rep-steps", desc="taifric paper",
                            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} {unit} [{elapsed}<{remaining}]")

    def __call__(self, scenes, protocol, **kw):
        import taifric as tf
        from .experiments import weight
        if self.noise > 0:
            scenes = [s.replace(noise=self.noise) for s in scenes]
        sim = tf.Simulation(scenes, protocol, **kw)
        s0 = scenes[0]
        w = weight(s0.particles, s0.rotation, s0.kt > 0 or any(e > 0 for e in s0.eta_t)) * len(scenes)
        # per-step cost scales with 1/dt: the estimate assumed the default dt
        last = [0]

        def count(s):  # s: the Simulation, or a ClusterProgress on a cluster (taifric.writers)
            d = (s.step - last[0]) * w
            last[0] = s.step
            self.done += d
            if self.bar is not None:
                self.bar.update(d / 1e6)

        from ..writers import CustomWriter
        sim.writers.append(CustomWriter(count))
        res = sim.run()
        self.ensembles += 1
        return res

    def close(self):
        if self.bar is not None:
            self.bar.close()


def select(only: str | None):
    from .experiments import FIGURES
    if not only:
        return list(FIGURES)
    names = [s.strip() for s in only.split(",") if s.strip()]
    bad = [n for n in names if n not in FIGURES]
    if bad:
        raise ParameterError("--only", f"unknown figure(s) {', '.join(bad)}", ", ".join(FIGURES))
    return [n for n in FIGURES if n in names]  # paper order (fig3 before fig5)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def save_figure_data(fd, out_dir, mode):
    from ..results import write_npz_atomic
    arrays = {}
    for k, v in fd.data.items():
        a = np.asarray(v)
        if a.dtype == object:
            a = a.astype(str)
        arrays[k] = a
    arrays["parameters"] = np.array(json.dumps(_jsonable(dict(mode=mode, **fd.params))))
    arrays["claims"] = np.array(json.dumps(_jsonable(fd.claims)))
    write_npz_atomic(os.path.join(out_dir, "data", f"{fd.name}.npz"), arrays)


#: figures whose verdicts depend on how the mirror-symmetric saddles and absorbing traps are left:
#: run again with white noise (taifric.noise) at every level of NOISE_LEVELS (σ → 0⁺ over decades)
NOISE_FIGURES = ("fig2", "fig5", "fig6", "fig7", "fig8", "fig10")
NOISE_LEVELS = (1e-6, 1e-4)


def noise_dir(out, sigma):
    return os.path.join(out, "noise", f"{sigma:.0e}")


def _run_figures(names, cfg, out, mode, progress, figures, noise=0.0):
    """Run ``names`` with one Runner (every scene with noise σ when σ > 0); save data, PNGs."""
    from . import experiments as E
    os.makedirs(os.path.join(out, "data"), exist_ok=True)
    runner = Runner(sum(E.estimate(n, cfg[n]) for n in names), progress=progress, noise=noise)
    context = {}
    if "fig5" in names and "fig3" not in names:
        p = os.path.join(out, "data", "fig3.npz")
        if os.path.exists(p):
            with np.load(p) as z:
                context["fig3"] = dict(h=z["h"], mu_s=z["mu_s"])
    results, times = [], {}
    t0 = time.time()
    try:
        for n in names:
            t1 = time.time()
            fd = E.EXPERIMENTS[n](runner, cfg[n], context)
            times[n] = time.time() - t1
            fd.params["wall_time_s"] = times[n]
            if noise > 0:
                fd.params["noise"] = noise
            save_figure_data(fd, out, mode)
            if figures:
                from . import figures as Fg
                Fg.draw(fd, out)
            results.append(fd)
    finally:
        runner.close()
    return results, times, time.time() - t0, runner.ensembles


def run_paper(mode="quick", only=None, out="renders/paper", progress=True, figures=True, overrides=None,
              noise_levels=NOISE_LEVELS):
    """Run the selected experiments; write data/figN.npz, figN.png and REPORT.md under ``out``;
    then the selected NOISE_FIGURES again at every σ of ``noise_levels`` (each in
    out/noise/σ/ with its own REPORT.md), compared in the main REPORT.md.
    Returns (list of FigureData, wall time in seconds)."""
    import taifric as tf
    from . import experiments as E
    from . import report
    names = select(only)  # validate before Taichi starts
    tf.init()
    cfg = E.config(mode, overrides)
    t0 = time.time()
    results, times, wall0, ensembles = _run_figures(names, cfg, out, mode, progress, figures)
    noisy = {}
    noisy_names = [n for n in names if n in NOISE_FIGURES]
    for sigma in (noise_levels if noisy_names else ()):
        folder = noise_dir(out, sigma)
        res, tms, w, ens = _run_figures(noisy_names, cfg, folder, mode, progress, figures, noise=sigma)
        report.write(res, os.path.join(folder, "REPORT.md"), mode=mode, wall=w, times=tms, ensembles=ens,
                     noise=sigma)
        noisy[sigma] = res
        ensembles += ens
    wall = time.time() - t0
    report.write(results, os.path.join(out, "REPORT.md"), mode=mode, wall=wall, times=times,
                 ensembles=ensembles, noisy=noisy, atlas=report.load_atlas(out))
    with open(os.path.join(out, "data", "run.json"), "w") as f:
        json.dump(dict(mode=mode, figures=names, wall_s=wall, ensembles=ensembles, times=times,
                       noise_levels=list(noisy)), f)
    return results, wall


def load_saved(out, names):
    """FigureData of figures saved under ``out/data`` (claims, parameters, arrays)."""
    from .experiments import FigureData
    results, modes = [], set()
    for n in names:
        p = os.path.join(out, "data", f"{n}.npz")
        if not os.path.exists(p):
            continue
        with np.load(p) as z:
            params = json.loads(str(z["parameters"]))
            claims = json.loads(str(z["claims"]))
            data = {k: z[k] for k in z.files if k not in ("parameters", "claims")}
        modes.add(params.pop("mode", "?"))
        results.append(FigureData(n, data, params, claims))
    return results, modes


def report_only(out, only=None, figures=True):
    """Rewrite REPORT.md (and the PNGs) from the saved data/figN.npz: for a run made figure by figure."""
    import taifric as tf
    from . import report
    tf.init()
    results, modes = load_saved(out, select(only))
    if not results:
        raise ParameterError("--out", f"no saved figure data under {out}/data", "a folder written by taifric paper")
    if figures:
        from . import figures as Fg
        for r in results:
            Fg.draw(r, out)
    times = {r.name: float(r.params.get("wall_time_s", np.nan)) for r in results}
    mode = "/".join(sorted(modes))
    run = {}
    p = os.path.join(out, "data", "run.json")
    if os.path.exists(p):
        with open(p) as f:
            run = json.load(f)
    noisy = {}
    for sigma in run.get("noise_levels", []):
        res, _ = load_saved(noise_dir(out, sigma), [n for n in select(only) if n in NOISE_FIGURES])
        if res:
            noisy[sigma] = res
    if run.get("figures") == [r.name for r in results] and run.get("mode") == mode:
        report.write(results, os.path.join(out, "REPORT.md"), mode=mode, wall=run["wall_s"], times=times,
                     ensembles=run.get("ensembles"), noisy=noisy, atlas=report.load_atlas(out))
    else:
        report.write(results, os.path.join(out, "REPORT.md"), mode=mode, wall=float(np.nansum(list(times.values()))),
                     times=times, wall_label="wall time (sum of the figures' own runs, made separately)")
    return results


def _main(args) -> int:
    from .. import cluster
    if cluster.wanted(args):  # --workers / --scheduler: every ensemble runs on the cluster
        args = cluster.resolve(args, "paper")
        select(args.only)  # bad input fails before the cluster starts
        with cluster.session(args, "paper"):
            return _run(args)
    return _run(args)


def _run(args) -> int:
    if args.report_only:
        results = report_only(args.out, args.only, figures=not args.no_figures)
        print(f"taifric paper: REPORT.md rewritten from {len(results)} saved figures in {args.out}")
        return 0
    mode = "full" if args.full else "quick"
    results, wall = run_paper(mode, args.only, args.out, progress=not args.no_progress,
                              figures=not args.no_figures, noise_levels=() if args.no_noise else NOISE_LEVELS)
    n = sum(len(r.claims) for r in results)
    ok = sum(c["verdict"] == "reproduces" for r in results for c in r.claims)
    print(f"taifric paper ({mode}): {len(results)} figures, {ok}/{n} claims reproduce, "
          f"{wall:.0f} s; report: {os.path.join(args.out, 'REPORT.md')}")
    return 0


def add_parser(subparsers):
    p = subparsers.add_parser("paper", help="regenerate every experiment of the paper and REPORT.md",
                              description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="short runs: minutes on 2 cores (default)")
    g.add_argument("--full", action="store_true", help="the paper's lengths")
    p.add_argument("--only", default=None, help="comma-separated subset, e.g. fig5,fig7")
    p.add_argument("--out", default="renders/paper", help="output folder (default renders/paper)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="data and report only")
    p.add_argument("--no-noise", action="store_true",
                   help="skip the small-noise passes of " + ", ".join(NOISE_FIGURES))
    p.add_argument("--report-only", action="store_true",
                   help="no simulation: rewrite REPORT.md and the PNGs from the saved data/figN.npz")
    from ..cluster import add_cluster_arguments
    add_cluster_arguments(p, resume=True, checkpoint_every=True)
    p.set_defaults(func=_main)
    return p


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(prog="taifric")
    add_parser(ap.add_subparsers(dest="command", required=True))
    a = ap.parse_args(["paper"] + sys.argv[1:])
    sys.exit(a.func(a))
