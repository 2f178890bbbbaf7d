"""``taifric animate``: simulate a scene and write an .mp4 or .gif (headless).

    taifric animate --particles 2 --height 1.46 --velocity 0.02 --t-end 200 --every 1 \
        --fps 20 --size 320x200 --output renders/two.gif
"""
from __future__ import annotations

import argparse


def add_parser(subparsers):
    p = subparsers.add_parser("animate", help="render a scene to .mp4 or .gif (offscreen)",
                              description=__doc__.splitlines()[0],
                              formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    s = p.add_argument_group("scene")
    s.add_argument("--particles", type=int, default=1, help="number of discs N")
    s.add_argument("--height", type=float, default=1.64, help="wall separation h")
    s.add_argument("--velocity", type=float, default=0.02, help="upper wall velocity v")
    s.add_argument("--kt", type=float, default=0.0, help="tangential stiffness K_t")
    s.add_argument("--eta-t", type=float, default=0.0, help="tangential damping eta_t")
    s.add_argument("--rotation", action=argparse.BooleanOptionalAction, default=False,
                   help="let the discs rotate")
    s.add_argument("--box-length", type=float, default=None, help="box length L (default N)")
    s.add_argument("--perturb", type=float, default=0.0, help="initial perturbation amplitude")
    s.add_argument("--seed", type=int, default=0, help="perturbation seed")
    v = p.add_argument_group("video")
    v.add_argument("--t-end", type=float, default=None, help="last simulated time (default: from the others)")
    v.add_argument("--t-start", type=float, default=0.0, help="time of the first frame")
    v.add_argument("--every", type=float, default=None, help="simulation time per frame")
    v.add_argument("--fps", type=float, default=None, help="frames per second of the video (default 20)")
    v.add_argument("--duration", type=float, default=None, help="seconds of video")
    v.add_argument("--size", default="640x360", help="WxH pixels")
    v.add_argument("--output", "-o", default="animation.mp4", help="output file, .mp4 or .gif")
    v.add_argument("--color-by", choices=("contacts", "force"), default="contacts",
                   help="disc colour: contact count or normal load")
    v.add_argument("--collisions", action=argparse.BooleanOptionalAction, default=None,
                   help="spatio-temporal collision plot beside the box (default: on for N > 1)")
    v.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from .. import Scene
    from ..runtime import ensure_init
    from .frames import parse_size
    from .video import animate, video_format

    size = parse_size(args.size)
    video_format(args.output)
    ensure_init()
    scene = Scene(particles=args.particles, height=args.height, velocity=args.velocity, kt=args.kt,
                  eta_t=args.eta_t, rotation=args.rotation, box_length=args.box_length,
                  perturb=args.perturb, seed=args.seed)
    timing = animate(scene, args.output, t_end=args.t_end, every=args.every, fps=args.fps,
                     duration=args.duration, size=size, color_by=args.color_by, t_start=args.t_start,
                     collisions=args.collisions, progress=args.progress)
    print(timing.summary())
    return 0
