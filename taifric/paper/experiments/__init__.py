"""Every experiment of the paper (docs/MODEL.md table), one module per figure (``fig01`` …
``fig11``).

Each module holds its figure's settings per mode (``QUICK``, ``FULL``, ``SMOKE``: the smoke
mode updates quick), ``estimate(c)`` (its cost, for the progress bar), its claims
(:class:`taifric.paper.claims.Claim` objects at module level, collected in ``CLAIMS``), and
``run(run, c, context)``: builds its ensembles (every parameter point a replica of one
:class:`taifric.Simulation`; a figure whose panels need another compiled model makes one
more), analyses them, and returns a :class:`FigureData` whose claims are the rows its Claims
judged. Nothing here is tuned to the paper's numbers: each verdict comes from its Claim's
Rule, and the rule's text in REPORT.md is written from that same Rule.

``c`` is one figure's settings in a mode; ``run(scenes, protocol, **kw)`` runs one ensemble
(the CLI's runner, which drives the progress bar).
"""
from __future__ import annotations

from types import SimpleNamespace

from . import fig01, fig02, fig03, fig04, fig05, fig06, fig07, fig08, fig09, fig10, fig11
from .common import DT, ETA, K, FigureData, weight  # noqa: F401  (the package's interface)

#: the figure modules in the paper's order (fig3 before fig5: μ_s)
MODULES = (fig01, fig02, fig03, fig04, fig05, fig06, fig07, fig08, fig09, fig10, fig11)
FIGURES = tuple(m.NAME for m in MODULES)
BY_NAME = {m.NAME: m for m in MODULES}
EXPERIMENTS = {m.NAME: m.run for m in MODULES}


def _mode(mode: str) -> dict:
    if mode == "quick":
        return {m.NAME: dict(m.QUICK) for m in MODULES}
    if mode == "full":
        return {m.NAME: dict(m.FULL) for m in MODULES}
    if mode == "smoke":  # tiny sizes of every figure (tests of the pipeline only: numbers are not meaningful)
        return {m.NAME: {**m.QUICK, **m.SMOKE} for m in MODULES}
    raise KeyError(mode)


MODES = ("quick", "full", "smoke")


def config(mode: str, overrides: dict | None = None) -> dict:
    """The settings of every figure in ``mode``; ``overrides`` {fig: {name: value}} replaces some."""
    d = _mode(mode)
    for k, v in (overrides or {}).items():
        d[k].update(v)
    return {k: SimpleNamespace(**v) for k, v in d.items()}


def estimate(name: str, c) -> float:
    """Estimated cost of a figure (replica-steps × weight), for the progress bar's ETA."""
    return BY_NAME[name].estimate(c)


def claims_of(name: str) -> dict:
    """The Claims a figure's module defines (key → Claim)."""
    return BY_NAME[name].CLAIMS
