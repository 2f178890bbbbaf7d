"""A sheared granular layer between the rough walls (many discs, taifric.layer): ⟨F⟩ against v.

The usual granular shear cell: the upper wall free in y under a normal load P = p L (p per
wall period), driven in x at v. For layers of a few thicknesses (N = packing.capacity(L, h0)
discs packed below h0, then pressed by the wall), one ensemble per thickness with one replica
per v; writes under renders/layer/: friction.png (⟨F⟩/L against v), FRICTION.md (the table,
with μ, the mean h in the window (dilatancy), z and the collision rate), profiles.png
(v_x(y)/v and ρ(y)), snapshot.png (discs coloured by v_x), layer.gif (discs coloured by
contact count, well under a few MB). ``--smoke``: tiny sizes for CI.
"""
import time

import numpy as np

from _common import arguments, path

args = arguments(__doc__)
import os

import taifric as tf
from taifric.layer import LayerSimulation, pictures
from taifric.layer.packing import capacity

out = os.path.join(args.out, "layer")
os.makedirs(out, exist_ok=True)
if args.smoke:
    L, heights, velocities, t_end, frames_every = 8.0, (3.0,), (0.03, 0.3), 4.0, 0.1
else:
    L, heights, velocities, t_end, frames_every = 30.0, (3.0, 4.5, 6.0), (0.003, 0.01, 0.03, 0.1, 0.3), 100.0, 0.5
PRESSURE = 2.0  # normal load per wall period

curves, rows, last = {}, [], None
t0 = time.time()
for h in heights:
    n = capacity(L, h, 0.425)
    base = tf.Scene(particles=n, box_length=L, height=h, seed=1, normal_load=PRESSURE * L)
    scenes = [base.replace(velocity=v) for v in velocities]
    sim = LayerSimulation(scenes, tf.Protocol(t_end=t_end), observe=("profiles", "coordination", "collisions"),
                          record=("height",), record_every=t_end / 200)
    res = sim.run(progress=args.progress)
    F = res.F_mean / L
    curves[f"N = {n} (h0 = {h:g})"] = (np.array(velocities), F)
    window = res.times >= t_end / 2
    for r, v in enumerate(velocities):
        rows.append((h, n, v, F[r], res.N_mean[r] / L, res.mu[r], res.series["height"][r, window, 0].mean(),
                     res.observables["coordination"][r, -1], res.observables["collision_rate"][r, -1],
                     res.status[r]))
    last = (sim, res, scenes)
elapsed = time.time() - t0
pictures.friction_plot(curves, os.path.join(out, "friction.png"))
sim, res, scenes = last
pictures.profile_plot(res.observables, list(velocities), os.path.join(out, "profiles.png"))
state = sim.state()
r = len(velocities) - 1
pictures.snapshot(scenes[r], state["positions"][r], state["velocities"][r, :, 0], os.path.join(out, "snapshot.png"),
                  X=state["wall"][r, 0], height=state["wall"][r, 5], title=f"v = {velocities[r]}, t = {t_end:g}: discs coloured by v_x")
with open(os.path.join(out, "FRICTION.md"), "w") as f:
    f.write(f"# Sheared layer: ⟨F⟩ against v (demos/sheared_layer.py{' --smoke' if args.smoke else ''})\n\n"
            f"L = {L:g}, upper wall under the normal load P = {PRESSURE:g} L (mass 5), N = packing.capacity(L, h0) "
            f"discs of r1 = 0.425 (frictionless: K_t = η_t = 0), one run of t = {t_end:g} per v, averaged over "
            f"the second half; dt = {sim.dt}; {elapsed:.0f} s on 2 shared cores.\n\n"
            "| h0 | N | v | ⟨F⟩/L | ⟨N⟩/L | μ | ⟨h⟩ | z (contacts per disc) | collisions per disc per time | status |\n"
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n")
    for h, n, v, F, N, mu, hm, z, c, st in rows:
        f.write(f"| {h:g} | {n} | {v:g} | {F:.4g} | {N:.4g} | {mu:.3g} | {hm:.4f} | {z:.2f} | {c:.3g} | {st} |\n")
print(open(os.path.join(out, "FRICTION.md")).read())

# an animation (contact counts) and a loaded wall (dilatancy)
h = heights[0]
n = capacity(L, h, 0.425)
loaded = tf.Scene(particles=n, box_length=L, height=h, velocity=velocities[-1], normal_load=PRESSURE * L, seed=1)
t_anim = 5.0 if args.smoke else 40.0
sim = LayerSimulation(loaded, tf.Protocol(t_end=t_anim), record=("position", "contacts", "X", "height"),
                      record_every=frames_every)
res = sim.run()
pos = res.series["position"][0].reshape(len(res.times), -1, 2)
frames = [(pos[k], res.series["contacts"][0, k], res.series["X"][0, k, 0], res.series["height"][0, k, 0])
          for k in range(len(res.times))]
gif = pictures.animate(loaded, frames, os.path.join(out, "layer.gif"), colour_by="contacts",
                       width_px=480 if args.smoke else 640)
hs = res.series["height"][0, :, 0]
print(f"loaded wall P = {PRESSURE * L:g}: h from {hs[0]:.3f} to {hs[-1]:.3f} (min {hs.min():.3f}, max {hs.max():.3f}); "
      f"{gif}: {os.path.getsize(gif) / 1024:.0f} KiB")
