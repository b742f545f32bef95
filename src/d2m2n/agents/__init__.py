"""Every agent, declared once: its name, what it is called in tables and figures, what it reads,
whether it carries the learned memory, and the settings it runs in. The experiments, the CLI and
the docs read this table; :func:`d2m2n.agents.make.make_agent` builds an agent by its name.

Two protocols: full observability (:class:`d2m2n.world.rollout.FullObservabilityPolicy`, the
single-robot table E2) and the multi-robot world (:class:`d2m2n.world.sim.Agent`). A *variant*
(``oracle-alone``, ``expert-freeze``) is an agent run under other world rules, named in the
experiments' tables; it is not an option of ``d2m2n evaluate``.

This module imports no torch: the command line reads it for its help.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from d2m2n.errors import D2M2NError


@dataclass(frozen=True)
class AgentSpec:
    """One agent (or variant) and what the rest of the project needs to know of it."""

    name: str
    """The name the CLI and the results use."""
    label: str
    """Its name in tables and figure legends."""
    style: tuple[str, str]
    """Its colour and marker in figures."""
    reads: str
    """What it plans on: the true map, or a belief built from its views and messages."""
    memory: str | None = None
    """The learned memory it carries: ``"chosen"`` (the one ``--memory`` names), ``"paper"``
    (always the paper's H=32 memory), or ``None``."""
    vin: bool = False
    """It plans with a VIN checkpoint, on the whole map or a window (``--vin-scope``)."""
    full: bool = False
    """It runs under full observability (``--full-observability``)."""
    sim: bool = True
    """It runs in the multi-robot world."""
    delta_messages: bool = False
    """Its messages can be sent incrementally (``--messages delta``)."""
    base: str | None = None
    """A variant: the agent it runs."""
    world: dict = field(default_factory=dict)
    """A variant: the world rules it changes (``comm_range``, ``coordination``)."""


def _agents(*specs: AgentSpec) -> dict[str, AgentSpec]:
    return {s.name: s for s in specs}


TRUE_MAP = "the true map"
BELIEF = "its views and its neighbours' messages"

AGENTS: dict[str, AgentSpec] = _agents(
    AgentSpec("d2m2n", "D2M2N", ("#1f77b4", "o"), BELIEF, "chosen", vin=True, delta_messages=True),
    AgentSpec(
        "d2m2n-own",
        "D2M2N + own map",
        ("#9467bd", "D"),
        BELIEF + ", and its own map of what it saw",
        "chosen",
        vin=True,
        delta_messages=True,
    ),
    AgentSpec("d2m2n-bfs", "D2M2N, BFS for the VIN", ("#aec7e8", "o"), BELIEF, "chosen"),
    AgentSpec(
        "d2m2n-paper", "D2M2N, the paper's H=32 memory", ("#1f77b4", "*"), BELIEF, "paper", vin=True
    ),
    AgentSpec(
        "magat", "MAGAT", ("#d62728", "^"), "its views and its neighbours' features", full=True
    ),
    AgentSpec("oracle", "Oracle", ("#2ca02c", "s"), BELIEF + " (exact)", delta_messages=True),
    AgentSpec("oracle-bayes", "Oracle, Bayesian grid", ("#17becf", "P"), BELIEF + " (Bayesian)"),
    AgentSpec("expert", "expert (true map)", ("#7f7f7f", "x"), TRUE_MAP, full=True),
    AgentSpec("vin", "VIN", ("#ff7f0e", "o"), TRUE_MAP, vin=True, full=True, sim=False),
    AgentSpec(
        "oracle-alone",
        "Oracle, no comm.",
        ("#8c564b", "v"),
        "its views alone",
        base="oracle",
        world={"comm_range": 0},
    ),
    AgentSpec(
        "expert-freeze",
        "expert, freeze rule",
        ("#999999", "x"),
        TRUE_MAP,
        base="expert",
        world={"coordination": "none"},
    ),
)
"""Every agent and variant, in the order tables list them."""

NAMES = tuple(a for a, s in AGENTS.items() if s.base is None)
"""The agents ``d2m2n evaluate --agent`` takes."""
PLANNING_AGENTS = tuple(a for a in NAMES if AGENTS[a].vin)
"""The agents whose VIN plans the whole map or a window (``--vin-scope``)."""


def agent_spec(name: str) -> AgentSpec:
    """The declaration of agent (or variant) ``name``; one line naming them all otherwise."""
    if name not in AGENTS:
        raise D2M2NError(f"unknown agent {name!r}; choose one of {', '.join(NAMES)}")
    return AGENTS[name]


def check_agent(name: str) -> None:
    """One line naming the agents when ``name`` is not one of them."""
    if name not in NAMES:
        raise D2M2NError(f"unknown agent {name!r}; choose one of {', '.join(NAMES)}")


def memory_agents() -> tuple[str, ...]:
    """The agents that run on the memory ``--memory`` names."""
    return tuple(a for a in NAMES if AGENTS[a].memory == "chosen")


def label(name: str) -> str:
    """Agent ``name``'s name in tables and figures (itself when it is not declared)."""
    return AGENTS[name].label if name in AGENTS else name
