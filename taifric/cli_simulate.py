"""``taifric simulate``: one ensemble run from the command line.

Comma-separated values give one replica each (zipped, or with ``--sweep`` their outer
product); ``--velocity a,b,c --stage-duration T`` is a stepped ramp instead (the state
carried over between stages) unless ``--sweep`` names velocity as a swept value.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import sys

import numpy as np

from .cli import EXIT_OK, EXIT_OUTPUT_MOVED, EXIT_REPLICA_STOPPED
from .errors import ParameterError
from .layout import RECORDABLE
from .results import check_output_path, save_or_fallback

SWEEPABLE = ("height", "velocity", "force", "wall_mass", "spring", "kt", "eta_t", "noise")


def _floats(name):
    """Comma-separated real numbers (negative ones too: they are then range-checked by name)."""
    def parse(text):
        try:
            vals = [float(v) for v in text.split(",") if v.strip() != ""]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}")
        if not vals:
            raise argparse.ArgumentTypeError(f"expected at least one number, got {text!r}")
        return vals
    return parse


def _number(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}")


def _names(text):
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in names if v not in RECORDABLE]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown quantity {', '.join(bad) or text!r}; "
                                         f"expected names from {', '.join(RECORDABLE)}")
    return names


def _integer(text):
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}")


def add_parser(sub):
    p = sub.add_parser("simulate", help="run an ensemble and print or save its averages",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("scene (comma lists: one replica per value)")
    g.add_argument("--particles", type=_integer, default=1, help="number of discs N (default 1)")
    g.add_argument("--height", type=_floats("height"), default=[1.64], help="wall separation h")
    g.add_argument("--velocity", type=_floats("velocity"), default=[0.02],
                   help="wall velocity v; several values with --stage-duration: a stepped ramp")
    g.add_argument("--box-length", type=_number, default=None, help="box length L (default N)")
    g.add_argument("--kt", type=_floats("kt"), default=[0.0], help="tangential stiffness K_t")
    g.add_argument("--eta-t", type=_floats("eta-t"), default=[0.0], help="tangential damping η_t (absolute)")
    g.add_argument("--rotation", action=argparse.BooleanOptionalAction, default=False,
                   help="let the discs rotate (default off)")
    g.add_argument("--clamp", action=argparse.BooleanOptionalAction, default=False,
                   help="clamp the normal force at zero (default off, as in the paper)")
    g.add_argument("--lever", choices=("radius", "contact"), default="radius",
                   help="lever arm of the tangential force: r (paper) or r - δ/2 (LAMMPS)")
    g.add_argument("--drive", default="velocity", help="velocity | force | spring")
    g.add_argument("--force", type=_floats("force"), default=[0.0], help="external force F_ex (--drive force)")
    g.add_argument("--wall-mass", type=_floats("wall-mass"), default=[5.0], help="upper wall mass M")
    g.add_argument("--spring", type=_floats("spring"), default=[5.0], help="spring constant k (--drive spring)")
    g.add_argument("--polydispersity", type=_number, default=0.0,
                   help="per-disc radii uniform within r1 (1 ± p) (many-disc engine)")
    g.add_argument("--normal-load", type=_number, default=None,
                   help="normal load P on an upper wall free in y (mass --wall-mass): h(t) measured")
    g.add_argument("--sweep", action="store_true", help="outer product of the listed values")
    g.add_argument("--replicas", type=_integer, default=1, help="copies of every parameter point")
    g.add_argument("--perturb", type=_number, default=0.0,
                   help="amplitude of the seeded uniform perturbation of positions and velocities")
    g.add_argument("--seed", type=_integer, default=0, help="seed of the perturbations and the noise")
    g.add_argument("--noise", type=_floats("noise"), default=[0.0], metavar="SIGMA",
                   help="white-noise amplitude σ on the velocities, dv = F/m dt + σ dW (default 0: off)")
    t = p.add_argument_group("protocol")
    t.add_argument("--t-end", type=_number, default=None, help="end time (one stage)")
    t.add_argument("--average-from", type=_number, default=None, help="start of the average (default t_end/2)")
    t.add_argument("--stage-duration", type=_number, default=None, help="duration of each schedule stage")
    t.add_argument("--stage-discard", type=_number, default=None,
                   help="time discarded at the start of each stage (default half a stage)")
    n = p.add_argument_group("numerics and output")
    n.add_argument("--dt", type=_number, default=None, help="time step (default: the integrator's)")
    n.add_argument("--integrator", default=None,
                   help="rk4-event | rk4 | verlet (default: rk4-event; verlet for many discs)")
    n.add_argument("--threads", type=_integer, default=None, help="CPU threads (default: all)")
    n.add_argument("--lanes", default="auto",
                   help="auto | on | off: W replicas per thread in SIMD lanes, the same bits (default auto: "
                        "where measured faster)")
    n.add_argument("--arch", default="cpu", help="cpu | cuda")
    n.add_argument("--precision", default="f64", help="f64 | f32")
    n.add_argument("--json", action="store_true", help="print one JSON object")
    n.add_argument("--output", default=None, help="write the result to FILE.npz")
    n.add_argument("--progress", action="store_true", help="show a progress bar")
    n.add_argument("--record", type=_names, default=(),
                   help="time series to record into --output, comma-separated: " + ", ".join(RECORDABLE))
    n.add_argument("--record-every", type=_number, default=None,
                   help="simulation time between records (default: 2000 records over the run)")
    n.add_argument("--collisions", action="store_true",
                   help="log particle-pair contact events (begin/end) into --output")
    c = p.add_argument_group("checkpoints")
    c.add_argument("--checkpoint", default=None, help="write a checkpoint FILE.npz during the run")
    c.add_argument("--checkpoint-every", type=_number, default=None, help="simulation time between checkpoints")
    c.add_argument("--resume", default=None,
                   help="continue from a checkpoint FILE.npz, or a cluster run's --checkpoint-dir DIR")
    from .cluster import add_cluster_arguments
    add_cluster_arguments(p)
    p.set_defaults(func=run_command)
    p.set_defaults(parser_defaults={a.dest: a.default for a in p._actions})
    return p


def scenes_from_args(args, protocol=None):
    """The ensemble that the options describe (a list of Scene).

    With ``protocol``, the memory the run will need is checked before the replicas are made
    (``--replicas 100000000`` is refused in one line instead of filling the machine)."""
    from .scene import Scene, replicate

    if args.replicas < 1:
        raise ParameterError("--replicas", f"got {args.replicas}", "integers >= 1")
    staged = args.stage_duration is not None and not args.sweep and len(args.velocity) > 1
    lists = {k: getattr(args, k) for k in SWEEPABLE}
    if staged:
        lists["velocity"] = [tuple(args.velocity)]
    if args.drive not in ("velocity", "force", "spring"):
        raise ParameterError("--drive", f"unknown drive {args.drive!r}", "velocity, force, spring")
    if args.sweep:
        names = [k for k in SWEEPABLE if len(lists[k]) > 1]
        points = [dict(zip(names, combo)) for combo in itertools.product(*(lists[k] for k in names))]
        fixed = {k: lists[k][0] for k in SWEEPABLE if k not in names}
        points = [dict(fixed, **pt) for pt in points]
    else:
        lengths = {len(v) for v in lists.values() if len(v) > 1}
        if len(lengths) > 1:
            raise ParameterError("scene lists", f"comma lists of different lengths {sorted(lengths)}",
                                 "equal lengths, or --sweep for the outer product")
        count = lengths.pop() if lengths else 1
        points = [{k: (v[i] if len(v) > 1 else v[0]) for k, v in lists.items()} for i in range(count)]
    base = dict(particles=args.particles, box_length=args.box_length, rotation=args.rotation,
                clamp=args.clamp, lever=args.lever, drive=args.drive, perturb=args.perturb, seed=args.seed,
                polydispersity=args.polydispersity, normal_load=args.normal_load)
    points = [Scene(**base, **pt) for pt in points]
    if protocol is not None:
        _check_memory(points, args, protocol)
    scenes = []
    for scene in points:
        scenes.extend(replicate(scene, args.replicas) if args.replicas > 1 else [scene])
    return scenes


def _check_memory(points, args, protocol):
    from .integrators import DEFAULT_INTEGRATOR, check_integrator, default_dt
    from .layer import uses_layer_engine
    from .simulation import check_memory, memory_estimate

    if args.integrator is not None:
        check_integrator(args.integrator)
    n_schedule = max(max(len(s.velocity), len(s.eta_t)) for s in points)
    stages = protocol.stages(n_schedule)
    if uses_layer_engine(points, args.integrator):
        from .layer.simulation import layer_memory_estimate
        need = len(points) * layer_memory_estimate(points[0], args.replicas, collisions=args.collisions)
    else:
        integrator = args.integrator or DEFAULT_INTEGRATOR
        dt = args.dt if args.dt is not None and args.dt > 0 else default_dt(integrator, points)
        n_steps = int(round(stages[-1][2] / dt))
        need = len(points) * memory_estimate(points[0], args.replicas, n_steps, len(stages))
    check_memory(need, "--replicas")


#: options that describe a new run; with --resume the checkpoint holds them
_NEW_RUN_ONLY = ("particles", "height", "velocity", "box_length", "kt", "eta_t", "rotation", "clamp",
                 "lever", "drive", "force", "wall_mass", "spring", "sweep", "replicas", "perturb", "seed",
                 "polydispersity", "normal_load",
                 "stage_duration", "stage_discard", "dt", "integrator", "record", "record_every",
                 "collisions", "noise")


def _check_options(args, parser_defaults):
    """Range checks that need no scene: checkpoint cadence, and options unused with --resume."""
    from .lanes import check_mode
    check_mode(args.lanes, "--lanes")
    if args.checkpoint_every is not None and not args.checkpoint_every > 0:
        raise ParameterError("--checkpoint-every", f"got {args.checkpoint_every!r}", "(0, inf) time units")
    if args.resume:
        for name in _NEW_RUN_ONLY:
            if getattr(args, name) != parser_defaults.get(name):
                raise ParameterError("--" + name.replace("_", "-"), "not used with --resume "
                                     "(the checkpoint holds the scenes and the protocol)",
                                     "--t-end, --average-from and output options")
    elif (args.checkpoint is None) != (args.checkpoint_every is None):
        raise ParameterError("--checkpoint-every", "needs --checkpoint FILE (and the other way round)",
                             "both or neither")


def run_command(args) -> int:
    from . import checkpoint, cluster, runtime

    _check_paths(args)  # every path this run will write is checked before its first step
    if cluster.wanted(args):  # --workers / --scheduler / --checkpoint-dir / --resume DIR
        return cluster.simulate_command(args, simulation_from_args, report)
    _check_options(args, args.parser_defaults)
    runtime.init(args.arch, args.precision, args.threads)
    if args.resume:
        sim, meta = checkpoint.load_checkpoint(args.resume, t_end=args.t_end, average_from=args.average_from)
        if hasattr(sim, "lanes"):  # the small engine (the many-disc engine has no lanes)
            sim.lanes = args.lanes  # like --threads, a choice of this process (the bits are the same)
            sim.use_features(sim.features)
        path = args.checkpoint or meta.get("checkpoint") or args.resume
        every = args.checkpoint_every or meta.get("checkpoint_every")
        check_output_path(path, "--checkpoint")
    else:
        sim = simulation_from_args(args)
        path, every = args.checkpoint, args.checkpoint_every
    if path and every:
        from .triggers import Periodic
        sim.writers.append(checkpoint.Checkpointer(
            path, trigger=Periodic(checkpoint.every_steps(sim, every)),
            extra=dict(checkpoint=path, checkpoint_every=every, argv=sys.argv[1:])))
    with checkpoint.graceful_stop(sim, path):
        result = sim.run(progress=args.progress)
    return report(args, result)


def _check_paths(args):
    if args.output:
        check_output_path(args.output, "--output")
    if args.checkpoint:
        check_output_path(args.checkpoint, "--checkpoint")


def simulation_from_args(args):
    """The Simulation that the options describe (validated; memory checked before allocating)."""
    from .simulation import Protocol
    protocol = Protocol(t_end=args.t_end, stage_duration=args.stage_duration,
                        stage_discard=args.stage_discard, average_from=args.average_from)
    from .layer import make_simulation  # the many-disc engine when the scenes need it
    return make_simulation(scenes_from_args(args, protocol), protocol, integrator=args.integrator, dt=args.dt,
                           record=args.record, record_every=args.record_every, collisions=args.collisions,
                           lanes=args.lanes)


def report(args, result) -> int:
    """Save (--output, else a fallback file: exit 4), print (--json or a table), name the
    stopped replicas (exit 3). Returns the exit status."""
    status = EXIT_OK
    if args.output and not save_or_fallback(result, args.output, "--output"):
        status = EXIT_OUTPUT_MOVED
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        _print_table(result)
    stopped = result.stopped()
    for r, t, why in stopped:
        print(f"taifric simulate: replica {r} stopped at t = {t:.6g}: {why}", file=sys.stderr)
    if stopped and status == EXIT_OK:
        status = EXIT_REPLICA_STOPPED
    return status


def _print_table(result):
    names = ("height", "velocity", "kt", "eta_t")
    print(" ".join(f"{n:>10}" for n in ("replica",) + names + ("<F>", "<N>", "mu", "V/v", "status")))
    for r in range(result.replicas):
        p = result.parameters[r]
        v = result.stage_velocity[r, -1]
        vals = [r] + [p[n][-1] if isinstance(p[n], list) else p[n] for n in names]
        Vv = result.V[r, 0] / v if v else float("nan")
        cells = [f"{x:>10.5g}" for x in vals] + [f"{result.F_mean[r]:>10.5g}", f"{result.N_mean[r]:>10.5g}",
                                                 f"{result.mu[r]:>10.4g}", f"{Vv:>10.4g}", f"{result.status[r]:>10}"]
        print(" ".join(cells))
