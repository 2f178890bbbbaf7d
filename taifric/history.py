"""The tangential history ξ of the register engine, kept in local variables for a whole call.

With tangential springs (K_t > 0) every contact carries a displacement ξ (MODEL.md, eq. 3)
that persists while the contact lasts; the ndarray ``xi[r, slot, key]`` holds it between
calls, one entry per contact key (4 N S wall keys and N(N-1)/2 pairs, :mod:`taifric.scan`).
Inside ``advance`` the few contacts a replica can touch live in ``rep.hist``, a local struct:

- ``val[slot, e]``: ξ of entry e in every integrator slot of :mod:`taifric.layout`
  (S_STATE ξ, S_K1..S_K4 the rates, S_TMP a stage's ξ, S_END the end of an RK4 step): the
  steppers combine these exactly as they would the ndarray slots, entry by entry;
- wall entries: ``cap`` per (particle i, wall w), ``key[e]`` the contact key held (-1: free),
  ``used[e]`` whether a right-hand side touched it in the current step;
- pair entries: one per pair, always held (after the wall entries).

With N a run-time number (``m.runtime``) the struct has room for m.n (the kernel's capacity,
``kernels.RUNTIME_CAPACITIES``) particles; the entries in use are those of the state's N (``rep.n``): its wall entries,
then its pairs (:func:`wall_entries`, :func:`entries`), so every loop runs over them only.

A contact key lives either in an entry (the entry is the truth) or only in the ndarray.
``preload`` takes every candidate contact of the start state into entries (so Verlet's
stored rate, nonzero only at contacts touching at that state, is never left behind);
a touching contact not yet held is taken in on first touch (``wall_entry``), with the
values of an idle contact (rates 0, stage and end ξ equal to ξ): a contact that was not
touching had rate 0 in every earlier stage of the step, so this gives the same bits as the
ndarray slots. At each step start an entry that no right-hand side touched in the step
before goes back to the ndarray (``retire_idle``); ``store`` writes every entry back at the
end of the call. Only S_STATE (and Verlet's S_K1, carried between steps) go back: the other
slots are rebuilt from S_STATE in every step.

Every loop over entries runs at run time (``for e in range(...)``, not ``ti.static``): ``key``,
``used`` and ``val`` are each one local array indexed at run time, which Taichi keeps as a
stack array instead of splitting it into scalars, so a wall visit finds its entry with a
short loop and reads or writes it by index. Unrolled (every entry its own scalars, cap-way
compares at every visit) the kernel was about twice as large to compile and no faster
(ARCHITECTURE.md, "State in registers").

``cap`` is the most semicircles of one wall a disc's lookup can list (the reach over the
period, or the cell table's width, :func:`history_slots`). The entries held in one step are
contacts touching within two steps of the current position, all in today's candidate list
(the reach has a margin), so ``cap`` entries suffice; were they to run out, the replica
stops with ``STATUS_HISTORY`` (the guard), never with wrong bits.
"""
import math
import warnings
from typing import NamedTuple

import numpy as np
import taichi as ti

from . import layout as Lo
from .scan import Visitor, scan_contacts


def history_slots(tab_geom: np.ndarray, tab_cells: np.ndarray, regular: bool) -> int:
    """Entries per (disc, wall): the most candidates one lookup of a wall can list."""
    if not regular:
        return int(tab_cells.shape[2])
    reach, period = tab_geom[:, Lo.G_REACH], tab_geom[:, Lo.G_PERIOD]
    return int(max(math.floor(2.0 * reach[w] / period[w]) + 1 for w in range(2)))


#: wall_entries, entries and pair_entry are plain Python on purpose: with N compiled in they
#: give the compile-time ints the loops and indices need, with N a run-time number Taichi
#: expressions. Taichi warns at every call of a non-taichi function inside a ti.func (its
#: scope is not transformed; here there is nothing to transform): not for these three.
warnings.filterwarnings("ignore", message=r'.*Calling non-taichi function "(history\.)?(wall_entries|entries|pair_entry)"',
                        category=SyntaxWarning)


def wall_entries(m, rep):
    """Wall entries in use: ``cap`` per (particle, wall) of the replica's N (a compile-time int,
    or an expression of the run-time N); the pair entries follow them."""
    return 2 * rep.n * m.cap


def entries(m, rep):
    """Entries in use: the wall entries, then one per pair."""
    return wall_entries(m, rep) + (Lo.n_pairs(rep.n) if m.pairs else 0)


def history_type(m):
    """The local struct of the history entries of model m (m.cap, m.history_walls, ...)."""
    walls = max(1, m.history_walls)
    return ti.types.struct(key=ti.types.vector(walls, ti.i32), used=ti.types.vector(walls, ti.i32),
                           val=ti.types.matrix(Lo.NSLOT, m.history_entries, float), overflow=ti.i32)


@ti.func
def empty(m: ti.template()):
    """No entry held."""
    h = m.History(key=ti.Vector([-1] * max(1, m.history_walls), ti.i32), used=ti.Vector([0] * max(1, m.history_walls),
                                                                                          ti.i32),
                  val=ti.Matrix.zero(float, Lo.NSLOT, m.history_entries), overflow=0)
    return h


@ti.func
def _take(m: ti.template(), rep: ti.template(), e, key):
    """Entry e takes contact ``key`` from the ndarray, as an idle contact: ξ (and Verlet's
    carried rate) loaded, the other rates 0, stage and end ξ equal to ξ."""
    xi = rep.xi[rep.r, Lo.S_STATE, key]
    for slot in ti.static(range(Lo.NSLOT)):
        if ti.static(slot in (Lo.S_STATE, Lo.S_TMP, Lo.S_END)):
            rep.hist.val[slot, e] = xi
        elif ti.static(m.verlet and slot == Lo.S_K1):
            rep.hist.val[slot, e] = rep.xi[rep.r, Lo.S_K1, key]
        else:
            rep.hist.val[slot, e] = 0.0


