import json

import numpy as np
import pytest
import torch

from d2m2n.checkpoints import SHIPPED, load_checkpoint, save_checkpoint
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.maps.generate import generate_scenarios
from d2m2n.maps.generators import make_grids
from d2m2n.models.vin import VIN, VINConfig, exact_reward_
from d2m2n.train import vin as train_mod
from d2m2n.train.common import NonFiniteLoss
from d2m2n.train.vin import TrainVINConfig, train_vin
from d2m2n.world.expert import expert_labels


def test_vi_initialised_vin_is_exact_value_iteration():
    g = make_grids("complex", 16, 16, np.random.default_rng(0))
    goals = np.array([np.argwhere(x == 0)[9] for x in g])
    lab = expert_labels(g, goals)
    model = VIN(VINConfig(k=int(lab.dist.max()) + 1))
    exact_reward_(model)
    with torch.no_grad():
        out = model.forward_maps(torch.tensor(g, dtype=torch.float32), torch.tensor(goals))
    mask = lab.dist > 0
    best = out.logits.argmax(1).numpy()
    assert (((lab.optimal >> best.astype(np.uint8)) & 1)[mask] == 1).all()
    np.testing.assert_allclose(out.v[:, 0].numpy()[mask], 1 - lab.dist[mask])  # V = -(d - 1)


def test_dense_and_per_position_outputs_agree():
    model = VIN(VINConfig(l_h=8, k=5, vi_init=False))
    maps = torch.rand(3, 9, 9).round()
    goals = torch.tensor([[1, 1], [4, 5], [8, 0]])
    pos = torch.tensor([[2, 3], [0, 0], [7, 7]])
    dense = model.forward_maps(maps, goals).logits
    assert dense.shape == (3, 8, 9, 9)
    torch.testing.assert_close(
        model(maps, goals, pos), dense[torch.arange(3), :, pos[:, 0], pos[:, 1]]
    )


