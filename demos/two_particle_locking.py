"""Two particles, h = 1.46, v = 0.02: locking and collisions (paper Fig 6).

The paper reports V = (2/3) v there. From the paper's start this engine reaches another
locked state (both discs in upper-wall traps, V = v) and the discs collide only now and
then (t ≈ 52-61, 402-411, ...): the script prints the V/v it found.
Writes renders/demo_locking.gif (t in [0, 150]: the settling and the first long collision;
box, F(t) and the collision plot) and renders/demo_locking.png (x̃_1, x̃_2 with the
(2/3) v t line for reference, and d(t): d < 0 at collisions, over the whole run).
"""
import numpy as np

from _common import arguments, path, report, save

args = arguments(__doc__)
import taifric as tf
from taifric import render

v = 0.02
scene = tf.Scene(particles=2, height=1.46, velocity=v)
if args.smoke:
    t_end, t_start, every, size = 10.0, 5.0, 0.5, (240, 180)
else:
    t_end, t_start, every, size = 2500.0, 0.0, 1.0, (320, 240)
rec = render.record(scene, t_end + 0.25, 0.25, progress=args.progress)
report(render.animate(scene, path(args, "demo_locking.gif"), t_end=t_start + 150 * every if not args.smoke
                      else t_end, t_start=t_start, every=every,
                      fps=15, size=size, recording=rec, progress=args.progress))
half = len(rec.times) // 2
V = (rec.positions[-1, :, 0] - rec.positions[half, :, 0]) / (rec.times[-1] - rec.times[half])
print(f"V/v over the second half: {np.round(V / v, 3)} (paper: 2/3)")
from taifric.render import figure
fig = figure((640, 480))
ax, ad = fig.subplots(2, 1, sharex=True)
render.trajectory_plot(rec, ratio=2 / 3, ax=ax)
ad.plot(rec.times, rec.gaps[:, 0], lw=0.5)
ad.axhline(0.0, color="k", lw=0.5)
ad.set_ylabel("d(t)")
ad.set_xlabel("t")
fig.tight_layout()
save(fig, path(args, "demo_locking.png"))
