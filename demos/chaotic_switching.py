"""One particle above the critical height (h = 1.75 > h_c): chaotic switching (paper Fig 2).

Writes renders/demo_switching.gif and renders/demo_switching.png (z(t) and F(t): the
particle switches intermittently between z ≈ 0.8 and z ≈ 0.95).
"""
import numpy as np

from _common import arguments, path, report, save

args = arguments(__doc__)
import taifric as tf
from taifric import render

v = 0.1
scene = tf.Scene(particles=1, height=1.75, velocity=v)
if args.smoke:
    t_end, t_start, every, size = 10.0, 5.0, 0.5, (240, 180)
else:
    t_end, t_start, every, size = 1000.0, 850.0, 1.0, (320, 240)
rec = render.record(scene, t_end + 0.1, 0.1, progress=args.progress)
report(render.animate(scene, path(args, "demo_switching.gif"), t_end=t_end, t_start=t_start, every=every,
                      fps=15, size=size, recording=rec, progress=args.progress))
from taifric.render import figure
fig = figure((640, 400))
az, aF = fig.subplots(2, 1, sharex=True)
az.plot(rec.times, rec.positions[:, 0, 1], lw=0.5)
for z in (0.8, 0.95):
    az.axhline(z, color="k", lw=0.5, ls="--")
az.set_ylabel("z(t)")
aF.plot(rec.times, rec.F, lw=0.5)
aF.set_ylabel("F(t)")
aF.set_xlabel("t")
aF.set_ylim(np.percentile(rec.F, [0.5, 99.5]) * 1.2)
az.set_title(f"one particle, h = 1.75, v = {v}", fontsize=9)
fig.tight_layout()
save(fig, path(args, "demo_switching.png"))
