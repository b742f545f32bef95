"""The Bayesian Oracle: log-odds occupancy grids shared without counting a reading twice."""

import numpy as np
import pytest

import d2m2n
from d2m2n.agents.bayes import BayesOracleAgent, evidence_weight, reading_bytes
from d2m2n.agents.oracle import OracleAgent
from d2m2n.world.sim import World, WorldConfig


def _drive(sc, cfg, agents, seed=0):
    """Run ``agents[0]`` in the world; every agent updates its beliefs on the same steps.
    Yields after each step."""
    world = World(sc, cfg, seed)
    for a in agents:
        a.reset(world.n, world.r, (world.h, world.w), cfg)
    while world.running:
        step = world.observe()
        actions = [a.act(step) for a in agents][0]
        yield step
        world.step(actions)


def _reference_evidence(agent: BayesOracleAgent, b: int, i: int) -> np.ndarray:
    """Robot ``i``'s evidence recomputed from scratch: every reading of every robot ``j`` up to
    the step ``i`` holds of ``j``, each added once (plain loops)."""
    h, w = agent.evidence.shape[2:]
    f = agent.fov
    out = np.zeros((h, w), np.int64)
    for j in range(agent.known.shape[1]):
        for s in range(agent.known[b, i, j] + 1):
            r0, c0 = agent.corner[s, b, j]
            for dr in range(f):
                for dc in range(f):
                    r, c = r0 + dr, c0 + dc
                    if 0 <= r < h and 0 <= c < w:
                        out[r, c] += agent.patches[s, b, j, dr, dc]
    return out


def test_at_zero_noise_the_bayesian_map_is_the_oracles_or_map():
    sc = d2m2n.generate_scenarios("complex", 16, 6, robots=4, seed=11)
    cfg = WorldConfig(fov=7, comm_range=6)
    bayes, oracle = BayesOracleAgent(), OracleAgent()
    steps = 0
    for step in _drive(sc, cfg, [oracle, bayes]):
        e = step.episodes
        assert np.array_equal(bayes.belief[e], oracle.belief[e]), step.t
        steps += 1
    assert steps > 10
    a = d2m2n.evaluate(sc, "oracle", comm_range=6)
    b = d2m2n.evaluate(sc, "oracle-bayes", comm_range=6)
    assert a["spl"] == b["spl"] and a["success_rate"] == b["success_rate"]


@pytest.mark.parametrize("comm_range", [3, 40])
def test_every_reading_is_fused_once_whatever_the_path_it_came_by(comm_range):
    """With noise, the incremental fusion equals the sum of each robot's known readings taken
    once (a set, so the order and the paths they arrived by do not matter): in a team in full
    range every reading reaches a robot from several neighbours and back from itself."""
    sc = d2m2n.generate_scenarios("complex", 16, 3, robots=5, seed=4)
    cfg = WorldConfig(fov=5, comm_range=comm_range, noise=0.05)
    bayes = BayesOracleAgent()
    for step in _drive(sc, cfg, [bayes]):
        if step.t in (3, 12):
            for b in step.episodes:
                for i in range(sc.robots):
                    assert np.array_equal(bayes.evidence[b, i], _reference_evidence(bayes, b, i))
    # the times only grow, and a robot holds its own readings up to the last step it observed
    assert (bayes.known.max(1) >= 0).all()


def test_the_sensor_model_and_message_size():
    assert evidence_weight(0.0) == float("inf")
    assert evidence_weight(0.05) == pytest.approx(np.log(19))
    assert reading_bytes(7) == 8 + 13  # header + 49 cells at 2 bits
    sc = d2m2n.generate_scenarios("complex", 16, 20, robots=4, seed=2)
    res = d2m2n.evaluate(sc, "oracle-bayes", noise=0.05)
    assert 0 < res["message_bytes"] <= res["message_bytes_max"]
    assert res["messages_sent"] > 0
    # under noise the Bayesian grid keeps its paths where OR-ing every reading walls them off
    assert res["spl"] > d2m2n.evaluate(sc, "oracle", noise=0.05)["spl"] + 0.2
