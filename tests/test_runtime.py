"""Runtime: precision and threads are per process (subprocesses here)."""
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import taifric as tf

_SCRIPT = textwrap.dedent("""
    import sys, numpy as np, taifric as tf
    tf.init(precision=sys.argv[1])
    scenes = tf.sweep(tf.Scene(particles=1), height=[1.6, 1.64], velocity=[0.02, 0.05])
    res = tf.Simulation(scenes, tf.Protocol(t_end=150, average_from=50), record=("F",), record_every=1).run()
    np.save(sys.argv[2], np.stack([res.F_mean, res.N_mean]))
    print(res.status, res.series["F"].dtype)
""")


def test_float32_runs_and_agrees_on_the_normal_force(tmp_path):
    """float32 is fine for ⟨N⟩ (1e-3) but not for the small residual ⟨F⟩ (measured 70 % off
    at v = 0.02, README): it is a speed option, not a default."""
    out = {}
    for prec in ("f64", "f32"):
        path = tmp_path / f"{prec}.npy"
        subprocess.run([sys.executable, "-c", _SCRIPT, prec, str(path)], check=True, capture_output=True)
        out[prec] = np.load(path)
    assert np.all(np.isfinite(out["f32"]))
    assert np.allclose(out["f32"][1], out["f64"][1], rtol=1e-3)


def test_init_twice_with_other_settings_is_refused():
    tf.init()  # same settings: fine
    with pytest.raises(tf.ParameterError, match="init"):
        tf.init(precision="f32")
    with pytest.raises(tf.ParameterError, match="arch"):
        tf.init(arch="metal")


# ---------------------------------------------------------------------- Taichi patches (start-up)
def _taichi(name):
    from taichi.lang import kernel_impl
    from taifric.taichi_patches import ORIGINALS
    return ORIGINALS[(kernel_impl, name)], getattr(kernel_impl, name)


def _class_lines(f):
    """f(1) asked from the places Taichi meets: a plain line, a one-line class body, a class body."""
    plain = f(1)
    class OneLine: r = f(1)  # noqa: E701  (the class statement on the line Taichi reads)

    class Body:
        r = f(1)
    return plain, OneLine.r, Body.r


def test_the_decorator_line_patch_answers_as_taichi_does():
    original, patched = _taichi("_inside_class")
    assert patched is not original and getattr(patched, "_taifric", False)
    assert _class_lines(patched) == _class_lines(original)
    assert _class_lines(patched)[1] is True  # the patterns do match where they should


def test_a_data_oriented_kernel_method_still_compiles_and_runs():
    import taichi as ti

    @ti.data_oriented
    class Doubler:
        @ti.kernel
        def double(self, a: ti.types.ndarray()):
            for i in range(a.shape[0]):
                a[i] = 2 * a[i]

    a = np.arange(4.0)
    Doubler().double(a)
    assert np.array_equal(a, [0.0, 2.0, 4.0, 6.0])


def test_the_remembered_sources_give_taichi_the_same_tree():
    """_get_tree_and_ctx of taifric's own ti.funcs: the same AST, source and line numbers with
    Taichi's readers as with the remembering ones."""
    import ast
    from taichi.lang import kernel_impl
    from taifric import rhs, scan
    from taifric.taichi_patches import ORIGINALS

    def build(func):
        tree, ctx = kernel_impl._get_tree_and_ctx(func.func, is_kernel=False)
        return ast.dump(tree, include_attributes=True), ctx.src, ctx.lineno_offset, ctx.file

    funcs = [scan.scan_contacts, rhs.derivative]
    patched = [build(f) for f in funcs] + [build(f) for f in funcs]  # the second time from memory
    saved = {name: getattr(kernel_impl, name) for name in ("getsourcelines", "getsourcefile", "textwrap")}
    try:
        for name in saved:
            setattr(kernel_impl, name, ORIGINALS[(kernel_impl, name)])
        plain = [build(f) for f in funcs]
    finally:
        for name, value in saved.items():
            setattr(kernel_impl, name, value)
    assert patched == plain + plain


_BITS_SCRIPT = textwrap.dedent("""
    import sys, numpy as np, taifric as tf
    tf.init(threads=1)
    one = tf.Scene(particles=1, height=1.64, velocity=0.02)  # the default integrator, rk4-event
    two = tf.Scene(particles=2, height=1.46, velocity=0.02, box_length=2.0, kt=42.0, eta_t=8.39,
                   rotation=True)
    a = tf.Simulation([one], tf.Protocol(t_end=60.0)).run()
    b = tf.Simulation([two, two.replace(velocity=0.03)], tf.Protocol(t_end=20.0), integrator="rk4").run()
    five = tf.Scene(particles=5, height=1.3, velocity=0.05, perturb=0.1, seed=2)  # the engine of run-time N
    c = tf.Simulation([five], tf.Protocol(t_end=10.0), collisions=True).run()
    np.save(sys.argv[1], np.concatenate([a.final_state.ravel(), b.final_state.ravel(), c.final_state.ravel(),
                                         np.ravel(a.F_mean), np.ravel(b.F_mean), np.ravel(c.F_mean)]))
""")


def test_light_compile_gives_the_default_builds_bits(tmp_path):
    """The suite compiles with TAIFRIC_LIGHT_COMPILE=1 (conftest.py): without Taichi's IR
    optimisation passes. A build with them (the default a user gets) must give the same bits:
    the default rk4-event with one disc, and rk4 with two discs, tangential history and rotation
    (contact onsets and ends in both runs), and rk4-event with five discs (N a run-time number),
    final states and averages compared bitwise."""
    out = {}
    for light in ("1", "0"):
        path = tmp_path / f"light{light}.npy"
        env = dict(os.environ, TAIFRIC_LIGHT_COMPILE=light)
        subprocess.run([sys.executable, "-c", _BITS_SCRIPT, str(path)], check=True, capture_output=True, env=env)
        out[light] = np.load(path)
    assert np.all(np.isfinite(out["0"]))
    assert np.array_equal(out["1"], out["0"])


def test_a_bad_light_compile_setting_is_one_line(tmp_path):
    env = dict(os.environ, TAIFRIC_LIGHT_COMPILE="yes")
    p = subprocess.run([sys.executable, "-m", "taifric", "simulate", "--t-end", "1"], capture_output=True,
                       text=True, env=env)
    assert p.returncode == 2
    assert "TAIFRIC_LIGHT_COMPILE" in p.stderr and "0 (default) or 1" in p.stderr
    assert "Traceback" not in p.stderr
