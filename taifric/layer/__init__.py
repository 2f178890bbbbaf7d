"""Many discs: a sheared granular layer between the rough walls (issue 13).

- :mod:`.kernels`: discs in parallel inside a replica, velocity Verlet, cell + neighbour lists;
- :mod:`.simulation`: :class:`LayerSimulation` (any Protocol, records, observables) and
  :func:`make_simulation`, which picks the engine by size;
- :mod:`.packing`: seeded settled random packings (the default start when N discs do not
  fit the paper's one row);
- :mod:`.observables`: profiles, coordination number, collision rate, h(t).
"""
from .dispatch import CROSSOVER_PARTICLES, make_simulation, uses_layer_engine

__all__ = ["LayerSimulation", "make_simulation", "uses_layer_engine", "CROSSOVER_PARTICLES"]


def __getattr__(name):
    # imported when first used: a run of the small-N engine (taifric simulate's default)
    # does not pay for the many-disc kernels' definitions at start-up
    if name == "LayerSimulation":
        from .simulation import LayerSimulation
        return LayerSimulation
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
