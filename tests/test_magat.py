"""MAGAT: observations against a plain reference, the graph layer's masking, the agent, training."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from d2m2n.agents.magat import MAGATAgent, ego_observations, full_observations
from d2m2n.checkpoints import load_checkpoint, save_checkpoint
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.maps.generate import generate_scenarios
from d2m2n.models.magat import MAGAT, VARIANTS, MAGATConfig, parameter_count
from d2m2n.world.sim import World, WorldConfig


def ego_reference(obs, pos, goal, alive, fov):
    """One robot at a time, one cell at a time."""
    b, r, h, w = obs.shape
    z = fov // 2
    k = z + 1
    s = 2 * k + 1
    out = np.zeros((b, r, 3, s, s), np.uint8)
    for e in range(b):
        for i in range(r):
            if not alive[e, i]:
                continue
            pr, pc = pos[e, i]
            for a in range(s):
                for c in range(s):
                    rr, cc = pr - k + a, pc - k + c
                    inside = 0 <= rr < h and 0 <= cc < w
                    out[e, i, 0, a, c] = obs[e, i, rr, cc] if inside else 1
            for j in range(r):
                if alive[e, j] and max(abs(pos[e, j] - pos[e, i])) <= z:
                    out[e, i, 1, pos[e, j, 0] - pr + k, pos[e, j, 1] - pc + k] = 1
            dr, dc = goal[e, i] - pos[e, i]
            m = max(abs(dr), abs(dc))
            if m > z:  # where the ray towards the goal meets the ring
                dr, dc = round(dr * k / m), round(dc * k / m)
            out[e, i, 2, dr + k, dc + k] = 1
    return out


@pytest.mark.parametrize("fov", [3, 7, 15])
def test_ego_observations_match_reference(fov):
    sc = generate_scenarios("complex", 16, 6, robots=4, seed=3)
    w = World(sc, WorldConfig(fov=fov, noise=0.05), seed=1)
    for _ in range(3):
        st = w.observe()
        fast = ego_observations(st.obs, st.pos, st.goal, st.alive, fov)
        assert np.array_equal(fast, ego_reference(st.obs, st.pos, st.goal, st.alive, fov))
        w.step(np.random.default_rng(0).integers(0, 8, st.acting.shape))


def test_goal_projection_lies_on_the_ring_in_the_goal_direction():
    obs = np.zeros((1, 1, 16, 16), np.uint8)
    pos = np.array([[[8, 8]]])
    for goal, cell in (([[[0, 8]]], (0, 4)), ([[[15, 15]]], (8, 8)), ([[[8, 0]]], (4, 0))):
        out = ego_observations(obs, pos, np.array(goal), np.ones((1, 1), bool), 7)
        assert np.argwhere(out[0, 0, 2]).tolist() == [list(cell)]
    out = ego_observations(obs, pos, np.array([[[9, 10]]]), np.ones((1, 1), bool), 7)
    assert np.argwhere(out[0, 0, 2]).tolist() == [[5, 6]]  # inside the window: its own cell
    assert out[0, 0, 1, 4, 4] == 1  # the robot itself


def test_full_observations_pad_with_obstacles():
    g = np.zeros((1, 5, 5), np.uint8)
    out = full_observations(g, np.array([[0, 0]]), np.array([[4, 4]]))
    assert out.shape == (1, 3, 7, 7)
    assert out[0, 0, 0].all() and out[0, 0, :, 0].all() and out[0, 0, 1:6, 1:6].sum() == 0
    assert out[0, 1, 1, 1] == 1 and out[0, 2, 5, 5] == 1


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_variants_forward_and_flatten_from_dummy_pass(variant):
    for window in (7, 9, 26):
        m = MAGAT(MAGATConfig.of_variant(variant, window=window)).eval()
        obs = torch.rand(2, 3, 3, window, window)
        adj = torch.tensor([[[0, 1, 0], [1, 0, 0], [0, 0, 0]]] * 2, dtype=torch.bool)
        valid = torch.tensor([[True, True, True], [True, True, False]])
        out = m(obs, adj, valid)
        assert out.shape == (2, 3, 8) and torch.isfinite(out).all()
        assert parameter_count(m) > 100_000


def test_graph_attention_masks_non_neighbours_and_isolated_robots():
    m = MAGAT(MAGATConfig(window=9)).eval()
    x = torch.randn(1, 3, 128)
    adj = torch.tensor([[[0, 1, 1], [1, 0, 0], [0, 0, 0]]], dtype=torch.bool)
    alpha = m.gat.attention(x, adj)  # (1, P, 3, 3)
    assert torch.allclose(alpha[0, 0, 0].sum(), torch.tensor(1.0))
    assert alpha[0, 0, 1].tolist() == [1.0, 0.0, 0.0]  # only neighbour 0
    assert alpha[0, 0, 2].abs().sum() == 0  # no neighbours: zeros
    # An isolated robot's output depends on its own features only.
    y1 = m.gat(x, adj)
    x2 = x.clone()
    x2[0, 0] += 1.0
    y2 = m.gat(x2, adj)
    assert torch.equal(y1[0, 2], y2[0, 2]) and not torch.equal(y1[0, 1], y2[0, 1])


def test_robots_outside_range_do_not_change_a_robot_s_action():
    m = MAGAT(MAGATConfig(window=9)).eval()
    obs = torch.rand(1, 3, 3, 9, 9)
    valid = torch.ones(1, 3, dtype=torch.bool)
    adj = torch.tensor([[[0, 1, 0], [1, 0, 0], [0, 0, 0]]], dtype=torch.bool)
    a = m(obs, adj, valid)
    obs2 = obs.clone()
    obs2[0, 2] = torch.rand(3, 9, 9)
    b = m(obs2, adj, valid)
    assert torch.allclose(a[0, :2], b[0, :2], atol=1e-6)


def _tiny(tmp_path, **kw):
    from d2m2n.train.magat import TrainMAGATConfig, train_magat

    cfg = TrainMAGATConfig(
        maps=60,
        episodes_per_round=24,
        steps=12,
        dagger_every=6,
        eval_every=6,
        val_episodes=8,
        batch=8,
        **kw,
    )
    return cfg, train_magat(cfg, out=tmp_path, progress=False)


@pytest.mark.slow
def test_train_multi_writes_checkpoint_agent_evaluates(tmp_path):
    cfg, res = _tiny(tmp_path, fov=5)
    card = json.loads((tmp_path / "magat.json").read_text())
    assert card["model"] == "magat" and card["variant"] == "F-128"
    assert card["metrics"]["rounds"] == 2 and card["metrics"]["snapshots_seen"] > 0
    assert len(json.loads((tmp_path / "history.json").read_text())) == 2
    model, _ = load_checkpoint(tmp_path / "magat.safetensors")
    sc = generate_scenarios("complex", 16, 5, robots=3, seed=11)
    r = evaluate(sc, "magat", fov=5, checkpoint=str(tmp_path / "magat.safetensors"))
    assert (
        r["episodes"] == 5 and r["message_bytes"] == 512 and r["parameters"] == card["parameters"]
    )
    with pytest.raises(D2M2NError, match="field of view 7 needs 9x9"):
        evaluate(sc, "magat", fov=7, checkpoint=str(tmp_path / "magat.safetensors"))
    with pytest.raises(D2M2NError, match="'ego' observations"):
        evaluate(
            sc, "magat", full_observability=True, checkpoint=str(tmp_path / "magat.safetensors")
        )


@pytest.mark.slow
def test_train_full_and_batch_independent_actions(tmp_path):
    _, res = _tiny(tmp_path, setting="full", dataset="simple", size=12)
    sc = generate_scenarios("simple", 12, 6, seed=5)
    ck = str(tmp_path / "magat.safetensors")
    r = evaluate(sc, "magat", full_observability=True, checkpoint=ck)
    assert r["episodes"] == 6 and r["full_observability"]
    agent = MAGATAgent(checkpoint=ck, size=12)
    pos, goals = sc.starts[:, 0], sc.goals[:, 0, 0]
    together = agent.act(sc.grids, pos, goals)
    apart = np.concatenate(
        [agent.act(sc.grids[i : i + 1], pos[i : i + 1], goals[i : i + 1]) for i in range(6)]
    )
    assert np.array_equal(together, apart)


def test_shipped_checkpoints_match_their_cards():
    from d2m2n.checkpoints import SHIPPED

    paths = sorted(SHIPPED.glob("magat-*.safetensors"))
    assert paths, "no shipped MAGAT checkpoint"
    for p in paths:
        model, card = load_checkpoint(p)
        assert card["parameters"] == parameter_count(model)
        assert card["metrics"]["val_success_rate"] is not None
        # what `reproduce` (full) retrains is what was shipped: same recipe, field for field
        from d2m2n.experiments.recipes import SHIPPED_RUNS, recipe_command
        from d2m2n.train.distributed import plain_config
        from d2m2n.train.magat import TrainMAGATConfig

        recipe = plain_config(TrainMAGATConfig(**SHIPPED_RUNS[p.stem]))
        assert {k: card["training"][k] for k in recipe} == recipe, p.stem
        assert card["command"] == recipe_command(p.stem, SHIPPED_RUNS[p.stem]), p.stem


@pytest.mark.slow
def test_recipes_train_side_by_side_and_reruns_skip_them(tmp_path):
    from d2m2n.experiments.recipes import recipe_command, train_recipes

    tiny = dict(maps=60, episodes_per_round=24, steps=4, dagger_every=2, eval_every=4)
    tiny |= dict(val_episodes=4, batch=8)
    recipes = {
        "ego": {"fov": 5, **tiny},
        "whole": {"setting": "full", "dataset": "simple", "size": 12, **tiny},
    }
    # the costlier run goes first (6 robots x 7x7 windows per snapshot vs one 14x14 map)
    assert train_recipes(tmp_path, recipes, workers=2, progress=False) == ["ego", "whole"]
    for name, recipe in recipes.items():
        card = json.loads((tmp_path / name / "magat.json").read_text())
        assert card["command"] == recipe_command(name, recipe, tmp_path)
        assert card["training"]["steps"] == 4 and card["metrics"]["steps"] == 4
        assert card["training"]["setting"] == recipe.get("setting", "multi")
    assert train_recipes(tmp_path, recipes, workers=2, progress=False) == []


def test_a_recipe_trains_on_the_device_asked_for(tmp_path, monkeypatch):
    import d2m2n.experiments.recipes as tm
    from d2m2n.train.common import TrainResult

    seen = {}

    def fake_train(cfg, out, progress, resume, command):
        seen.update(device=cfg.device, steps=cfg.steps, command=command)
        return TrainResult(None, {"metrics": {}}, [])

    monkeypatch.setattr(tm, "train_magat", fake_train)
    tm.train_recipe("r", {"fov": 5, "steps": 7}, tmp_path, progress=False, device="cuda")
    assert seen["device"] == "cuda" and seen["steps"] == 7
    assert seen["command"] == tm.recipe_command("r", {"fov": 5, "steps": 7}, tmp_path) + (
        " --device cuda"
    )


def test_sampling_is_seeded(tmp_path):
    m = MAGAT(MAGATConfig(window=9))
    save_checkpoint(tmp_path / "m.safetensors", m, {"model": "magat", "config": m.cfg.to_dict()})
    sc = generate_scenarios("complex", 16, 4, robots=2, seed=2)
    a = evaluate(sc, "magat", checkpoint=str(tmp_path / "m.safetensors"), sample=True, seed=3)
    b = evaluate(sc, "magat", checkpoint=str(tmp_path / "m.safetensors"), sample=True, seed=3)
    assert a["spl"] == b["spl"] and a["decisions"] == b["decisions"] and a["sample"] is True


@pytest.mark.slow
def test_training_is_deterministic_on_cpu(tmp_path):
    _, a = _tiny(tmp_path / "a", fov=5)
    _, b = _tiny(tmp_path / "b", fov=5)
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_snapshot_buffer_saves_and_loads_through_a_wrapped_ring(tmp_path):
    """A full ring (its head mid-way) reads back with the same rows, order and counters, so a
    resumed training samples what the uninterrupted one would."""
    from d2m2n.train.magat import SnapshotBuffer

    rng = np.random.default_rng(5)

    def batch(n: int, r: int):
        return (
            rng.integers(0, 2, (n, r, 3, 5, 5), dtype=np.uint8),
            rng.random((n, r, r)) < 0.5,
            rng.random((n, r)) < 0.8,
            rng.random((n, r)) < 0.6,
            rng.integers(0, 256, (n, r), dtype=np.uint8),
        )

    a = SnapshotBuffer(10, 3, 5)
    a.add(*batch(7, 3))
    a.add(*batch(6, 2))  # wraps: head 3, padded robot
    a.save(tmp_path / "s.npz")
    b = SnapshotBuffer(10, 3, 5)
    b.load(tmp_path / "s.npz")
    assert (b.size, b.head, b.added) == (a.size, a.head, a.added) == (10, 3, 13)
    for k in SnapshotBuffer.FIELDS:
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    s1, s2 = np.random.default_rng(1), np.random.default_rng(1)
    assert all(np.array_equal(x, y) for x, y in zip(a.sample(4, s1), b.sample(4, s2), strict=True))
    half = SnapshotBuffer(10, 3, 5)  # a ring not yet full saves only its filled rows
    half.add(*batch(4, 3))
    half.save(tmp_path / "h.npz")
    with np.load(tmp_path / "h.npz") as z:
        assert z["obs"].shape[0] == 4
