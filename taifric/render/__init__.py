"""Offscreen rendering of taifric scenes: animations (.mp4, .gif) and collision plots.

Headless by construction: matplotlib's Agg canvas (no display, no GPU, no Vulkan),
imageio + imageio-ffmpeg for H.264, pillow for gif.

    import taifric as tf
    from taifric import render
    tf.init()
    scene = tf.Scene(particles=2, height=1.46, velocity=0.02)
    timing = render.animate(scene, "renders/two.gif", t_end=200, every=1.0, fps=20, size=(320, 200))

Layers: :func:`record` -> :class:`Recording` (what the kernel recorded) ->
:class:`FrameSource` (renderer-agnostic :class:`FrameDescription` per frame) ->
:class:`FrameRenderer` (Agg pixels; :meth:`FrameRenderer.project` maps simulation
coordinates to pixels) -> :class:`VideoWriter`.
"""
from .collisions import figure, collision_plot, collision_segments, contact_intervals, trajectory_plot
from .frames import (COLOR_BY, Disc, FrameDescription, FrameRenderer, FrameSource, Recording,
                     describe_state, draw_state, parse_size, record, wrap_x)
from .video import Timing, VideoWriter, animate, read_video, resolve_timing

__all__ = ["animate", "record", "Recording", "FrameSource", "FrameDescription", "Disc", "FrameRenderer",
           "VideoWriter", "read_video", "Timing", "resolve_timing", "parse_size", "describe_state", "draw_state",
           "collision_plot", "collision_segments", "figure", "contact_intervals", "trajectory_plot", "wrap_x",
           "COLOR_BY"]
