"""Ten-particle chain (paper Fig 8: N = 10, L = 10, h = 1.3, v = 0.03), random start.

Writes renders/demo_chain.mp4 and .gif (the box with the spatio-temporal collision plot
growing beside it, over the 300 time units with the most collisions),
renders/chain_collisions.png (like Fig 8c, every collision of the run) and
renders/chain_trajectories.png (x̃_i(t) with the (3/7) v t line, like Fig 8b).
"""
import numpy as np

from _common import arguments, path, report, save

args = arguments(__doc__)
import taifric as tf
from taifric import render

base = tf.Scene(particles=10, box_length=10, height=1.3, velocity=0.03)
# The default start (x_i = 1.05 + i, y = h/2, equal velocities) is symmetric under a shift by
# one wall period: all ten discs then move as one and never collide (random initial
# velocities alone do not help: the violent start erases them). So each disc starts near
# the spot of least overlap of its cell (x = 1.5 + i, y = 0.58 at h = 1.3), moved by a
# seeded random amount.
rng = np.random.default_rng(0)
pos = np.c_[1.5 + np.arange(10) + rng.uniform(-0.1, 0.1, 10), 0.58 + rng.uniform(-0.03, 0.03, 10)]
scene = base.replace(initial=tf.InitialState.make(pos, np.full((10, 2), -0.05)))
if args.smoke:
    t_end, window, every, size, gif_size = 20.0, 10.0, 1.0, (320, 180), (320, 180)
else:
    t_end, window, every, size, gif_size = 2500.0, 300.0, 2.0, (640, 360), (320, 180)
rec = render.record(scene, t_end + 0.5, 0.5, progress=args.progress)
half = len(rec.times) // 2
V = (rec.positions[-1, :, 0] - rec.positions[half, :, 0]) / (rec.times[-1] - rec.times[half])
print(f"V/v over the second half: mean {V.mean() / 0.03:.3f} (paper: 3/7 = {3 / 7:.3f})")
# animate the stretch of the run with the most contact events (here the chain settles into
# a collision-free lockstep after some hundreds of time units)
starts = np.arange(0.0, t_end - window + every / 2, every)
if len(rec.events):
    begins = np.sort(rec.events[rec.events[:, 2] > 0, 0])
    counts = np.searchsorted(begins, starts + window) - np.searchsorted(begins, starts)
    t_start = float(starts[int(np.argmax(counts))])
else:
    t_start = t_end - window
t_stop = t_start + window
print(f"{len(rec.events)} contact events; animating t in [{t_start:g}, {t_stop:g}]")
t_run, t_end = t_end, t_stop
last = float(rec.events[:, 0].max()) if len(rec.events) else t_run
report(render.animate(scene, path(args, "demo_chain.mp4"), t_end=t_end, t_start=t_start, every=every,
                      fps=15, size=size, recording=rec, progress=args.progress),
       render.animate(scene, path(args, "demo_chain.gif"), t_end=t_end, t_start=t_start, every=every,
                      fps=15, size=gif_size, recording=rec, progress=args.progress))
save(render.collision_plot(rec, t_range=(0.0, min(t_run, last + 50.0)), size=(480, 640)),
     path(args, "chain_collisions.png"))
save(render.trajectory_plot(rec, ratio=3 / 7), path(args, "chain_trajectories.png"))