@ti.func
def _give_back(m: ti.template(), rep: ti.template(), e, key):
    rep.xi[rep.r, Lo.S_STATE, key] = rep.hist.val[Lo.S_STATE, e]
    if ti.static(m.verlet):
        rep.xi[rep.r, Lo.S_K1, key] = rep.hist.val[Lo.S_K1, e]


@ti.func
def wall_entry(m: ti.template(), rep: ti.template(), i: ti.template(), w: ti.template(), key):
    """The entry that holds wall contact ``key`` of (i, w), taking it into a free one of
    (i, w)'s ``cap`` entries if none does; -1 (and the overflow flag) if all are held."""
    base = (i * 2 + w) * m.cap
    found = -1
    free = -1
    for e in range(base, base + m.cap):
        held = rep.hist.key[e]
        if held == key:
            found = e
        if held < 0:
            free = e
    if found < 0:
        if free < 0:
            rep.hist.overflow = 1
        else:
            found = free
            rep.hist.key[free] = key
            _take(m, rep, free, key)
    return found


@ti.func
def wall_get(rep: ti.template(), e, slot: ti.template()):
    """val[slot] of wall entry e (0 for e = -1); marks it touched in this step."""
    value = 0.0
    if e >= 0:
        value = rep.hist.val[slot, e]
        rep.hist.used[e] = 1
    return value


@ti.func
def wall_put(rep: ti.template(), e, slot: ti.template(), value):
    if e >= 0:
        rep.hist.val[slot, e] = value


def pair_entry(m, rep, i, j):
    """Entry of the pair i < j (after the wall entries, in pair-key order; a compile-time int,
    or an expression when N is a run-time number)."""
    return wall_entries(m, rep) + i * rep.n - i * (i + 1) // 2 + (j - i - 1)


@ti.func
def reset(m: ti.template(), rep: ti.template(), key, first_pair):
    """ξ = 0 for contact ``key`` (a contact begins or ends), in its entry or in the ndarray."""
    held = False
    for e in range(wall_entries(m, rep)):
        if rep.hist.key[e] == key:
            rep.hist.val[Lo.S_STATE, e] = 0.0
            held = True
    if ti.static(m.pairs):
        if key >= first_pair:  # pair keys follow the wall keys, their entries the wall entries
            rep.hist.val[Lo.S_STATE, wall_entries(m, rep) + key - first_pair] = 0.0
            held = True
    if not held:
        rep.xi[rep.r, Lo.S_STATE, key] = 0.0


@ti.func
def retire_idle(m: ti.template(), rep: ti.template()):
    """Step start: entries no right-hand side touched in the step before go back to the ndarray."""
    for e in range(wall_entries(m, rep)):
        held = rep.hist.key[e]
        if held >= 0 and rep.hist.used[e] == 0:
            _give_back(m, rep, e, held)
            rep.hist.key[e] = -1
        rep.hist.used[e] = 0


@ti.func
def store(m: ti.template(), rep: ti.template(), first_pair):
    """End of the call: every entry back to the ndarray."""
    for e in range(wall_entries(m, rep)):
        held = rep.hist.key[e]
        if held >= 0:
            _give_back(m, rep, e, held)
    if ti.static(m.pairs):
        for e in range(wall_entries(m, rep), entries(m, rep)):
            _give_back(m, rep, e, first_pair + e - wall_entries(m, rep))


@ti.func
def combine(m: ti.template(), rep: ti.template(), dst: ti.template(), base: ti.template(), coeff,
            k: ti.template()):
    """ξ[dst] = ξ[base] + coeff ξ[k] in every entry."""
    for e in range(entries(m, rep)):
        rep.hist.val[dst, e] = rep.hist.val[base, e] + coeff * rep.hist.val[k, e]


@ti.func
def copy(m: ti.template(), rep: ti.template(), dst: ti.template(), src: ti.template()):
    for e in range(entries(m, rep)):
        rep.hist.val[dst, e] = rep.hist.val[src, e]


@ti.func
def clear(m: ti.template(), rep: ti.template(), dst: ti.template()):
    for e in range(entries(m, rep)):
        rep.hist.val[dst, e] = 0.0


@ti.func
def rk4_end(m: ti.template(), rep: ti.template(), sixth):
    """ξ[S_END] = ξ + h/6 (k1 + 2 k2 + 2 k3 + k4), summed left to right."""
    for e in range(entries(m, rep)):
        rep.hist.val[Lo.S_END, e] = rep.hist.val[Lo.S_STATE, e] + sixth * (
            rep.hist.val[Lo.S_K1, e] + 2.0 * rep.hist.val[Lo.S_K2, e] + 2.0 * rep.hist.val[Lo.S_K3, e]
            + rep.hist.val[Lo.S_K4, e])


class _PreloadEnv(NamedTuple):
    m: object
    rep: object


class _Preload(Visitor):
    """Visitor: every candidate wall contact of the state taken into an entry."""

    @staticmethod
    @ti.func
    def wall(ctx: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
        entry = wall_entry(env.m, env.rep, i, w, key)
        wall_get(env.rep, entry, Lo.S_STATE)  # marked touched: kept through the first step


@ti.func
def preload(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template(), first_pair):
    """Start of a call: the pairs and every candidate wall contact of y into entries."""
    if ti.static(m.pairs):
        for e in range(wall_entries(m, rep), entries(m, rep)):
            _take(m, rep, e, first_pair + e - wall_entries(m, rep))
    unused = 0
    env = ti.static(_PreloadEnv(m, rep))
    scan_contacts(m, geo, y, _Preload, unused, env)
