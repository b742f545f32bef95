"""The agents' declarations are the one list: every name builds, in the settings it claims, and
the experiments, the CLI's help and the figures read the same names."""

import dataclasses

import pytest

from d2m2n.agents import AGENTS, NAMES, PLANNING_AGENTS, agent_spec, check_agent, memory_agents
from d2m2n.agents.make import FULL_AGENTS, SIM_AGENTS, make_agent
from d2m2n.configs.evaluate import EvaluateConfig
from d2m2n.errors import D2M2NError
from d2m2n.experiments.figures import style


def test_every_declared_agent_has_a_factory_in_each_setting_it_claims():
    assert {a for a in NAMES if AGENTS[a].full} == set(FULL_AGENTS)
    assert {a for a in NAMES if AGENTS[a].sim} == set(SIM_AGENTS)


def test_variants_run_a_declared_agent_under_other_rules():
    variants = {a: s for a, s in AGENTS.items() if s.base is not None}
    assert set(variants) == {"oracle-alone", "expert-freeze"}
    for s in variants.values():
        assert s.base in NAMES and s.world and set(s.world) <= {"comm_range", "coordination"}
    assert "oracle-alone" not in NAMES  # not an option of evaluate
    with pytest.raises(D2M2NError, match="unknown agent 'oracle-alone'"):
        check_agent("oracle-alone")
    assert agent_spec("oracle-alone").world == {"comm_range": 0}


def test_what_the_declarations_say_is_what_the_experiments_and_evaluate_use():
    assert memory_agents() == ("d2m2n", "d2m2n-own", "d2m2n-bfs")
    assert AGENTS["d2m2n-paper"].memory == "paper"
    assert set(PLANNING_AGENTS) == {"vin", "d2m2n", "d2m2n-own", "d2m2n-paper"}
    labels = [s.label for s in AGENTS.values()]
    assert len(set(labels)) == len(labels)  # no two agents share a legend entry
    assert style("oracle") == ("#2ca02c", "s", "Oracle")
    assert style("magat-sampled") == ("#333333", ".", "magat-sampled")  # a result key only


def test_the_evaluate_help_names_every_agent():
    text = next(f for f in dataclasses.fields(EvaluateConfig) if f.name == "agent").metadata["help"]
    missing = [a for a in NAMES if f"{a} (" not in text]
    assert not missing, missing


def test_an_agent_asked_for_the_wrong_setting_says_which_it_needs():
    with pytest.raises(D2M2NError, match="runs only with --full-observability"):
        make_agent("vin", False)
    with pytest.raises(D2M2NError, match="runs only without --full-observability"):
        make_agent("oracle", True)
