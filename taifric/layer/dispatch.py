"""Which engine runs an ensemble: the small-N engine (taifric.simulation, replicas in
parallel, O(N²) pairs) or the many-disc engine (taifric.layer, discs in parallel).

The many-disc engine integrates with velocity Verlet only (event location, the small-N
default, is not practical with 10^4 discs), so it takes a scene that the small-N engine
cannot (N > 64, per-disc radii, a normal load), or one run with ``integrator="verlet"`` at
N >= CROSSOVER_PARTICLES, where it is faster for one replica (taifric/bench/layer.py,
renders/bench/LAYER.md). Below that, and for any rk4 run, the small-N engine stays as it is.
"""
from __future__ import annotations

from ..errors import ParameterError
from ..integrators import DEFAULT_INTEGRATOR
from ..scene import Scene

#: Measured (taifric/bench/layer.py, renders/bench/LAYER.md, one replica, Verlet, side by side): the
#: many-disc engine with replicas in parallel is 2.4-4.6x faster than the small-N engine already at
#: N = 2-64. The small-N engine is kept below this N all the same: it has rk4-event (the
#: event-located default) and replicas in SIMD lanes, which the many-disc engine has not.
CROSSOVER_PARTICLES = 65


def uses_layer_engine(scenes, integrator=None) -> bool:
    scenes = [scenes] if isinstance(scenes, Scene) else list(scenes)
    if any(s.many_disc for s in scenes):
        return True
    return integrator == "verlet" and scenes[0].particles >= CROSSOVER_PARTICLES


def make_simulation(scenes, protocol, integrator=None, **options):
    """A Simulation or a LayerSimulation for ``scenes`` (see the module docstring).

    integrator None: the engine's default (rk4-event for the small-N engine, verlet for many
    discs). options: those both engines take (dt, record, record_every, collisions, ...).
    """
    if uses_layer_engine(scenes, integrator):
        if integrator not in (None, "verlet"):
            raise ParameterError("integrator", f"{integrator!r} for a many-disc scene (N > 64, per-disc radii "
                                 "or a normal load): event location with 10^4 discs is not practical", "verlet")
        from .simulation import LayerSimulation
        options.pop("lanes", None)  # replicas in SIMD lanes are the small-N engine's (taifric.lanes)
        return LayerSimulation(scenes, protocol, **options)
    from ..simulation import Simulation
    return Simulation(scenes, protocol, integrator=integrator or DEFAULT_INTEGRATOR, **options)
