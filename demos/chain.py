"""Ten-particle chain (paper Fig 8: N = 10, L = 10, h = 1.3, v = 0.03), random initial velocities.

Writes renders/demo_chain.mp4 and .gif (the box with the spatio-temporal collision plot
growing beside it), renders/chain_collisions.png (like Fig 8c) and
renders/chain_trajectories.png (x̃_i(t) with the (3/7) v t line, like Fig 8b).
"""
import numpy as np

from _common import arguments, path, report, save

args = arguments(__doc__)
import taifric as tf
from taifric import render

base = tf.Scene(particles=10, box_length=10, height=1.3, velocity=0.03)
# The default start (x_i = 1.05 + i, identical velocities) is symmetric under a shift by one
# wall period: all ten discs then move as one and never collide. Seeded random initial
# velocities break the symmetry (positions unchanged: at h = 1.3 they barely fit).
pos, vel, *_ = base.initial_state()
rng = np.random.default_rng(0)
scene = base.replace(initial=tf.InitialState.make(pos, vel + rng.uniform(-0.05, 0.05, vel.shape)))
if args.smoke:
    t_end, t_start, every, size, gif_size = 20.0, 10.0, 1.0, (320, 180), (320, 180)
else:
    t_end, t_start, every, size, gif_size = 2500.0, 2200.0, 2.0, (640, 360), (320, 180)
rec = render.record(scene, t_end + 0.5, 0.5, progress=args.progress)
V = (rec.positions[-1, :, 0] - rec.positions[len(rec.times) // 2, :, 0]) / (rec.times[-1] - rec.times[len(rec.times) // 2])
print(f"V/v over the second half: mean {V.mean() / 0.03:.3f} (paper: 3/7 = {3 / 7:.3f})")
report(render.animate(scene, path(args, "demo_chain.mp4"), t_end=t_end, t_start=t_start, every=every,
                      fps=15, size=size, recording=rec, progress=args.progress),
       render.animate(scene, path(args, "demo_chain.gif"), t_end=t_end, t_start=t_start, every=every,
                      fps=15, size=gif_size, recording=rec, progress=args.progress))
save(render.collision_plot(rec, t_range=(max(0.0, t_end - 500.0), t_end), size=(480, 640)),
     path(args, "chain_collisions.png"))
save(render.trajectory_plot(rec, ratio=3 / 7), path(args, "chain_trajectories.png"))
