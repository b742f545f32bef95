"""Incremental messages (d2m2n.world.comms): the batched byte count against the plain per-link
protocol, exactness of what receivers rebuild, and the agents acting the same with either."""

import numpy as np
import pytest

from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.comms import DeltaLinks, delta_reference, link_bytes


def _run(msgs, hears, initial, block_bits, batch_split=False):
    """DeltaLinks over one episode's ``msgs`` (T, R, K, L), stepped as episode 0 of 2 (episode
    1 gets other messages and no links, so it must not change the counts)."""
    steps, robots = msgs.shape[:2]
    links = DeltaLinks(2, robots, initial, block_bits)
    for t in range(steps):
        if batch_split:  # the episodes stepped one at a time, as when some have ended
            links.step(t, np.array([0]), msgs[t][None], hears[t][None])
            links.step(t, np.array([1]), msgs[t][None] + 1, np.zeros_like(hears[t])[None])
        else:
            two = np.stack([msgs[t], msgs[t] + 1])
            links.step(t, np.array([0, 1]), two, np.stack([hears[t], np.zeros_like(hears[t])]))
    return links.stats()


@pytest.mark.parametrize("seed", range(6))
def test_batched_bytes_are_the_plain_protocols_when_values_only_grow(seed):
    rng = np.random.default_rng(seed)
    steps, robots, blocks, length = 25, 4, 9, 3
    initial = rng.integers(0, 3, (blocks, length))
    grow = (rng.random((steps, robots, blocks, length)) < 0.08) * rng.integers(1, 4, (1,))
    msgs = initial + np.cumsum(grow, axis=0)  # each robot's values only grow (max aggregator)
    hears = rng.random((steps, robots, robots)) < 0.4
    hears[:, np.arange(robots), np.arange(robots)] = False
    sizes, held = delta_reference(initial, msgs, hears, 12)
    for split in (False, True):
        got = _run(msgs, hears, initial, 12, split)
        assert got["messages_sent"] == len(sizes) == int(hears.sum())
        assert got["bytes_sent"] == sum(sizes)
        assert got["message_bytes_max"] == max(sizes)
    # exact: every receiver's copy of a neighbour it hears is that neighbour's message
    t, j, i = np.nonzero(hears)
    assert np.array_equal(held[t, j, i], msgs[t, i])
    assert sum(sizes) < len(sizes) * int(link_bytes(np.array(blocks), blocks, 12))


def test_batched_bytes_never_fall_below_the_plain_protocols_on_any_values():
    rng = np.random.default_rng(11)
    steps, robots, blocks = 30, 3, 5
    initial = np.zeros((blocks, 2))
    msgs = rng.integers(0, 2, (steps, robots, blocks, 2)) * (rng.random((steps, 1, 1, 1)) < 0.5)
    hears = rng.random((steps, robots, robots)) < 0.6
    hears[:, np.arange(robots), np.arange(robots)] = False
    sizes, held = delta_reference(initial, msgs, hears, 64)
    got = _run(msgs, hears, initial, 64)
    t, j, i = np.nonzero(hears)
    assert np.array_equal(held[t, j, i], msgs[t, i])
    assert got["bytes_sent"] >= sum(sizes) and got["messages_sent"] == len(sizes)


def test_link_bytes_are_the_bitmap_and_the_patched_blocks():
    assert int(link_bytes(np.array(0), 64, 48)) == 8  # 64 blocks: an 8-byte bitmap
    assert int(link_bytes(np.array(3), 64, 3 * 16)) == 8 + 18  # 3 blocks of 16 values x 3 bits
    assert int(link_bytes(np.array(1), 9, 12)) == 2 + 2  # 12 bits round up to 2 bytes


@pytest.fixture(scope="module")
def sc16():
    return generate_scenarios("complex", 16, 4, robots=4, seed=91)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("agent", "opts"),
    [
        ("oracle", {}),
        ("d2m2n", {"memory": "grid"}),
        ("d2m2n-own", {"memory": "grid", "message_bits": 3}),
    ],
)
def test_delta_messages_change_the_bytes_not_what_the_robots_do(sc16, agent, opts):
    full = evaluate(sc16, agent, seed=3, **opts)
    delta = evaluate(sc16, agent, seed=3, messages="delta", **opts)
    for key in ("spl", "asa", "success_rate", "decisions", "neighbours_per_step"):
        assert delta[key] == full[key], key
    assert delta["messages"] == "delta" and full["messages"] == "full"
    assert delta["message_bytes_full"] == full["message_bytes"]
    assert 0 < delta["message_bytes"] < full["message_bytes"]
    assert delta["message_bytes_max"] >= delta["message_bytes"]
    per_step = delta["message_bytes"] * delta["messages_sent"] / delta["robot_steps"]
    assert delta["bytes_received_per_robot_step"] == pytest.approx(per_step, rel=1e-3)


def test_delta_messages_are_refused_where_nothing_is_incremental(sc16):
    with pytest.raises(D2M2NError, match="--messages delta is for d2m2n"):
        evaluate(sc16, "magat", messages="delta")
    with pytest.raises(D2M2NError, match="unknown --messages"):
        evaluate(sc16, "oracle", messages="diff")
