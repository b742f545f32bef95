"""Agents behind one small protocol. ``AGENTS`` maps the names the CLI accepts to factories."""

from __future__ import annotations

from collections.abc import Callable

from d2m2n.agents.expert import ExpertAgent
from d2m2n.agents.vin import VINAgent
from d2m2n.errors import D2M2NError

# Every factory takes keyword options (checkpoint, dataset, size, device, corner_cutting, ...) and
# ignores those it does not use.
AGENTS: dict[str, Callable[..., object]] = {"expert": ExpertAgent, "vin": VINAgent}


def make_agent(name: str, **kwargs) -> object:
    """Build the agent called ``name``; raises :class:`D2M2NError` for an unknown name."""
    if name not in AGENTS:
        raise D2M2NError(f"unknown agent {name!r}; choose one of {', '.join(AGENTS)}")
    return AGENTS[name](**kwargs)