def test_checkpoint_round_trip_and_bad_files(tmp_path):
    model = VIN(VINConfig(l_h=4, k=3))
    card = {"model": "vin", "config": model.cfg.to_dict(), "size": 12}
    save_checkpoint(tmp_path / "m.safetensors", model, card)
    back, c = load_checkpoint(tmp_path / "m.safetensors")
    for k, v in model.state_dict().items():
        torch.testing.assert_close(back.state_dict()[k], v)
    assert c["size"] == 12 and "command" in c
    data = (tmp_path / "m.safetensors").read_bytes()
    (tmp_path / "t.safetensors").write_bytes(data[: len(data) // 2])
    (tmp_path / "t.json").write_text(json.dumps(card))
    with pytest.raises(D2M2NError, match="not a readable"):
        load_checkpoint(tmp_path / "t.safetensors")
    wrong = dict(card, config={**card["config"], "l_h": 7})
    (tmp_path / "m.json").write_text(json.dumps(wrong))
    with pytest.raises(D2M2NError, match="shape"):
        load_checkpoint(tmp_path / "m.safetensors")
    # a pickle with a payload, named like a checkpoint: refused, never unpickled
    import pickle

    class Boom:
        def __reduce__(self):
            return (open, (str(tmp_path / "PWNED"), "w"))

    (tmp_path / "p.safetensors").write_bytes(pickle.dumps(Boom()))
    (tmp_path / "p.json").write_text(json.dumps(card))
    with pytest.raises(D2M2NError):
        load_checkpoint(tmp_path / "p.safetensors")
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.slow
def test_quick_training_learns_and_writes_a_checkpoint(tmp_path):
    cfg = TrainVINConfig(dataset="complex", size=12, states=60_000, epochs=3, batch=16, seed=1)
    res = train_vin(cfg, out=tmp_path, progress=False)
    m = res.card["metrics"]
    assert m["test_asa"] > 0.9, m  # VI initialisation learns the reward map within seconds
    assert m["test_states"] > 5_000
    model, card = load_checkpoint(tmp_path / "vin.safetensors")
    assert card["config"]["k"] == res.card["config"]["k"] and card["data"]["seed"] == 1
    hist = json.loads((tmp_path / "history.json").read_text())
    assert hist[-1]["val_asa"] >= hist[0]["val_asa"]


@pytest.mark.slow
def test_paper_preset_runs(tmp_path):
    cfg = TrainVINConfig(
        dataset="simple", size=12, preset="paper", states=20_000, epochs=1, time_budget=3.0
    )
    res = train_vin(cfg, progress=False)
    assert res.card["training"]["lr"] == 0.002 and res.card["training"]["batch"] == 128
    assert res.card["config"]["vi_init"] is False


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path, monkeypatch):
    real = train_mod.set_valued_loss
    calls = {"n": 0}

    def flaky(*args):
        loss = real(*args)
        if torch.is_grad_enabled():  # training steps only, not validation
            calls["n"] += 1
            if calls["n"] > 12:
                return loss * float("nan")
        return loss

    monkeypatch.setattr(train_mod, "set_valued_loss", flaky)
    cfg = TrainVINConfig(dataset="complex", size=12, states=20_000, epochs=5, batch=32, seed=2)
    with pytest.raises(NonFiniteLoss, match="last good checkpoint"):
        train_vin(cfg, out=tmp_path, progress=False)
    model, _ = load_checkpoint(tmp_path / "vin.safetensors")
    assert all(torch.isfinite(p).all() for p in model.parameters())


@pytest.mark.parametrize("dataset", ["simple", "complex"])
@pytest.mark.parametrize("size", [12, 16, 20, 24])
def test_shipped_checkpoints_plan_on_fresh_maps(dataset, size):
    path = SHIPPED / f"vin-{dataset}-{size}.safetensors"
    assert path.is_file(), f"missing shipped checkpoint {path.name}"
    _, card = load_checkpoint(path)
    assert card["dataset"] == dataset and card["size"] == size and "train vin" in card["command"]
    sc = generate_scenarios(dataset, size, 60, seed=987_654 + size)  # never a training seed
    res = evaluate(sc, "vin", full_observability=True)
    assert res["spl"] >= 0.97 and res["asa"] >= 0.98, res


def test_vin_plans_maps_of_a_size_it_was_not_trained_on():
    """The fully convolutional VIN serves other sizes with per-map K: the default for 32x32 is
    the 24x24 checkpoint, which plans held-out COMPLEX 32x32 maps as the expert does."""
    from d2m2n.agents.vin import VINAgent
    from d2m2n.checkpoints import resolve

    assert resolve("default", "vin", "complex", 32).name == "vin-complex-24.safetensors"
    assert resolve("default", "vin", "simple", 64).name == "vin-simple-24.safetensors"
    assert resolve("default", "vin", "complex", 8).name == "vin-complex-12.safetensors"
    agent = VINAgent("default", "complex", 32)
    assert agent.k == "auto"
    sc = generate_scenarios("complex", 32, 12, seed=321)
    res = evaluate(sc, "vin", full_observability=True)
    assert res["checkpoint"].endswith("vin-complex-24.safetensors")
    assert res["spl"] == 1.0 and res["asa"] > 0.995
    fixed = VINAgent(str(SHIPPED / "vin-complex-12.safetensors"), "complex", 16, k=20)
    assert fixed.k == 20  # an explicit K is kept


def test_vin_agent_logits_in_chunks_equal_one_pass():
    from d2m2n.agents.vin import VINAgent

    agent = VINAgent("default", "complex", 16, batch=3)
    grids = make_grids("complex", 8, 16, np.random.default_rng(5)).astype(np.float32)
    goals = torch.from_numpy(np.argwhere(grids[:, 1:-1, 1:-1] == 0)[:8, 1:] + 1)
    maps = torch.from_numpy(grids)
    chunked = agent.logits(maps, goals)  # 3 + 3 + 2 maps
    whole = agent.model.forward_maps(maps, goals, agent.k).logits
    assert chunked.shape == whole.shape == (8, 8, 16, 16)
    assert torch.equal(chunked, whole)
    assert np.array_equal(agent.plan(grids, goals.numpy()), whole.argmax(1).numpy())


def test_k_auto_sizes_value_iteration_per_map(tmp_path):
    """An exact VIN whose K is too small for long maps plans them right with k="auto": each map
    runs K_FACTOR x its own farthest distance + K_MARGIN steps (at least the checkpoint's K)."""
    from d2m2n.agents.vin import VINAgent
    from d2m2n.models.vin import K_FACTOR, K_MARGIN

    g = make_grids("complex", 12, 16, np.random.default_rng(3), style="authors")
    goals = np.array([np.argwhere(x == 0)[0] for x in g])
    lab = expert_labels(g, goals)
    model = VIN(VINConfig(k=12))
    exact_reward_(model)
    path = tmp_path / "v.safetensors"
    save_checkpoint(path, model, {"model": "vin", "config": model.cfg.to_dict(), "size": 16})
    fixed, auto = VINAgent(str(path), size=16), VINAgent(str(path), size=16, k="auto")
    maps, gt = torch.tensor(g, dtype=torch.float32), torch.tensor(goals)
    need = auto.steps_needed(maps, gt)
    far = lab.dist.reshape(len(g), -1).max(1)
    assert (need == np.maximum(np.ceil(K_FACTOR * far) + K_MARGIN, 12)).all() and need.max() > 12
    mask = lab.dist > 0

    def asa(agent):
        best = agent.plan(g, goals)
        return ((lab.optimal >> best.astype(np.uint8)) & 1)[mask].mean()

    assert asa(auto) == 1.0 and asa(fixed) < 0.95  # K = 12 cannot reach the far cells
    with torch.no_grad():
        one = model.forward_maps(maps[:1], gt[:1], int(need[0])).logits
    assert torch.equal(auto.logits(maps, gt)[:1], one)
    with pytest.raises(D2M2NError, match="auto"):
        VINAgent(str(path), size=16, k="sometimes")
