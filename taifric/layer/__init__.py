"""Many discs: a sheared granular layer between the rough walls (issue 13).

- :mod:`.kernels`: discs in parallel inside a replica, velocity Verlet, cell + neighbour lists;
- :mod:`.simulation`: :class:`LayerSimulation` (any Protocol, records, observables) and
  :func:`make_simulation`, which picks the engine by size;
- :mod:`.packing`: seeded settled random packings (the default start when N discs do not
  fit the paper's one row);
- :mod:`.observables`: profiles, coordination number, collision rate, h(t).
"""
from .simulation import LayerSimulation
from .dispatch import CROSSOVER_PARTICLES, make_simulation, uses_layer_engine

__all__ = ["LayerSimulation", "make_simulation", "uses_layer_engine", "CROSSOVER_PARTICLES"]
