"""Every experiment ``d2m2n reproduce`` runs, in the order of its report: adding one is its own
module (with its ``EXPERIMENT``), a line here and its docs."""

from __future__ import annotations

from d2m2n.experiments import Experiment, e1, e2, e3_e5, e6, e7, e8, mapf, pogema

EXPERIMENTS: tuple[Experiment, ...] = (
    e1.EXPERIMENT,
    e2.EXPERIMENT,
    e3_e5.EXPERIMENT,
    e6.EXPERIMENT,
    e7.EXPERIMENT,
    e8.EXPERIMENT,
    mapf.EXPERIMENT,
    pogema.EXPERIMENT,
)
HEADLINE: tuple[Experiment, ...] = (
    e2.EXPERIMENT,
    e3_e5.EXPERIMENT,
    e1.EXPERIMENT,
    e8.EXPERIMENT,
)
"""The experiments with rows in ``headline.md``, in its order: the planner alone, the team, the
memory alone, scale."""
BY_NAME: dict[str, Experiment] = {name: x for x in EXPERIMENTS for name in x.names}
"""Each result name's experiment."""


def names_using(model: str) -> tuple[str, ...]:
    """The results that evaluate the full run's retrained ``model`` (``d2m2n``, ``magat``)."""
    return tuple(n for x in EXPERIMENTS if model in x.uses for n in x.names)
