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


@pytest.mark.parametrize("name, value, allowed", [("TAIFRIC_LIGHT_COMPILE", "yes", "0 (default) or 1"),
                                                  ("TAIFRIC_TAICHI_PATCHES", "off", "1 (default) or 0")])
def test_a_bad_environment_setting_is_one_line(name, value, allowed):
    env = dict(os.environ, **{name: value})
    p = subprocess.run([sys.executable, "-m", "taifric", "simulate", "--t-end", "1"], capture_output=True,
                       text=True, env=env)
    assert p.returncode == 2
    assert name in p.stderr and allowed in p.stderr
    assert "Traceback" not in p.stderr


def test_a_run_leaves_its_kernels_in_the_offline_cache(tmp_path):
    """The next process loads the kernels a run compiled instead of compiling them again:
    after a short `taifric simulate` exits, Taichi's offline cache (here a fresh folder) holds
    them, and a second identical run adds no kernel file (a cache hit)."""
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(tmp_path / "ticache"))
    cmd = [sys.executable, "-m", "taifric", "simulate", "--t-end", "1", "--json"]

    def kernel_files():
        folder = tmp_path / "ticache"
        return sorted(p.name for p in folder.glob("*.tic")) if folder.exists() else []

    subprocess.run(cmd, check=True, capture_output=True, env=env)
    first = kernel_files()
    assert first, "no kernel written to the offline cache"
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    assert kernel_files() == first


# another taifric process writing the cache's index at its exit, as Taichi does it: under
# taifric's flock, Taichi's own lock file held for longer than Taichi waits for it (200 ms)
_WRITER_AT_EXIT = textwrap.dedent("""
    import fcntl, os, sys, time
    folder = sys.argv[1]
    fd = os.open(os.path.join(folder, "taifric.lock"), os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    taichi_lock = os.path.join(folder, "ticache.lock")
    open(taichi_lock, "w").close()
    print("holding", flush=True)
    time.sleep(4.0)
    os.remove(taichi_lock)
""")


