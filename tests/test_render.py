"""Rendering: files decode with the requested frames and size, frames are drawn where the
simulation says, everything runs without a display, and every demo runs at smoke size."""
import os
import subprocess
import sys

import numpy as np
import pytest

import taifric as tf
from taifric import render
from taifric.errors import ParameterError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEMOS = sorted(f for f in os.listdir(os.path.join(ROOT, "demos")) if f.endswith(".py") and not f.startswith("_"))


@pytest.fixture(scope="module")
def single():
    """One particle in a box of three wall periods, starting in the middle trough,
    recorded every 0.25 up to t = 5."""
    scene = tf.Scene(particles=1, height=1.64, velocity=0.05, box_length=3.0,
                     initial=tf.InitialState.make([[2.5, 0.8]], [[0.0, 0.0]]))
    return scene, render.record(scene, 5.25, 0.25)


@pytest.mark.parametrize("ext", [".gif", ".mp4"])
def test_files_decode_with_requested_frames_and_size(tmp_path, single, ext):
    scene, rec = single
    out = tmp_path / f"a{ext}"
    timing = render.animate(scene, str(out), t_end=4.0, fps=16, duration=0.5, size=(160, 120),
                            recording=rec, progress=False)
    assert timing.frames == 8
    frames = render.read_video(str(out))
    assert frames.shape == (8, 120, 160, 3)
    for f in frames:  # not blank: several colours, real contrast
        assert f.std() > 20
        assert len(np.unique(f.reshape(-1, 3) // 16, axis=0)) >= 4
    # the wall moves: consecutive frames differ
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 50


def test_particle_pixels_centred_on_projected_position(single):
    scene, rec = single
    source = render.FrameSource(rec, frame_every=1)
    renderer = render.FrameRenderer(source, size=(320, 240))
    L, r1 = scene.length, scene.particle_radius
    xw = render.wrap_x(rec.positions[:, 0, 0], L)
    inside = np.nonzero((xw - r1 > 1.0 + 0.08) & (xw + r1 < 1.0 + L - 0.08))[0]
    assert inside.size, "no frame with the disc inside the box"
    k = int(inside[len(inside) // 2])
    desc = source.describe(k)
    img = renderer.render(desc).astype(int)
    disc = [d for d in desc.discs if d.image == 0][0]
    colour = np.array(renderer.colour_of(disc.value))
    c0, r0, c1, r1_ = (int(round(v)) for v in renderer.box_pixels())
    mask = np.zeros(img.shape[:2], bool)
    mask[r0:r1_, c0:c1] = np.all(np.abs(img[r0:r1_, c0:c1] - colour) <= 3, axis=2)
    rows, cols = np.nonzero(mask)
    assert rows.size > 200
    col, row = renderer.project(xw[k], rec.positions[k, 0, 1])
    assert abs(cols.mean() + 0.5 - col) < 2.0
    assert abs(rows.mean() + 0.5 - row) < 2.0
    # the radius in pixels agrees too (area of the exactly coloured interior)
    edge_col, _ = renderer.project(xw[k] + r1, rec.positions[k, 0, 1])
    radius_px = edge_col - col
    assert 0.8 * np.pi * radius_px ** 2 < rows.size <= 1.05 * np.pi * radius_px ** 2


def test_periodic_image_and_spin_marker():
    scene = tf.Scene(particles=1, height=1.64, velocity=0.05, rotation=True, eta_t=8.39)
    rec = render.record(scene, 2.0, 0.5)
    rec.positions[:, 0, 0] = 1.0 + 0.1  # across the left edge of the box
    source = render.FrameSource(rec)
    desc = source.describe(0)
    images = sorted(d.image for d in desc.discs)
    assert 0 in images and 1 in images  # the image at x + L shows on the right
    assert all(d.angle is not None for d in desc.discs)
    img = render.FrameRenderer(source, size=(200, 160)).render(desc)
    assert img.shape == (160, 200, 3)


def test_chain_collisions_panel_and_plots(tmp_path):
    scene = tf.Scene(particles=3, height=1.46, velocity=0.05, box_length=3.0)
    rec = render.record(scene, 20.5, 0.5)
    segs, times = render.collision_segments(rec)
    assert segs.ndim == 3 and segs.shape[1:] == (2, 2) and np.all(np.diff(times) >= 0)
    assert np.all(np.abs(segs[:, 0, 1] - segs[:, 1, 1]) == 0)  # horizontal: one time each
    source = render.FrameSource(rec, frame_every=2, collisions=True)
    renderer = render.FrameRenderer(source, size=(480, 270))
    assert renderer.render(source.describe(len(source) - 1)).shape == (270, 480, 3)
    render.collision_plot(rec, str(tmp_path / "c.png"))
    render.trajectory_plot(rec, str(tmp_path / "x.png"))
    for name in ("c.png", "x.png"):   # real pictures: they decode, with lines drawn on a light canvas
        img = np.asarray(__import__("imageio").v3.imread(tmp_path / name))
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
        assert img[..., :3].min() < 100 and np.median(img[..., :3]) > 200


def test_contact_intervals_from_events():
    ev = np.array([[1.0, 0, 1], [2.0, 0, -1], [0.5, 1, -1], [3.0, 1, 1]])
    got = sorted(render.contact_intervals(ev, t_end=10.0))
    assert got == [(0, 1.0, 2.0), (1, 0.0, 0.5), (1, 3.0, 10.0)]


def test_timing_resolution():
    assert render.resolve_timing(t_end=10, every=0.5) == (10.0, 0.5, 20.0, 20)
    assert render.resolve_timing(t_end=10, fps=10, duration=2) == (10.0, 0.5, 10.0, 20)
    assert render.resolve_timing(every=2, fps=5, duration=3) == (30.0, 2.0, 5.0, 15)
    with pytest.raises(ParameterError):
        render.resolve_timing(t_end=10, every=1, fps=10, duration=5)


@pytest.mark.parametrize("argv", [
    ["--size", "12", "-o", "x.gif"],
    ["--size", "321x240", "-o", "x.mp4", "--t-end", "1", "--every", "0.5"],
    ["-o", "x.avi"],
    ["--t-end", "1", "--every", "3", "-o", "x.gif"],
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, monkeypatch):
    from taifric.cli import main
    monkeypatch.chdir(tmp_path)
    assert main(["animate", "--no-progress", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("taifric animate: error:")


def test_cli_renders_without_display(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    out = tmp_path / "cli.mp4"
    p = subprocess.run([sys.executable, "-m", "taifric.cli", "animate", "--particles", "2", "--height", "1.46",
                        "--t-end", "3", "--every", "0.5", "--size", "192x144", "--color-by", "force",
                        "--no-progress", "-o", str(out)], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert render.read_video(str(out)).shape == (6, 144, 192, 3)


@pytest.mark.parametrize("demo", DEMOS)
def test_demo_runs_at_smoke_size(tmp_path, demo):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    p = subprocess.run([sys.executable, os.path.join(ROOT, "demos", demo), "--smoke", "--no-progress",
                        "--out", str(tmp_path)], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    made = os.listdir(tmp_path)
    assert made and all(os.path.getsize(tmp_path / f) > 1000 for f in made)


def _pixel_column(renderer, desc, x):
    """Column of data x from the axis limits alone (the box panel spans desc.view in x)."""
    c0, _, c1, _ = renderer.box_pixels()
    return c0 + (x - desc.view[0]) / (desc.view[1] - desc.view[0]) * (c1 - c0)


def test_a_disc_far_past_the_box_edge_is_drawn_at_its_wrapped_place():
    """x̃ = 11.4 in a box [1, 4): the disc shows at 1 + (11.4 − 1) mod 3 = 2.4, computed here
    from the scene's numbers, and nothing is drawn where x̃ itself would be."""
    scene = tf.Scene(particles=1, height=1.64, velocity=0.0, box_length=3.0,
                     initial=tf.InitialState.make([[11.4, 0.82]], [[0.0, 0.0]]))
    rec = render.record(scene, 1.0, 0.5)
    source = render.FrameSource(rec)
    desc = source.describe(0)
    main = [d for d in desc.discs if d.image == 0]
    assert len(main) == 1 and main[0].x == pytest.approx(1.0 + (rec.positions[0, 0, 0] - 1.0) % 3.0)
    assert all(desc.view[0] - 1 < d.x < desc.view[1] + 1 for d in desc.discs)
    renderer = render.FrameRenderer(source, size=(320, 200))
    img = renderer.render(desc).astype(int)
    colour = np.array(renderer.colour_of(main[0].value))
    c0, r0, c1, r1 = (int(round(v)) for v in renderer.box_pixels())
    cols = np.nonzero(np.all(np.abs(img[r0:r1, c0:c1] - colour) <= 3, axis=2))[1] + c0
    assert cols.size > 100
    assert abs(cols.mean() + 0.5 - _pixel_column(renderer, desc, 2.4)) < 2.0


@pytest.mark.parametrize("t_frame", [0.0, 3.0, 6.0])
def test_the_upper_wall_is_drawn_at_its_offset_plus_the_wall_displacement(t_frame):
    """Velocity drive: X(t) = v t exactly, so the upper semicircles' centres, at height h, sit at
    x = 1 + s + v t + j and the outline meets y = h at those centres ± r2 (scene numbers, not the
    recording)."""
    v = 0.1
    scene = tf.Scene(particles=1, height=1.64, velocity=v, box_length=3.0)
    rec = render.record(scene, 6.5, 0.5)
    source = render.FrameSource(rec)
    k = int(np.argmin(np.abs(rec.times[source.rows] - t_frame)))
    t = rec.times[source.rows[k]]
    assert t == pytest.approx(t_frame)
    outline = source.describe(k).upper_outline
    at_centre_height = outline[np.abs(outline[:, 1] - scene.height) < 1e-9, 0]
    assert len(at_centre_height) >= 6
    phase = (at_centre_height - (1.0 + scene.upper_offset + v * t + scene.wall_radius)) % 1.0
    assert np.all(np.minimum(phase, 1.0 - phase) < 1e-9)
