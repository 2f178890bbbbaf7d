"""Loops over particles written once, unrolled (N compiled in) or run at run time (N a number).

The register engine's ``ti.func``s loop over particles and pairs as

    for i in ti.static(m.particles(geo.n)):
        for j in ti.static(m.partners(i, geo.n)):

With N compiled in (``kernels.Model`` of N <= ``kernels.MAX_COMPILED_PARTICLES``) these are
``range(N)`` and ``range(i + 1, N)``: Taichi unrolls them, every index is a constant and the
state vector is split into scalars (registers). For the run-time model (N from
``MAX_COMPILED_PARTICLES`` + 1 to ``kernels.RUNTIME_MAX_PARTICLES``, one kernel per capacity) they
are :class:`RunTimeRange` objects, which Taichi's static-for machinery iterates once: the
iteration opens a run-time range-for in the kernel being built, hands its loop variable to
the body as ``i``, and closes the loop when the body is built. The body is the same code in
both cases; with a run-time ``i`` the local vectors it indexes stay stack arrays (Taichi
scalarises only locals indexed by constants).

Why not two loop forms: Taichi decides from the syntax whether a loop is static
(``for ... in ti.static(...)`` is unrolled, ``for ... in range(...)`` runs), so one loop
statement cannot be both; writing every particle loop twice would write its body twice.

Rules for a loop body over a :class:`RunTimeRange`: no ``break`` or ``continue`` (Taichi
would apply them to its static iteration, leaving the run-time loop open), and no
``ti.static`` test of ``i`` or ``j`` (they are run-time values there).
"""
import taichi as ti
from taichi._lib import core as _ti_core
from taichi.lang import impl
from taichi.lang.expr import Expr


class RunTimeRange(tuple):
    """range(begin, end) run at run time inside a ``for ... in ti.static(...)`` loop.

    A tuple (empty) only so that ``ti.static`` accepts it; iterating it (Taichi's static
    for does, while it builds the kernel) yields one loop variable inside a run-time loop.
    """

    def __new__(cls, begin, end):
        self = super().__new__(cls)
        self.begin = begin
        self.end = end
        return self

    def __iter__(self):
        builder = impl.get_runtime().compiling_callable.ast_builder()
        begin = ti.cast(Expr(self.begin), ti.i32)
        end = ti.cast(Expr(self.end), ti.i32)
        index = Expr(builder.make_id_expr(""))
        where = _ti_core.DebugInfo(impl.get_runtime().get_current_src_info())
        builder.begin_frontend_range_for(index.ptr, begin.ptr, end.ptr, where)
        yield index
        builder.end_frontend_range_for()

    def __bool__(self):  # an empty tuple would be false
        return True

    def __repr__(self):
        return f"RunTimeRange({self.begin!r}, {self.end!r})"