def test_a_process_starting_while_another_writes_the_cache_waits_and_loads_from_it(tmp_path):
    """Taichi gives up on its cache lock after 200 ms (a warning line, then every kernel
    compiled again); a taifric process that starts while another writes the cache's index
    waits for it under taifric's flock, prints nothing, and compiles nothing new."""
    folder = tmp_path / "ticache"
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(folder))
    cmd = [sys.executable, "-m", "taifric", "simulate", "--t-end", "1", "--json"]
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    first = sorted(p.name for p in folder.glob("*.tic"))
    writer = subprocess.Popen([sys.executable, "-c", _WRITER_AT_EXIT, str(folder)], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "holding"
        p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    finally:
        writer.wait(timeout=30)
    assert p.returncode == 0, p.stderr
    assert [line for line in p.stderr.splitlines() if "ock" in line] == [], p.stderr
    assert sorted(p.name for p in folder.glob("*.tic")) == first


# ---------------------------------------------------------------------- the front-end patches
_KEYS_SCRIPT = textwrap.dedent("""
    import sys, numpy as np, taichi as ti, taifric as tf
    tf.init(threads=1)
    ti.set_logging_level(ti.DEBUG)  # Taichi then logs the offline-cache key of each kernel it loads
    one = tf.Scene(particles=1, height=1.64, velocity=0.02)  # the default integrator, rk4-event
    two = tf.Scene(particles=2, height=1.46, velocity=0.02, box_length=2.0, kt=42.0, eta_t=8.39,
                   rotation=True)
    a = tf.Simulation([one], tf.Protocol(t_end=10.0), record=("F",)).run()
    b = tf.Simulation([two, two.replace(velocity=0.03)], tf.Protocol(t_end=5.0), integrator="rk4").run()
    c = tf.Simulation([one.replace(velocity=v) for v in (0.02, 0.03, 0.04, 0.05)], tf.Protocol(t_end=5.0),
                      integrator="verlet", lanes="on").run()
    np.save(sys.argv[1], np.concatenate([r.final_state.ravel() for r in (a, b, c)] + [a.series["F"].ravel()]))
""")


def test_the_patched_front_end_builds_the_same_kernels_as_taichi(tmp_path):
    """Taichi's offline-cache key is a hash of the IR its front end builds (and of the compile
    settings): with every patch (the default) and with none (TAIFRIC_TAICHI_PATCHES=0), the
    default rk4-event kernel with records, rk4 with two discs, K_t and rotation, and verlet in
    lanes get the same keys, so the same compiled kernels run, and the same bits come out."""
    import re
    keys, bits = {}, {}
    for patches in ("1", "0"):
        path = tmp_path / f"patches{patches}.npy"
        env = dict(os.environ, TAIFRIC_TAICHI_PATCHES=patches)
        p = subprocess.run([sys.executable, "-c", _KEYS_SCRIPT, str(path)], check=True, capture_output=True,
                           text=True, env=env)
        keys[patches] = set(re.findall(r"\(key='(\w+)'\)", p.stdout + p.stderr))
        bits[patches] = np.load(path)
    assert len(keys["0"]) >= 3  # each kernel's key was logged
    assert keys["1"] == keys["0"]
    assert np.array_equal(bits["1"], bits["0"])


def test_a_ti_func_inlined_inside_its_own_inlining_gets_a_tree_of_its_own():
    """reuse_parsed_trees lends one tree to one inlining at a time: a ti.func that inlines
    itself (static recursion) and is inlined at several sites still adds up right."""
    import taichi as ti

    @ti.func
    def triangle(n: ti.template()):
        total = 0
        if ti.static(n > 0):
            total = n + triangle(n - 1)
        return total

    @ti.kernel
    def sums() -> ti.i32:
        return triangle(4) * 100 + triangle(2)

    assert sums() == 1003


def test_a_lent_tree_is_reset_to_what_the_parser_gave():
    """After the kernels of the session, every tree in the pool (reuse_parsed_trees) is, once
    reset, what Taichi's own path gives, ast.parse of its text with the decorators dropped:
    the same fields and positions (ast.dump), and no attribute the parser did not set (the
    transformer's ptr and caller are gone)."""
    import ast
    import taichi as ti
    from taifric.taichi_patches import PARSED_TREES

    @ti.func
    def length(v):
        return v.norm()  # an attribute of an Expr: the transformer sets ``caller``

    @ti.kernel
    def lengths() -> ti.f64:
        return length(ti.math.vec2(3.0, 4.0)) + length(ti.math.vec2(6.0, 8.0))

    assert lengths() == 15.0
    assert PARSED_TREES
    dirty = 0
    for text, trees in PARSED_TREES.items():
        fresh = ast.parse(text)
        fresh.body[0].decorator_list = []  # as _get_tree_and_ctx does to every tree
        for parsed in trees:
            dirty += any(len(node.__dict__) != len(keys) for node, keys in zip(parsed.nodes, parsed.fresh_keys))
            parsed.reset()
            assert ast.dump(parsed.tree, include_attributes=True) == ast.dump(fresh, include_attributes=True)
            for node, fresh_node in zip(ast.walk(parsed.tree), ast.walk(fresh)):
                assert set(node.__dict__) == set(fresh_node.__dict__)
    assert dirty  # the check saw trees the transformer had written on


def test_node_dispatch_raises_taichis_errors():
    """quick_node_dispatch keeps Taichi's error handling: an unsupported node (a lambda) and a
    name that is not defined give the same error type and message with and without it."""
    import re
    import taichi as ti
    from taichi.lang.ast import ast_transformer_utils as utils
    from taifric.taichi_patches import ORIGINALS

    def compile_error():
        @ti.func
        def bad_lambda():
            f = lambda: 1  # noqa: E731
            return f

        @ti.func
        def bad_name():
            return not_defined_anywhere  # noqa: F821

        found = []
        for body in (bad_lambda, bad_name):
            @ti.kernel
            def k():
                body()
            with pytest.raises(Exception) as info:
                k()
            found.append((type(info.value), str(info.value)))
        return found

    patched = compile_error()
    saved = utils.Builder.__call__
    utils.Builder.__call__ = ORIGINALS[(utils.Builder, "__call__")]
    try:
        plain = compile_error()
    finally:
        utils.Builder.__call__ = saved
    assert getattr(saved, "_taifric", False)
    assert [t for t, _ in patched] == [t for t, _ in plain]
    assert "Unsupported node" in patched[0][1] and "not_defined_anywhere" in patched[1][1]
    # the messages differ only in the kernel's name and line (another kernel each time)
    strip = lambda m: re.sub(r'File "[^"]*", line \d+, in \w+', "", m)  # noqa: E731
    assert [strip(m) for _, m in patched] == [strip(m) for _, m in plain]


def test_the_front_end_pauses_the_collector_and_restores_it():
    """no_cyclic_gc_in_front_end: the collector is off while a kernel is built, on again after,
    and left off where the process had turned it off."""
    import gc
    import taichi as ti

    seen = []

    @ti.func
    def note():
        ti.static(seen.append(gc.isenabled()))  # runs in the front end, at compile time
        return 1

    def build():
        @ti.kernel
        def k() -> ti.i32:
            return note()
        return k()

    assert gc.isenabled()
    assert build() == 1
    assert gc.isenabled()
    gc.disable()
    try:
        assert build() == 1
        assert not gc.isenabled()
    finally:
        gc.enable()
    assert seen == [False, False]


def test_a_tangential_run_with_pairs_prints_no_taichi_warnings(tmp_path):
    """The tangential history's compile-time helpers (history.wall_entries, entries,
    pair_entry) are plain Python called inside ti.funcs; Taichi's "Calling non-taichi
    function" warning, printed at every call site while it compiles, is filtered for them."""
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(tmp_path / "ticache"))  # compile here
    p = subprocess.run([sys.executable, "-m", "taifric", "simulate", "--particles", "3", "--height", "1.3",
                        "--box-length", "3", "--kt", "42", "--eta-t", "8.39", "--t-end", "1", "--json"],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert "non-taichi" not in p.stderr


_FRONT_END_NODES = textwrap.dedent("""
    import taifric as tf
    tf.init()
    from taichi.lang.ast import ast_transformer_utils as utils
    counted = [0]
    step = utils.Builder.__call__
    def call(self, ctx, node):
        counted[0] += 1
        return step(self, ctx, node)
    utils.Builder.__call__ = call
    tf.Simulation([tf.Scene()], tf.Protocol(t_end=10.0))  # its probe loads (or compiles) the kernel
    print(counted[0])
""")

#: AST nodes of the default kernel's front end (N = 1 rk4-event, records compiled in), which Taichi
#: 1.7 runs again on every offline-cache hit: ~13 ms of every command's start-up per 1000 nodes
#: (ARCHITECTURE.md, "Start-up"). 21 900 at this test's writing; unrolling the scan's candidates
#: took it to 47 000 (+0.5 s of CPU for a short `taifric simulate`), which this bound refuses.
FRONT_END_NODES_BUDGET = 26_000


def test_the_default_kernels_front_end_stays_small():
    """Start-up is mostly Taichi's front end re-run over the kernel's inlined ti.funcs: code
    growth there (unrolled scans, more inlined call sites) costs every short command."""
    p = subprocess.run([sys.executable, "-c", _FRONT_END_NODES], check=True, capture_output=True, text=True)
    nodes = int(p.stdout.strip().splitlines()[-1])
    assert 5_000 < nodes < FRONT_END_NODES_BUDGET, nodes
