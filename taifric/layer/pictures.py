"""Pictures of a sheared layer: snapshots and animations of many discs (coloured by v_x or by
contact count), velocity and density profiles, ⟨F⟩ against v. Matplotlib (Agg) only: many
discs are drawn as one EllipseCollection (one artist, moved per frame), so 10^4 discs cost
about as much as 10. The small-N renderer (taifric.render) is untouched.

Coordinates as in the engine: x̃ is wrapped into the box [1, 1 + L) for drawing; the walls'
semicircles at (1 + j, 0) and (1 + j + s + X, h).
"""
from __future__ import annotations

import numpy as np

from ..errors import ParameterError

COLOUR_BY = ("velocity", "contacts")


def _figure(box_length, height, width_px=960):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    aspect = (height + 0.4) / box_length
    w = width_px / 100
    fig, ax = plt.subplots(figsize=(w, max(1.2, w * aspect + 0.5)), dpi=100)
    ax.set_xlim(1, 1 + box_length)
    ax.set_ylim(-0.6, height + 0.6)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    fig.subplots_adjust(0.01, 0.02, 0.88, 0.98)
    return fig, ax


def _walls(ax, scene, X, height):
    from matplotlib.collections import EllipseCollection
    L = scene.length
    lower = np.arange(0, int(L) + 1) + 1.0
    upper = (np.arange(-1, int(L) + 1) + scene.upper_offset + X) % L + 1.0
    d = 2 * scene.wall_radius
    cols = []
    for xs, y in ((lower, 0.0), (upper, height)):
        c = EllipseCollection(np.full(len(xs), d), np.full(len(xs), d), np.zeros(len(xs)), units="x",
                              offsets=np.c_[xs, np.full(len(xs), y)], offset_transform=ax.transData,
                              facecolors="0.6", edgecolors="none")
        ax.add_collection(c)
        cols.append(c)
    return cols


def _colours(values, colour_by, v_scale):
    import matplotlib
    if colour_by == "velocity":
        norm = matplotlib.colors.Normalize(-0.1 * v_scale, 1.1 * v_scale)
        return matplotlib.colormaps["viridis"](norm(values)), norm, "viridis"
    norm = matplotlib.colors.Normalize(0, 6)
    return matplotlib.colormaps["plasma"](norm(values)), norm, "plasma"


def snapshot(scene, positions, values, path, X=0.0, height=None, colour_by="velocity", v_scale=None,
             width_px=960, title=None):
    """One picture: discs at ``positions`` [N, 2] coloured by ``values`` (v_x or contact counts)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection
    if colour_by not in COLOUR_BY:
        raise ParameterError("colour_by", f"got {colour_by!r}", ", ".join(COLOUR_BY))
    h = scene.height if height is None else height
    fig, ax = _figure(scene.length, h, width_px)
    _walls(ax, scene, X, h)
    radii = scene.radii_array()
    x = (positions[:, 0] - 1.0) % scene.length + 1.0
    colours, norm, cmap = _colours(values, colour_by, v_scale or max(abs(scene.velocity[-1]), 1e-9))
    discs = EllipseCollection(2 * radii, 2 * radii, np.zeros(len(radii)), units="x", offsets=np.c_[x, positions[:, 1]],
                              offset_transform=ax.transData, facecolors=colours, edgecolors="none")
    ax.add_collection(discs)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cax = fig.add_axes([0.9, 0.1, 0.02, 0.8])
    fig.colorbar(sm, cax=cax, label="v_x" if colour_by == "velocity" else "contacts")
    if title:
        ax.set_title(title, fontsize=9)
    fig.savefig(path)
    plt.close(fig)
    return path


def animate(scene, frames, path, fps=12, colour_by="velocity", width_px=640):
    """A gif of ``frames``: a list of (positions [N, 2], values [N], X, h)."""
    import imageio.v2 as imageio
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection
    if not frames:
        raise ParameterError("frames", "none recorded", ">= 1")
    h_max = max(f[3] for f in frames)
    fig, ax = _figure(scene.length, h_max, width_px)
    radii = scene.radii_array()
    v_scale = max(abs(scene.velocity[-1]), 1e-9)
    discs = EllipseCollection(2 * radii, 2 * radii, np.zeros(len(radii)), units="x", offsets=np.zeros((len(radii), 2)),
                              offset_transform=ax.transData, edgecolors="none")
    ax.add_collection(discs)
    images = []
    walls = None
    for pos, values, X, h in frames:
        if walls is not None:
            for c in walls:
                c.remove()
        walls = _walls(ax, scene, X, h)
        discs.set_offsets(np.c_[(pos[:, 0] - 1.0) % scene.length + 1.0, pos[:, 1]])
        discs.set_facecolors(_colours(values, colour_by, v_scale)[0])
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
    plt.close(fig)
    imageio.mimsave(path, images, duration=1.0 / fps, loop=0)
    return path


def profile_plot(observables, velocities, path, labels=None):
    """v_x(y)/v and ρ(y) of each replica (last stage), side by side."""
    import matplotlib.pyplot as plt
    y = observables["profile_y"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3.4), dpi=100, sharey=True)
    for r in range(observables["velocity_profile"].shape[0]):
        lab = labels[r] if labels else f"v = {velocities[r]:g}"
        a.plot(observables["velocity_profile"][r, -1] / velocities[r], y, ".-", label=lab)
        b.plot(observables["density_profile"][r, -1], y, ".-", label=lab)
    a.set_xlabel("⟨v_x⟩(y) / v")
    a.set_ylabel("y")
    b.set_xlabel("ρ(y) (disc centres per unit area)")
    a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def friction_plot(curves, path):
    """⟨F⟩/L against v, log-log, one curve per label: curves = {label: (v [k], F [k])}."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.6), dpi=100)
    for label, (v, F) in curves.items():
        ax.loglog(v, F, "o-", label=label)
    ax.set_xlabel("v")
    ax.set_ylabel("⟨F⟩ / L")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
