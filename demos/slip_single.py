"""One particle, h = 1.56: the slip at small and at large v (paper Fig 1f).

Writes renders/demo_slip_small_v.gif (v = 0.01), renders/demo_slip_large_v.gif (v = 3.5)
and renders/demo_slip_trajectory.png: the particle's path over the last wall period in
the frame of the wall that traps it, an upper-wall trap turned by half a turn onto the
equivalent lower-wall trap (the paper: symmetric about x = 1.5 at small v, shifted to the
right at large v).
"""
from _common import arguments, path, report, save

args = arguments(__doc__)
import taifric as tf
from taifric import render

H = 1.56
runs = {  # v: (t_end, record spacing, frame spacing)
    0.01: (400.0, 0.05, 1.0),
    3.5: (60.0, 0.002, 0.01),
}
if args.smoke:
    runs = {0.01: (10.0, 0.05, 1.0), 3.5: (1.0, 0.002, 0.1)}
frames = 10 if args.smoke else 150
size = (240, 180) if args.smoke else (320, 240)

from taifric.render import figure
fig = figure((640, 360))
axes = fig.subplots(1, 2, sharey=True)
for (v, (t_end, spacing, every)), ax, name in zip(runs.items(), axes, ("small", "large")):
    scene = tf.Scene(particles=1, height=H, velocity=v)
    # at v = 3.5 the path is recorded every 0.002: a time step that divides it
    rec = render.record(scene, t_end + spacing, spacing, progress=args.progress,
                        **({"dt": 1e-3} if spacing < 5e-3 else {}))
    t_start = t_end - frames * every
    report(render.animate(scene, path(args, f"demo_slip_{name}_v.gif"), t_end=t_end, t_start=t_start,
                          every=every, fps=15, size=size, recording=rec, progress=args.progress))
    # last wall period, in the frame of the trapping wall
    period = 1.0 / v
    keep = rec.times >= rec.times[-1] - period
    x = rec.positions[keep, 0, 0]
    V = (x[-1] - x[0]) / (rec.times[keep][-1] - rec.times[keep][0])
    upper = V > 0.5 * v
    y = rec.positions[keep, 0, 1]
    if upper:  # upper-wall trap: subtract the wall's motion and its offset, then map it onto
        # the equivalent lower-wall trap by the model's half-turn symmetry (x -> 3 - x, y -> h - y)
        x = 3.0 - render.wrap_x(x - rec.X[keep] - scene.upper_offset, scene.length)
        y = H - y
    xw = render.wrap_x(x, scene.length)
    ax.scatter(xw, y, c=rec.times[keep], s=2, cmap="viridis")
    ax.axvline(1.5, color="k", lw=0.6, ls="--")
    ax.set_xlim(1.3, 1.7)
    ax.set_xlabel("x in the trapping wall's frame")
    ax.set_title(f"v = {v:g}: {'upper' if upper else 'lower'}-wall trap\n"
                 f"V/v = {V / v:.2f}, <x> = {xw.mean():.3f}", fontsize=8)
    print(f"v = {v}: {'upper' if upper else 'lower'}-wall trap, V/v = {V / v:.3f}, "
          f"mean x = {xw.mean():.3f}")
axes[0].set_ylabel("y")
fig.suptitle(f"one particle, h = {H}: path over the last wall period", fontsize=10)
fig.tight_layout()
save(fig, path(args, "demo_slip_trajectory.png"))
