"""Frames: a recording of one replica -> renderer-agnostic frame descriptions -> pixels.

Three layers, each usable alone (the physics never knows about drawing):

- :class:`Recording`: what the simulation recorded for one replica (decimated inside the
  kernel every ``record_every`` time units) plus its scene. :func:`record` runs it.
- :func:`describe`: one frame as plain data (:class:`FrameDescription`): discs with
  their periodic images, wall outlines, box, texts, the F(t) trace so far, the collision
  segments so far. No matplotlib here: another renderer can consume it.
- :class:`FrameRenderer`: draws descriptions with matplotlib's Agg canvas (no display,
  no GPU). The figure and its artists are built once; every frame only moves them.
  :meth:`FrameRenderer.project` maps simulation coordinates to image pixels.

Coordinates: box coordinates as in the engine, x in [1, 1 + L), y up; the lower wall's
semicircle centres at (1 + c, 0), the upper wall's at (1 + c + s + X(t), h).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from ..errors import ParameterError, check_positive
from ..geometry import BOX_ORIGIN

COLOR_BY = ("contacts", "force")
#: recorded quantities a recording needs (contacts, contact_load: the kernel's per-particle contact
#: count and Σ |f_n|, the colour of a disc; the force law is not written again here)
RECORDED = ("F", "X", "wall_velocity", "position", "velocity", "angle", "gap", "contacts", "contact_load")
#: contact counts above this share the top colour
MAX_CONTACTS_COLOURED = 4


# ---------------------------------------------------------------------------- recording
@dataclasses.dataclass
class Recording:
    """Decimated record of one replica. Shapes: times [T], positions [T, N, 2] (x̃
    unwrapped, y), velocities [T, N, 2], angles [T, N], F [T], X [T], wall_velocity [T],
    gaps [T, N(N-1)/2], events [E, 3] rows (t, pair, +1 begins / -1 ends), contacts [T, N]
    and loads [T, N] (the kernel's record columns contacts, contact_load; NaN if not recorded)."""

    scene: object
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    angles: np.ndarray
    F: np.ndarray
    X: np.ndarray
    wall_velocity: np.ndarray
    gaps: np.ndarray
    events: np.ndarray
    t_end: float
    simulate_seconds: float = 0.0
    contacts: Optional[np.ndarray] = None
    loads: Optional[np.ndarray] = None

    @property
    def particles(self) -> int:
        return self.positions.shape[1]

    @property
    def record_every(self) -> float:
        return float(self.times[1] - self.times[0]) if len(self.times) > 1 else self.t_end

    @staticmethod
    def from_result(scene, result, replica: int = 0) -> "Recording":
        """Build from a :class:`taifric.Result` recorded with (at least) F, X and position."""
        s = result.series
        for q in ("F", "X", "position"):
            if q not in s:
                raise ParameterError("record", f"result lacks {q!r}", "F, X, position recorded")
        n = scene.particles
        T = len(result.times)
        pos = s["position"][replica].reshape(T, n, 2)
        vel = s["velocity"][replica].reshape(T, n, 2) if "velocity" in s else np.zeros((T, n, 2))
        ang = s["angle"][replica] if "angle" in s else np.zeros((T, n))
        wv = s["wall_velocity"][replica, :, 0] if "wall_velocity" in s else \
            np.gradient(s["X"][replica, :, 0], result.times) if T > 1 else np.zeros(T)
        gaps = s["gap"][replica] if "gap" in s else np.zeros((T, 0))
        ev = result.events[replica] if result.events else np.zeros((0, 3))
        missing = np.full((T, n), np.nan)
        return Recording(scene=scene, times=np.asarray(result.times, float), positions=pos,
                         velocities=vel, angles=ang, F=s["F"][replica, :, 0], X=s["X"][replica, :, 0],
                         wall_velocity=wv, gaps=gaps, events=np.asarray(ev, float),
                         t_end=float(result.stage_times[-1, 2]),
                         contacts=s["contacts"][replica] if "contacts" in s else missing,
                         loads=s["contact_load"][replica] if "contact_load" in s else missing)


def record(scene, t_end: float, every: float, progress: bool = False, **simulation_options) -> Recording:
    """Run ``scene`` to ``t_end``, recording every ``every`` time units inside the kernel
    (with collision events for N > 1). Extra keywords go to :class:`taifric.Simulation`."""
    import time

    from ..simulation import Protocol, Simulation

    check_positive("t_end", t_end)
    check_positive("every", every)
    if every > t_end:
        raise ParameterError("every", f"{every} longer than the run ({t_end})", f"(0, {t_end}]")
    sim = Simulation(scene, Protocol(t_end=float(t_end), average_from=0.0), record=RECORDED, record_every=every,
                     collisions=scene.particles > 1, **simulation_options)
    if abs(sim.rec_every * sim.dt - every) > 1e-9 * max(1.0, every):
        raise ParameterError("every", f"{every} is not a multiple of dt = {sim.dt}", f"multiples of {sim.dt}")
    t0 = time.perf_counter()
    res = sim.run(progress=progress)
    rec = Recording.from_result(scene, res)
    rec.simulate_seconds = time.perf_counter() - t0
    if res.status[0] != "ok":
        import warnings
        warnings.warn(f"simulation stopped at t = {res.stop_time[0]:.4g}: {res.status[0]}", stacklevel=2)
    return rec


def wrap_x(x, length):
    """Unwrapped x̃ -> box coordinate in [1, 1 + L)."""
    return BOX_ORIGIN + np.mod(np.asarray(x) - BOX_ORIGIN, length)


def pair_list(n: int):
    """(i, j) of every pair index, i < j row-major (the engine's order)."""
    i, j = np.triu_indices(n, 1)
    return np.stack([i, j], axis=1)


# ---------------------------------------------------------------------------- contacts
def semicircle_centres(scene, X: float, x_lo: float, x_hi: float, wall: int):
    """Centres (x, y) [M, 2] and radii [M] of wall ``wall`` (0 lower, 1 upper) whose
    circles reach into [x_lo, x_hi]."""
    w = scene.walls()[wall]
    L = scene.length
    c = np.asarray(w.centres, float) + BOX_ORIGIN
    y = np.asarray(w.heights, float)
    r = np.asarray(w.radii, float)
    if wall == 1:
        c = c + scene.upper_offset + X
        y = y + scene.height
    rmax = float(r.max())
    j0 = math.floor((x_lo - rmax - c.max()) / L)
    j1 = math.ceil((x_hi + rmax - c.min()) / L)
    js = np.arange(j0, j1 + 1)
    cx = (c[None, :] + js[:, None] * L).ravel()
    cy = np.broadcast_to(y, (len(js), len(y))).ravel()
    rr = np.broadcast_to(r, (len(js), len(r))).ravel()
    keep = (cx + rr >= x_lo) & (cx - rr <= x_hi)
    order = np.argsort(cx[keep])
    return np.stack([cx[keep], cy[keep]], axis=1)[order], rr[keep][order]


# ---------------------------------------------------------------------------- description
@dataclasses.dataclass(frozen=True)
class Disc:
    """One drawn disc: a particle or one of its periodic images."""

    particle: int
    x: float
    y: float
    radius: float
    value: float          # colour value (contact count or load)
    angle: Optional[float]  # spin marker angle, None when rotation is off
    image: int            # 0 the particle, -1/+1 its image shifted by -L/+L


@dataclasses.dataclass(frozen=True)
class FrameDescription:
    """Everything one frame shows, as plain data (renderer-agnostic)."""

    time: float
    velocity: float
    force: float
    view: tuple            # (x0, x1, y0, y1) of the box panel, data units
    box: tuple             # (x0, x1): the periodic box [1, 1 + L)
    lower_outline: np.ndarray  # [P, 2] polygon of the lower wall
    upper_outline: np.ndarray  # [P, 2] polygon of the upper wall
    discs: tuple           # Disc, ...
    trace: tuple           # (t [k], F [k]) up to now
    color_by: str
    collision_segments: Optional[np.ndarray] = None  # [S, 2, 2] up to now ((x, t), (x, t))


def wall_outline(centres, radii, y_far, upper: bool, points_per_arc: int = 24):
    """Closed polygon of a row of semicircles, filled towards y_far (below for the lower
    wall, above for the upper)."""
    phi = np.linspace(np.pi, 0.0, points_per_arc) if not upper else np.linspace(np.pi, 2 * np.pi, points_per_arc)
    pts = [np.stack([c[0] + r * np.cos(phi), c[1] + r * np.sin(phi)], axis=1) for c, r in zip(centres, radii)]
    arcs = np.concatenate(pts) if pts else np.zeros((0, 2))
    x0, x1 = arcs[0, 0], arcs[-1, 0]
    return np.concatenate([[[x0, y_far]], arcs, [[x1, y_far]]])


def state_view(scene, margin: float = 0.3):
    """(x0, x1, y0, y1) of the box panel: the box [1, 1 + L) with ``margin``, the channel."""
    return (BOX_ORIGIN - margin, BOX_ORIGIN + scene.length + margin, -0.12, scene.height + 0.12)


def describe_state(scene, positions, X: float, values=None, angles=None, view=None, time: float = 0.0,
                   velocity: float = 0.0, force: float = math.nan, color_by: str = "contacts",
                   trace=(np.zeros(0), np.zeros(0)), collision_segments=None,
                   wall_depth: float = 1.0) -> "FrameDescription":
    """One instant as a :class:`FrameDescription`: both walls' outlines (the upper wall at
    offset s + X, from the scene's own walls) and every disc with the periodic images that
    reach into the view. positions [N, 2] (x̃ unwrapped, y); values [N]: colour values
    (e.g. the recorded contact counts), NaN when None; angles [N] or None (no spin marker);
    wall_depth: how far beyond the view the walls are filled."""
    view = state_view(scene) if view is None else view
    L = scene.length
    r1 = scene.particle_radius
    r2 = scene.wall_radius
    positions = np.asarray(positions, float).reshape(-1, 2)
    n = len(positions)
    values = np.full(n, np.nan) if values is None else np.asarray(values, float)
    outlines = []
    for w, y_far in ((0, view[2] - wall_depth), (1, view[3] + wall_depth)):
        cen, rad = semicircle_centres(scene, X if w else 0.0, view[0] - r2, view[1] + r2, w)
        outlines.append(wall_outline(cen, rad, y_far, upper=bool(w)))
    discs = []
    xw = wrap_x(positions[:, 0], L)
    for i in range(n):
        ang = float(angles[i]) if angles is not None else None
        for image in (0, -1, 1):
            x = float(xw[i] + image * L)
            if image and not (x + r1 > view[0] and x - r1 < view[1]):
                continue
            discs.append(Disc(i, x, float(positions[i, 1]), r1, float(values[i]), ang, image))
    return FrameDescription(time=float(time), velocity=float(velocity), force=float(force), view=view,
                            box=(BOX_ORIGIN, BOX_ORIGIN + L), lower_outline=outlines[0], upper_outline=outlines[1],
                            discs=tuple(discs), trace=trace, color_by=color_by, collision_segments=collision_segments)


def colour_scale(color_by: str, value_range=(0.0, float(MAX_CONTACTS_COLOURED))):
    """(cmap, norm) of the disc colours: one colour per contact count 0 … MAX_CONTACTS_COLOURED+,
    or the plasma map over ``value_range`` of the load."""
    from matplotlib import colormaps, colors
    if color_by == "contacts":
        cmap = colors.ListedColormap(["#d9d9d9", "#4c9be8", "#2ca02c", "#ff9f1c", "#d62728"])
        return cmap, colors.BoundaryNorm(np.arange(-0.5, MAX_CONTACTS_COLOURED + 1.0), cmap.N)
    return colormaps["plasma"], colors.Normalize(*value_range, clip=True)


def draw_state(ax, desc: "FrameDescription", y_offset: float = 0.0, cmap=None, norm=None,
               wall_face="#9a9a9a", wall_edge="#4d4d4d", disc_edge="#1a1a1a"):
    """Draw a description's walls and discs on a matplotlib axes (a static picture, e.g. a
    figure panel), shifted up by ``y_offset``; discs coloured by value through cmap/norm
    (white without). Returns the axes."""
    from matplotlib.patches import Circle, Polygon
    shift = np.array([0.0, y_offset])
    for outline in (desc.lower_outline, desc.upper_outline):
        ax.add_patch(Polygon(outline + shift, closed=True, facecolor=wall_face, edgecolor=wall_edge, lw=0.6,
                             zorder=1))
    for d in desc.discs:
        face = cmap(norm(d.value)) if cmap is not None and np.isfinite(d.value) else "white"
        ax.add_patch(Circle((d.x, d.y + y_offset), d.radius, facecolor=face, edgecolor=disc_edge, lw=0.8,
                            alpha=1.0 if d.image == 0 else 0.5, zorder=3))
        if d.angle is not None:
            ax.plot([d.x, d.x + d.radius * math.cos(d.angle)],
                    [d.y + y_offset, d.y + y_offset + d.radius * math.sin(d.angle)], "k-", lw=0.8, zorder=4)
    return ax


class FrameSource:
    """Turns a :class:`Recording` into :class:`FrameDescription` objects.

    frame_every: record rows per frame (frames at rows 0, k, 2k, ...); t_start: first
    frame time; t_stop: last frame time (default: the end of the recording); color_by:
    "contacts" or "force"; collisions: include the spatio-temporal
    collision segments (N > 1), at most ``collision_rows`` sampled times over the frames'
    time range (lines stay apart in the panel).
    """

    def __init__(self, recording: Recording, frame_every: int = 1, t_start: float = 0.0,
                 color_by: str = "contacts", collisions: bool = False, margin: float = 0.3,
                 collision_rows: int = 120, t_stop: Optional[float] = None):
        if color_by not in COLOR_BY:
            raise ParameterError("color_by", f"unknown {color_by!r}", ", ".join(COLOR_BY))
        if int(frame_every) != frame_every or frame_every < 1:
            raise ParameterError("every", f"{frame_every} record rows per frame", "integers >= 1")
        self.rec = recording
        self.scene = recording.scene
        self.color_by = color_by
        self.margin = float(margin)
        T = len(recording.times)
        first = int(np.searchsorted(recording.times, t_start - 1e-9))
        self.rows = np.arange(first, T, int(frame_every))
        if t_stop is not None:
            self.rows = self.rows[recording.times[self.rows] <= t_stop + 1e-9]
        if len(self.rows) == 0:
            raise ParameterError("t_start", f"{t_start} after the last record", f"[0, {recording.times[-1]}]")
        sc = self.scene
        L = sc.length
        self.box = (BOX_ORIGIN, BOX_ORIGIN + L)
        r2 = sc.wall_radius
        self.view = state_view(sc, self.margin)
        cen, rad = semicircle_centres(sc, 0.0, self.view[0] - r2, self.view[1] + r2, 0)
        self._lower = wall_outline(cen, rad, self.view[2] - 1.0, upper=False)
        # colour values of every frame, as the kernel recorded them (stable colour scale)
        recorded = recording.contacts if color_by == "contacts" else recording.loads
        if recorded is None or not np.all(np.isfinite(recorded[self.rows])):
            raise ParameterError("recording", f"lacks the record column {'contacts' if color_by == 'contacts' else 'contact_load'}",
                                 "a recording made by frames.record (RECORDED)")
        self.values = np.asarray(recorded[self.rows], float)
        if color_by == "contacts":
            self.value_range = (0.0, float(MAX_CONTACTS_COLOURED))
        else:
            top = float(np.percentile(self.values, 99)) if self.values.size else 1.0
            self.value_range = (0.0, top if top > 0 else 1.0)
        # F axis: the frames' time range, without the violent first time units of a start
        # that overlaps the walls (|F| of hundreds for t < 1)
        F = recording.F[self.rows[0]:self.rows[-1] + 1]
        t = recording.times[self.rows[0]:self.rows[-1] + 1]
        settled = t >= min(5.0, 0.1 * recording.t_end)
        Fs = F[settled] if np.count_nonzero(settled) > 1 else F
        lo, hi = np.percentile(Fs, [0.5, 99.5])
        pad = 0.08 * max(hi - lo, 1e-6)
        self.force_range = (float(min(lo - pad, -pad)), float(max(hi + pad, pad)))
        self.time_range = (float(recording.times[self.rows[0]]), float(recording.times[self.rows[-1]]))
        self.segments = None
        if collisions and recording.particles > 1:
            from .collisions import collision_segments
            self.segments, self.segment_times = collision_segments(recording, self.time_range, collision_rows)

    def __len__(self):
        return len(self.rows)

    def describe(self, k: int) -> FrameDescription:
        """Description of frame k (0 <= k < len(self))."""
        rec, sc = self.rec, self.scene
        row = int(self.rows[k])
        t0 = int(self.rows[0])
        segs = None
        if self.segments is not None:
            m = int(np.searchsorted(self.segment_times, rec.times[row], side="right"))
            segs = self.segments[:m]
        return describe_state(sc, rec.positions[row], float(rec.X[row]), values=self.values[k],
                              angles=rec.angles[row] if sc.rotation else None, view=self.view,
                              time=float(rec.times[row]), velocity=float(rec.wall_velocity[row]),
                              force=float(rec.F[row]), color_by=self.color_by,
                              trace=(rec.times[t0:row + 1], rec.F[t0:row + 1]), collision_segments=segs)


# ---------------------------------------------------------------------------- drawing
def parse_size(text: str):
    """"WxH" -> (W, H) in pixels."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ParameterError("size", f"{text!r} is not WxH", "e.g. 640x360") from None
    if not (64 <= w <= 4096 and 64 <= h <= 4096):
        raise ParameterError("size", f"{w}x{h}", "64..4096 pixels each way")
    return w, h


class FrameRenderer:
    """Draws :class:`FrameDescription` objects with matplotlib Agg into RGB arrays.

    The figure, the wall polygons, a pool of disc patches, the spin markers, the texts and
    the trace line are made once; :meth:`render` moves them and redraws.

    size: (W, H) pixels. source: the :class:`FrameSource` (for ranges and layout).
    """

    PARTICLE_EDGE = "#1a1a1a"
    WALL_FACE = "#9a9a9a"
    WALL_EDGE = "#4d4d4d"

    def __init__(self, source: FrameSource, size=(640, 360)):
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.patches import Circle, Polygon, Rectangle
        from matplotlib.collections import LineCollection

        self.source = source
        self.size = W, H = int(size[0]), int(size[1])
        dpi = 100
        self.fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        fs = max(5.0, min(9.0, 6.0 * min(W / 320, H / 240) ** 0.5 + 0.5))
        self.fontsize = fs
        collisions = source.segments is not None
        x0, x1, y0, y1 = source.view
        rects = _layout(W, H, (x1 - x0) / (y1 - y0), collisions, fs)
        ax = self.ax = self.fig.add_axes(rects["box"])
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box", anchor="C")
        ax.set_axis_off()
        # walls
        self.lower = Polygon(source._lower, closed=True, facecolor=self.WALL_FACE, edgecolor=self.WALL_EDGE,
                             lw=0.6, zorder=1)
        self.upper = Polygon(source._lower, closed=True, facecolor=self.WALL_FACE, edgecolor=self.WALL_EDGE,
                             lw=0.6, zorder=1)
        ax.add_patch(self.lower)
        ax.add_patch(self.upper)
        # colour scale
        self.cmap, self.norm = colour_scale(source.color_by, source.value_range)
        n = source.rec.particles
        self.discs = []
        for _ in range(3 * n):
            c = Circle((0, 0), source.scene.particle_radius, facecolor="white", edgecolor=self.PARTICLE_EDGE,
                       lw=0.6, zorder=3, visible=False)
            ax.add_patch(c)
            self.discs.append(c)
        self.spins = LineCollection([], colors="black", linewidths=1.0, zorder=4)
        ax.add_collection(self.spins)
        # periodic box: fade what lies outside it, dashed edges
        bx0, bx1 = source.box
        self._overlays = []
        for a, b in ((x0, bx0), (bx1, x1)):
            self._overlays.append(ax.add_patch(Rectangle((a, y0), b - a, y1 - y0, facecolor="white", alpha=0.6,
                                                         edgecolor="none", zorder=5)))
        for xb in source.box:
            self._overlays.append(ax.axvline(xb, color="#555555", lw=0.7, ls=(0, (3, 2)), zorder=6))
        # colour key
        key = self.fig.add_axes(rects["key"])
        from matplotlib.cm import ScalarMappable
        cb = self.fig.colorbar(ScalarMappable(norm=self.norm, cmap=self.cmap), cax=key,
                               orientation="horizontal")
        if source.color_by == "contacts":
            cb.set_ticks(range(MAX_CONTACTS_COLOURED + 1))
            cb.set_ticklabels([str(v) for v in range(MAX_CONTACTS_COLOURED)] + [f"{MAX_CONTACTS_COLOURED}+"])
        cb.ax.tick_params(labelsize=fs * 0.85, length=2, pad=1)
        key.set_title("contacts" if source.color_by == "contacts" else "normal load", fontsize=fs * 0.85, pad=2)
        # F(t) trace
        tr = self.trace_ax = self.fig.add_axes(rects["trace"])
        t0, t1 = source.time_range
        tr.set_xlim(t0, max(t1, t0 + 1e-9))
        tr.set_ylim(*source.force_range)
        tr.tick_params(labelsize=fs * 0.85, length=2, pad=1)
        tr.set_xlabel("t", fontsize=fs, labelpad=1)
        tr.set_ylabel("F(t)", fontsize=fs, labelpad=1)
        tr.axhline(0.0, color="#bbbbbb", lw=0.5)
        (self.trace,) = tr.plot([], [], color="#1f77b4", lw=0.8)
        # time and v, above the trace (never over the particles)
        self.label = tr.set_title(" ", fontsize=fs, pad=2, family="monospace")
        # spatio-temporal collision plot
        self.coll = None
        if collisions:
            # x aligned with the box above: the panel spans exactly [1, 1 + L] of the box's scale
            ax.apply_aspect()
            edges = self.fig.transFigure.inverted().transform(ax.transData.transform([(bx0, y0), (bx1, y0)]))
            left, bottom, _, height = rects["collisions"]
            ca = self.coll_ax = self.fig.add_axes((edges[0, 0], bottom, edges[1, 0] - edges[0, 0], height))
            ca.set_xlim(bx0, bx1)
            ca.set_ylim(t0, max(t1, t0 + 1e-9))
            ca.tick_params(labelsize=fs * 0.85, length=2, pad=1)
            ca.set_xlabel("x", fontsize=fs, labelpad=1)
            ca.set_ylabel("t", fontsize=fs, labelpad=1)
            ca.set_title("collisions", fontsize=fs, pad=2)
            self.coll = LineCollection([], colors="black", linewidths=0.7)
            ca.add_collection(self.coll)
            (self.now_line,) = ca.plot([bx0, bx1], [t0, t0], color="#d62728", lw=0.6)
        # blitting: everything static is drawn once into a background; every frame restores
        # it and draws only the artists that change (and those stacked above them)
        self._animated = [self.upper, *self.discs, self.spins, *self._overlays, self.label, self.trace]
        if self.coll is not None:
            self._animated += [self.coll, self.now_line]
        for a in self._animated:
            a.set_animated(True)
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.fig.bbox)

    # ------------------------------------------------------------------ geometry
    def project(self, x, y):
        """Simulation coordinates (box panel) -> image pixel coordinates (column, row),
        row 0 at the top; a pixel (c, r) covers [c, c+1) x [r, r+1), so a disc's pixel
        centroid (mean of indices) sits at project(x, y) - 0.5."""
        pts = self.ax.transData.transform(np.column_stack([np.ravel(x), np.ravel(y)]))
        col = pts[:, 0]
        row = self.size[1] - pts[:, 1]
        if np.ndim(x) == 0:
            return float(col[0]), float(row[0])
        return col, row

    def box_pixels(self):
        """(col0, row0, col1, row1) of the box panel in the image."""
        bb = self.ax.get_window_extent()
        return (bb.x0, self.size[1] - bb.y1, bb.x1, self.size[1] - bb.y0)

    def colour_of(self, value) -> tuple:
        """RGB (0..255 ints) of a disc with this colour value."""
        r, g, b, _ = self.cmap(self.norm(value))
        return tuple(int(round(255 * v)) for v in (r, g, b))

    # ------------------------------------------------------------------ frames
    def render(self, desc: FrameDescription) -> np.ndarray:
        """Draw one frame; returns RGB uint8 [H, W, 3]."""
        self.upper.set_xy(desc.upper_outline)
        spins = []
        for k, c in enumerate(self.discs):
            if k < len(desc.discs):
                d = desc.discs[k]
                c.set_center((d.x, d.y))
                c.set_facecolor(self.cmap(self.norm(d.value)))
                c.set_visible(True)
                if d.angle is not None:
                    spins.append([(d.x, d.y), (d.x + d.radius * math.cos(d.angle),
                                               d.y + d.radius * math.sin(d.angle))])
            else:
                c.set_visible(False)
        self.spins.set_segments(spins)
        self.label.set_text(f"t={desc.time:.1f} v={desc.velocity:.3g}")
        self.trace.set_data(desc.trace[0], desc.trace[1])
        if self.coll is not None:
            self.coll.set_segments(desc.collision_segments if desc.collision_segments is not None else [])
            self.now_line.set_ydata([desc.time, desc.time])
        self.canvas.restore_region(self._background)
        for a in self._animated:
            if a.get_visible():
                a.axes.draw_artist(a)
        buf = np.asarray(self.canvas.buffer_rgba())
        return np.ascontiguousarray(buf[:, :, :3])


def _layout(W, H, box_aspect, collisions, fs):
    """Axes rectangles (figure fractions) for the box, colour key, F trace and collisions."""
    px = lambda v, total: v / total
    lab = 3.2 * fs + 6  # pixels for tick labels + axis label
    gap = 6
    key_h = max(6, 0.9 * fs)
    key_block = key_h + 1.6 * fs + 4
    if collisions:
        # left column: box on top, collision plot below (same x); right column: F trace
        right_w = max(0.26 * W, 90)
        left_w = W - right_w - gap
        box_w = left_w - lab - gap
        box_h = min(box_w / box_aspect, 0.4 * H)
        box_w = box_h * box_aspect
        top = H - gap - box_h
        box = (px(lab, W), px(top, H), px(box_w, W), px(box_h, H))
        ch = top - gap - lab
        coll = (px(lab, W), px(lab, H), px(box_w, W), px(ch - fs, H))
        tx = lab + box_w + gap + lab
        tw = W - tx - gap
        key = (px(tx, W), px(H - gap - key_block + 1.6 * fs, H), px(tw, W), px(key_h, H))
        trace = (px(tx, W), px(lab, H), px(tw, W), px(H - key_block - 2 * gap - lab - 1.6 * fs, H))
        return dict(box=box, key=key, trace=trace, collisions=coll)
    if box_aspect < 2.0:
        # box left, trace right
        box_h = H - 2 * gap
        box_w = min(box_h * box_aspect, 0.55 * W)
        box_h = box_w / box_aspect
        box = (px(gap, W), px((H - box_h) / 2, H), px(box_w, W), px(box_h, H))
        tx = gap + box_w + gap + lab
        tw = W - tx - gap
        key = (px(tx, W), px(H - gap - key_block + 1.6 * fs, H), px(tw, W), px(key_h, H))
        trace = (px(tx, W), px(lab, H), px(tw, W), px(H - key_block - 2 * gap - lab - 1.6 * fs, H))
        return dict(box=box, key=key, trace=trace)
    # wide box on top, trace below
    box_w = W - 2 * gap
    box_h = min(box_w / box_aspect, 0.55 * H)
    box_w = box_h * box_aspect
    box = (px((W - box_w) / 2, W), px(H - gap - box_h, H), px(box_w, W), px(box_h, H))
    tw = W - lab - gap
    trace_h = H - box_h - 3 * gap - lab - key_block - 1.6 * fs
    key_w = min(0.35 * W, 160)
    key = (px(W - gap - key_w, W), px(lab + trace_h + gap + 1.6 * fs, H), px(key_w, W), px(key_h, H))
    trace = (px(lab, W), px(lab, H), px(tw, W), px(trace_h, H))
    return dict(box=box, key=key, trace=trace)
