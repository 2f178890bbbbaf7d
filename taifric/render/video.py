"""Writing frames to .mp4 (H.264, yuv420p: plays in browsers) and .gif, and :func:`animate`.

Encoding: imageio with imageio-ffmpeg (its bundled ffmpeg; no system ffmpeg needed) for
mp4, imageio's pillow plugin for gif. Rendering: :mod:`taifric.render.frames` (Agg).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Optional

import numpy as np

from ..errors import ParameterError, check_positive

FORMATS = (".mp4", ".gif")


def video_format(path: str) -> str:
    ext = os.path.splitext(str(path))[1].lower()
    if ext not in FORMATS:
        raise ParameterError("output", f"{path!r} has no known extension", ", ".join(FORMATS))
    return ext


class VideoWriter:
    """Streams RGB uint8 frames [H, W, 3] to ``path`` (.mp4 or .gif) at ``fps``.

    mp4: libx264, yuv420p, so W and H must be even (checked); gif: pillow, looping,
    frame duration 1000/fps ms (gif stores centiseconds: fps above 50 are not kept by players).
    """

    def __init__(self, path: str, fps: float, size):
        self.path = str(path)
        self.ext = video_format(path)
        check_positive("fps", fps)
        self.fps = float(fps)
        W, H = size
        if self.ext == ".mp4" and (W % 2 or H % 2):
            raise ParameterError("size", f"{W}x{H}: H.264 with yuv420p needs even width and height",
                                 "even numbers")
        folder = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(folder, exist_ok=True)
        self.frames = 0
        self._gif = []
        self._writer = None
        if self.ext == ".mp4":
            import imageio.v2 as iio
            self._writer = iio.get_writer(self.path, format="FFMPEG", mode="I", fps=self.fps, codec="libx264",
                                          pixelformat="yuv420p", macro_block_size=2, quality=7,
                                          ffmpeg_log_level="error")

    def append(self, frame: np.ndarray):
        if self._writer is not None:
            self._writer.append_data(frame)
        else:
            self._gif.append(frame)
        self.frames += 1

    def close(self):
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        elif self._gif:
            write_gif(self.path, self._gif, self.fps)
            self._gif = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_gif(path: str, frames, fps: float, colours: int = 64):
    """Looping gif through pillow with one palette for all frames (median cut over a sample
    of frames), no dithering, unchanged pixels left transparent (optimize, disposal 1):
    flat drawings then compress well and do not flicker."""
    from PIL import Image

    frames = list(frames)
    pick = np.linspace(0, len(frames) - 1, min(len(frames), 8)).round().astype(int)
    sample = Image.fromarray(np.concatenate([frames[k] for k in pick], axis=0))
    palette = sample.quantize(colors=colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(round(1000.0 / fps)), loop=0, optimize=True, disposal=1)


def read_video(path: str) -> np.ndarray:
    """All frames of a file written here, [T, H, W, 3] uint8 (for tests and checks)."""
    ext = video_format(path)
    if ext == ".gif":
        import imageio.v3 as iio3
        frames = iio3.imread(path, index=None, plugin="pillow")
        return np.asarray(frames)[..., :3]
    import imageio.v2 as iio
    with iio.get_reader(path, format="FFMPEG") as reader:
        return np.stack([f[..., :3] for f in reader])


@dataclasses.dataclass
class Timing:
    """What an animation cost: frames, seconds simulating, rendering (draw) and encoding."""

    path: str
    frames: int
    size: tuple
    fps: float
    simulate_seconds: float
    render_seconds: float
    encode_seconds: float
    bytes: int

    @property
    def render_fps(self) -> float:
        """Frames per second of drawing + encoding (the simulation excluded)."""
        s = self.render_seconds + self.encode_seconds
        return self.frames / s if s > 0 else math.inf

    def summary(self) -> str:
        return (f"{self.path}: {self.frames} frames {self.size[0]}x{self.size[1]} at {self.fps:g} fps, "
                f"{self.bytes / 1024:.0f} KiB; simulate {self.simulate_seconds:.2f} s, render+encode "
                f"{self.render_seconds + self.encode_seconds:.2f} s ({self.render_fps:.0f} frames/s)")


def resolve_timing(t_end=None, every=None, fps=None, duration=None, t_start=0.0):
    """Solve frames = (t_end - t_start) / every = fps * duration for the missing values.

    Defaults: fps 20; with nothing else given, 5 s of video over t_end = 100.
    Returns (t_end, every, fps, n_frames).
    """
    t_start = float(t_start or 0.0)
    if t_start < 0:
        raise ParameterError("t_start", f"{t_start}", "[0, t_end)")
    for name, v in (("t_end", t_end), ("every", every), ("fps", fps), ("duration", duration)):
        if v is not None:
            check_positive(name, v)
    if t_end is not None and t_end <= t_start:
        raise ParameterError("t_end", f"{t_end} not after t_start = {t_start}", f"> {t_start}")
    if t_end is not None and every is not None:
        n = (t_end - t_start) / every
        if duration is not None and fps is not None and abs(fps * duration - n) > 0.5:
            raise ParameterError("duration", f"{duration} s at {fps} fps is not the "
                                 f"{n:g} frames of (t_end - t_start)/every", "give at most three of "
                                 "t_end, every, fps, duration")
        if fps is None:
            fps = n / duration if duration is not None else 20.0
    else:
        fps = 20.0 if fps is None else float(fps)
        if duration is None:
            duration = 5.0
        n = fps * duration
        if t_end is None and every is None:
            t_end = t_start + 100.0
        if t_end is None:
            t_end = t_start + n * every
        else:
            every = (t_end - t_start) / max(round(n), 1)
    n = int(round(n))
    if n < 1:
        raise ParameterError("every", f"{every} gives no frame in [{t_start}, {t_end}]", f"<= {t_end - t_start}")
    if n > 20000:
        raise ParameterError("frames", f"{n} frames", "1..20000 (raise every, lower duration)")
    return float(t_end), float(every), float(fps), n


def animate(scene, output: str, t_end=None, every=None, fps=None, duration=None, size=(640, 360),
            color_by: str = "contacts", t_start: float = 0.0, collisions: Optional[bool] = None,
            trace_every: Optional[float] = None, progress: bool = True, recording=None,
            dt: Optional[float] = None) -> Timing:
    """Simulate ``scene`` and write an animation of [t_start, t_end] to ``output``.

    One frame every ``every`` time units, played at ``fps``; the F(t) trace (and the
    collision plot, default on for N > 1) are recorded every ``trace_every`` (default
    every / 4 when it is a multiple of dt, else every). A given ``recording`` is drawn
    instead of simulating (its record spacing must divide ``every``).
    """
    from .frames import FrameRenderer, FrameSource, record
    from ..integrators import default_dt

    video_format(output)
    t_end, every, fps, n_frames = resolve_timing(t_end, every, fps, duration, t_start)
    sim_dt = dt if dt is not None else default_dt("rk4-event", [scene])
    if recording is None:
        if trace_every is None:
            sub = every / 4
            trace_every = sub if abs(sub / sim_dt - round(sub / sim_dt)) < 1e-6 and sub >= sim_dt else every
        check_positive("trace_every", trace_every)
        k = every / trace_every
        if abs(k - round(k)) > 1e-6:
            raise ParameterError("trace_every", f"{trace_every} does not divide every = {every}",
                                 "divisors of every")
        if abs(every / sim_dt - round(every / sim_dt)) > 1e-6 or every < sim_dt:
            raise ParameterError("every", f"{every} is not a multiple of dt = {sim_dt}", f"multiples of {sim_dt}")
        # one record more than needed so that the last frame time is included
        recording = record(scene, t_end + trace_every, trace_every, progress=progress,
                           **({} if dt is None else {"dt": dt}))
    rows_per_frame = int(round(every / recording.record_every))
    if rows_per_frame < 1 or abs(rows_per_frame * recording.record_every - every) > 1e-6 * every:
        raise ParameterError("every", f"{every} is not a multiple of the record spacing "
                             f"{recording.record_every}", "multiples of it")
    if collisions is None:
        collisions = scene.particles > 1
    source = FrameSource(recording, frame_every=rows_per_frame, t_start=t_start, color_by=color_by,
                         collisions=collisions, t_stop=t_start + (n_frames - 1) * every,
                         collision_rows=max(20, int(size[1] * 0.55 / 3)))  # rows ~3 px apart
    n_frames = min(n_frames, len(source))
    renderer = FrameRenderer(source, size=size)
    render_s = encode_s = 0.0
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_frames, unit="frame", desc="render", leave=False)
    with VideoWriter(output, fps, renderer.size) as writer:
        for k in range(n_frames):
            t0 = time.perf_counter()
            img = renderer.render(source.describe(k))
            t1 = time.perf_counter()
            writer.append(img)
            t2 = time.perf_counter()
            render_s += t1 - t0
            encode_s += t2 - t1
            if bar is not None:
                bar.update(1)
        t1 = time.perf_counter()
    encode_s += time.perf_counter() - t1
    if bar is not None:
        bar.close()
    return Timing(path=str(output), frames=n_frames, size=renderer.size, fps=fps,
                  simulate_seconds=recording.simulate_seconds, render_seconds=render_s,
                  encode_seconds=encode_s, bytes=os.path.getsize(output))
