"""One particle that rolls (paper Fig 9): K_t = 0, η_t = 0.1 η, rotation on, h = 1.64, v = 0.05.

The disc rolls between the walls at V = v/2 (spin marker drawn). Writes renders/demo_rolling.gif.
"""
from _common import arguments, path, report

args = arguments(__doc__)
import taifric as tf
from taifric import render

v = 0.05
scene = tf.Scene(particles=1, height=1.64, velocity=v, kt=0.0, eta_t=0.1 * 83.9, rotation=True)
if args.smoke:
    t_end, t_start, every, size = 10.0, 5.0, 0.5, (240, 180)
else:
    t_end, t_start, every, size = 500.0, 350.0, 1.0, (320, 240)
rec = render.record(scene, t_end + 0.25, 0.25, progress=args.progress)
half = len(rec.times) // 2
V = (rec.positions[-1, 0, 0] - rec.positions[half, 0, 0]) / (rec.times[-1] - rec.times[half])
print(f"V/v over the second half: {V / v:.3f} (paper: 1/2)")
report(render.animate(scene, path(args, "demo_rolling.gif"), t_end=t_end, t_start=t_start, every=every,
                      fps=15, size=size, recording=rec, progress=args.progress))
