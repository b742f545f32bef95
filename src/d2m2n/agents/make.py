"""Building an agent by its name (:data:`d2m2n.agents.AGENTS` declares them): the class or
factory behind each name, in each of the two settings."""

from __future__ import annotations

from collections.abc import Callable

from d2m2n.agents import AGENTS, check_agent
from d2m2n.agents.bayes import BayesOracleAgent
from d2m2n.agents.d2m2n import D2M2NAgent, d2m2n_bfs, d2m2n_own, d2m2n_paper
from d2m2n.agents.expert import ExpertAgent, TeamExpertAgent
from d2m2n.agents.magat import MAGATAgent
from d2m2n.agents.oracle import OracleAgent
from d2m2n.agents.vin import vin_agent
from d2m2n.configs import flag
from d2m2n.errors import D2M2NError

# Every factory takes keyword options (checkpoint, dataset, size, device, corner_cutting, grids,
# ...) and ignores those it does not use.
FULL_AGENTS: dict[str, Callable[..., object]] = {
    "expert": ExpertAgent,
    "vin": vin_agent,
    "magat": MAGATAgent,
}
SIM_AGENTS: dict[str, Callable[..., object]] = {
    "d2m2n": D2M2NAgent,
    "d2m2n-own": d2m2n_own,
    "d2m2n-bfs": d2m2n_bfs,
    "d2m2n-paper": d2m2n_paper,
    "magat": MAGATAgent,
    "oracle": OracleAgent,
    "oracle-bayes": BayesOracleAgent,
    "expert": TeamExpertAgent,
}


def make_agent(name: str, full_observability: bool = True, **kwargs) -> object:
    """Build the agent called ``name`` for the chosen setting; clear errors for bad names."""
    check_agent(name)
    table = FULL_AGENTS if full_observability else SIM_AGENTS
    if not (AGENTS[name].full if full_observability else AGENTS[name].sim):
        other = "without" if full_observability else "with"
        raise D2M2NError(f"agent {name!r} runs only {other} {flag('full_observability')}")
    return table[name](**kwargs)
