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

from .errors import ParameterError

SWEEPABLE = ("height", "velocity", "force", "wall_mass", "spring", "kt", "eta_t", "noise")


def _floats(name):
    def parse(text):
        try:
            vals = [float(v) for v in text.split(",") if v.strip() != ""]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected numbers separated by commas, got {text!r}")
        if not vals:
            raise argparse.ArgumentTypeError(f"{name}: no value given")
        return vals
    return parse


def add_parser(sub):
    p = sub.add_parser("simulate", help="run an ensemble and print or save its averages",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("scene (comma lists: one replica per value)")
    g.add_argument("--particles", type=int, default=1, help="number of discs N (default 1)")
    g.add_argument("--height", type=_floats("height"), default=[1.64], help="wall separation h")
    g.add_argument("--velocity", type=_floats("velocity"), default=[0.02],
                   help="wall velocity v; several values with --stage-duration: a stepped ramp")
    g.add_argument("--box-length", type=float, default=None, help="box length L (default N)")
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
    g.add_argument("--sweep", action="store_true", help="outer product of the listed values")
    g.add_argument("--replicas", type=int, default=1, help="copies of every parameter point")
    g.add_argument("--perturb", type=float, default=0.0,
                   help="amplitude of the seeded uniform perturbation of positions and velocities")
    g.add_argument("--seed", type=int, default=0, help="seed of the perturbations and the noise")
    g.add_argument("--noise", type=_floats("noise"), default=[0.0], metavar="SIGMA",
                   help="white-noise amplitude σ on the velocities, dv = F/m dt + σ dW (default 0: off)")
    t = p.add_argument_group("protocol")
    t.add_argument("--t-end", type=float, default=None, help="end time (one stage)")
    t.add_argument("--average-from", type=float, default=None, help="start of the average (default t_end/2)")
    t.add_argument("--stage-duration", type=float, default=None, help="duration of each schedule stage")
    t.add_argument("--stage-discard", type=float, default=None,
                   help="time discarded at the start of each stage (default half a stage)")
    n = p.add_argument_group("numerics and output")
    n.add_argument("--dt", type=float, default=None, help="time step (default: the integrator's)")
    n.add_argument("--integrator", default="rk4-event", help="rk4-event | rk4 | verlet")
    n.add_argument("--threads", type=int, default=None, help="CPU threads (default: all)")
    n.add_argument("--arch", default="cpu", help="cpu | cuda")
    n.add_argument("--precision", default="f64", help="f64 | f32")
    n.add_argument("--json", action="store_true", help="print one JSON object")
    n.add_argument("--output", default=None, help="write the result to FILE.npz")
    n.add_argument("--progress", action="store_true", help="show a progress bar")
    c = p.add_argument_group("checkpoints")
    c.add_argument("--checkpoint", default=None, help="write a checkpoint FILE.npz during the run")
    c.add_argument("--checkpoint-every", type=float, default=None, help="simulation time between checkpoints")
    c.add_argument("--resume", default=None, help="continue from a checkpoint FILE.npz")
    p.set_defaults(func=run_command)
    return p


def scenes_from_args(args):
    """The ensemble that the options describe (a list of Scene)."""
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
                clamp=args.clamp, lever=args.lever, drive=args.drive, perturb=args.perturb, seed=args.seed)
    scenes = []
    for pt in points:
        scene = Scene(**base, **pt)
        scenes.extend(replicate(scene, args.replicas) if args.replicas > 1 else [scene])
    return scenes


def run_command(args) -> int:
    from . import runtime
    from .simulation import Protocol, Simulation
    from . import checkpoint

    runtime.init(args.arch, args.precision, args.threads)
    if args.resume:
        sim, meta = checkpoint.load_checkpoint(args.resume, t_end=args.t_end)
        every = meta.get("checkpoint_every")
        path = meta.get("checkpoint") or args.resume
        if args.checkpoint:
            path = args.checkpoint
        if args.checkpoint_every:
            every = args.checkpoint_every
    else:
        scenes = scenes_from_args(args)
        protocol = Protocol(t_end=args.t_end, stage_duration=args.stage_duration,
                            stage_discard=args.stage_discard, average_from=args.average_from)
        sim = Simulation(scenes, protocol, dt=args.dt, integrator=args.integrator)
        path, every = args.checkpoint, args.checkpoint_every
    if (path is None) != (every is None) and not args.resume:
        raise ParameterError("--checkpoint-every", "needs --checkpoint FILE (and the other way round)", "")
    writer = checkpoint.Checkpointer(sim, path, every, argv=sys.argv[1:]) if path and every else None
    with checkpoint.graceful_stop(sim, path):
        result = sim.run(progress=args.progress,
                         on_chunk=writer.maybe_write if writer else None)
    if writer:
        writer.write()
    if args.output:
        result.save(args.output)
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        _print_table(result)
    for r, t, why in result.stopped():
        print(f"taifric simulate: replica {r} stopped at t = {t:.6g}: {why}", file=sys.stderr)
    return 0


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
