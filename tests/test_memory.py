import numpy as np
import pytest
import torch

from d2m2n.checkpoints import load_checkpoint
from d2m2n.configs.evaluate import DRIFT
from d2m2n.errors import D2M2NError
from d2m2n.maps.generators import make_grids
from d2m2n.maps.views import ViewPool, observations, walks
from d2m2n.memory_eval import drift_steps, evaluate_memory
from d2m2n.models.memory import MemoryConfig, MemoryModule
from d2m2n.train.memory import TrainMemoryConfig, train_memory
from d2m2n.train.teams import TeamPool
from d2m2n.world.grid import window_masks


@pytest.mark.parametrize("kind, blocks", [("mlp", 0), ("conv", 0), ("conv", 2)])
@pytest.mark.parametrize("size", [12, 16, 20, 24])
def test_shapes(kind, blocks, size):
    cfg = MemoryConfig(size=size, h=16, kind=kind, hidden=64, channels=8, blocks=blocks)
    m = MemoryModule(cfg)
    x = torch.rand(5, size, size)
    e = m.encode(x)
    assert e.shape == (5, 16) and m.decode(e).shape == (5, size, size)
    assert m.initial(3).shape == (3, 16)


def test_conv_blocks_add_residual_blocks_and_zero_keeps_the_plain_autoencoder():
    plain = MemoryModule(MemoryConfig(kind="conv", channels=8, hidden=64))
    # the plain conv kind's weights, name for name, as checkpoints before `blocks` hold them
    assert sorted(k for k in plain.state_dict() if k.startswith(("enc", "dec"))) == sorted(
        [f"enc.net.{i}.{w}" for i in (0, 2, 4) for w in ("weight", "bias")]
        + [f"dec.net.{i}.{w}" for i in (1, 3, 5) for w in ("weight", "bias")]
        + [f"{p}.fc.{w}" for p in ("enc", "dec") for w in ("weight", "bias")]
    )
    res = MemoryModule(MemoryConfig(kind="conv", channels=8, hidden=64, blocks=2))
    kinds = [type(b).__name__ for b in [*res.enc.net, *res.dec.net]]
    assert kinds.count("ResBlock") == 2 * 2 + 3 * 2  # two levels in, three out


def test_step_folds_observation_then_neighbours_in_ascending_id():
    torch.manual_seed(0)
    m = MemoryModule(MemoryConfig(size=8, h=6, hidden=16, agg_hidden=16))
    mem = torch.randn(1, 3, 6)
    obs = torch.rand(1, 3, 8, 8).round()
    nb = torch.tensor([[[False, True, True], [False, False, False], [True, False, False]]])
    with torch.no_grad():
        out = m.step(mem, obs, mem, nb)
        enc = m.encode(obs[0])
        r0 = m.agg_msg(m.agg_msg(m.agg_obs(mem[0, 0:1], enc[0:1]), mem[0, 1:2]), mem[0, 2:3])
        r1 = m.agg_obs(mem[0, 1:2], enc[1:2])  # hears nobody
        torch.testing.assert_close(out[0, 0:1], r0)
        torch.testing.assert_close(out[0, 1:2], r1)


def test_max_aggregator_memory_is_the_max_of_every_encoding_it_folded_in():
    """A team's memories under ``max`` equal the element-wise max of the encodings of every
    observation a robot has seen or heard of, whatever the order and repetition."""
    torch.manual_seed(0)
    m = MemoryModule(MemoryConfig(size=8, h=6, hidden=16, aggregator="max"))
    assert not any(True for _ in m.agg_obs.parameters())
    obs = torch.rand(5, 1, 3, 8, 8).round()  # 5 steps, 1 episode, 3 robots
    nb = torch.tensor([[[False, True, False], [False, False, False], [False, True, False]]])
    mem = m.initial(3).view(1, 3, 6)
    with torch.no_grad():
        for t in range(5):
            mem = m.step(mem, obs[t], mem, nb)
        enc = m.encode(obs.reshape(-1, 8, 8)).view(5, 3, 6)
        m0 = m.initial(1)[0]
        own = torch.maximum(enc.amax(0), m0)  # (3, 6): every robot's own observations
        # robot 1 hears nobody; robots 0 and 2 hear robot 1's memory of the step before
        heard = torch.maximum(enc[:4, 1].amax(0), m0)
        torch.testing.assert_close(mem[0, 1], own[1])
        torch.testing.assert_close(mem[0, 0], torch.maximum(own[0], heard))
        torch.testing.assert_close(mem[0, 2], torch.maximum(own[2], heard))
        # folding the same observation in again changes nothing (idempotent)
        again = m.step(mem, obs[4], mem, torch.zeros_like(nb))
        torch.testing.assert_close(again, mem)


def test_grid_memory_lays_its_embedding_on_the_map_and_one_file_serves_every_size(tmp_path):
    """``h`` values a ``stride`` block, from fully convolutional nets: the same weights encode
    and decode a 64x64 map (16 times the values), and a block far from an observation does not
    change when it is folded in."""
    torch.manual_seed(0)
    cfg = MemoryConfig(size=32, h=4, kind="grid", channels=8, stride=8, aggregator="max")
    m = MemoryModule(cfg)
    assert m.embedding_size == 4 * 4 * 4 and m.encode(torch.zeros(2, 32, 32)).shape == (2, 64)
    big = m.resized(64)
    assert big.embedding_size == 4 * 8 * 8 and big.decode(big.initial(3)).shape == (3, 64, 64)
    assert all(torch.equal(a, b) for a, b in zip(m.parameters(), big.parameters(), strict=True))
    x = torch.zeros(1, 64, 64)
    x[0, 2:6, 2:6] = 1  # an obstacle seen in the top-left corner
    with torch.no_grad():
        e0 = big.encode(torch.zeros(1, 64, 64)).view(4, 8, 8)
        e1 = torch.maximum(e0, big.encode(x).view(4, 8, 8))
    changed = (e1 != e0).any(0)
    assert changed[0, 0] and not changed[3:, :].any() and not changed[:, 3:].any()
    with pytest.raises(ValueError, match="stride"):
        MemoryModule(MemoryConfig(size=20, h=4, kind="grid", stride=8))
    with pytest.raises(ValueError, match="decodes 16x16 maps only"):
        MemoryModule(MemoryConfig(h=4, hidden=8)).resized(32)


def test_grid_memory_takes_the_max_aggregator():
    with pytest.raises(ValueError, match="max aggregator"):
        MemoryModule(MemoryConfig(size=16, h=4, kind="grid"))
    with pytest.raises(D2M2NError, match="max aggregator"):
        TrainMemoryConfig(kind="grid").check()


@pytest.mark.slow
def test_grid_memory_trains_on_team_views(tmp_path):
    """The default grid memory (4x4 blocks) learns from pairs and the team pool: held-out pairs
    beat the all-free guess, and the card records the stride it runs with."""
    cfg = TrainMemoryConfig(
        size=16,
        h=4,
        kind="grid",
        aggregator="max",
        channels=16,
        blocks=1,
        maps=200,
        steps=200,
        batch=32,
        lr=1e-2,
        teams=2,
        robots=2,
        team_length=12,
        max_walk=12,
        eval_every=100,
    )
    res = train_memory(cfg, out=tmp_path, progress=False)
    model, card = load_checkpoint(tmp_path / "mm.safetensors")
    assert card["config"]["stride"] == 4 and model.embedding_size == 4 * 4 * 4
    first, last = res.history[0], res.history[-1]
    assert last["val_accuracy"] > first["val_accuracy"] + 0.1 and last["val_iou"] > 0.3, last
    # the shipped memory reads about 0.765 here against the all-free 0.658 (IoU about 0.41)
    ev = evaluate_memory(model, make_grids("complex", 20, 16, np.random.default_rng(77)), pairs=64)
    assert ev["accuracy"] > ev["all_free_accuracy"] + 0.05, ev


@pytest.mark.slow
def test_fine_tuning_starts_from_a_memory_and_quantises_messages_straight_through(tmp_path):
    """--init loads the given memory's weights (lr 0 keeps them), --message-bits makes every
    received message the quantised one while its gradient passes unchanged; a memory of other
    nets is refused."""
    from d2m2n.models.memory import MessageCodec
    from d2m2n.train.memory import _Loss

    tiny = dict(size=16, h=4, kind="grid", aggregator="max", channels=8, maps=60, batch=8)
    tiny |= dict(teams=2, robots=2, team_length=6, max_walk=6, eval_every=1)
    train_memory(TrainMemoryConfig(steps=2, **tiny), out=tmp_path / "a", progress=False)
    first = tmp_path / "a" / "mm.safetensors"
    cfg = TrainMemoryConfig(steps=2, lr=0.0, init=str(first), message_bits=2, **tiny)
    train_memory(cfg, out=tmp_path / "b", progress=False)
    a, _ = load_checkpoint(first)
    b, card = load_checkpoint(tmp_path / "b" / "mm.safetensors")
    theirs = b.state_dict()
    assert all(torch.equal(x, theirs[k]) for k, x in a.state_dict().items())
    assert card["training"]["message_bits"] == 2 and card["training"]["init"] == str(first)
    loss = _Loss(b, 1.0)
    loss.codec = MessageCodec(2, torch.full((64,), -1.0), torch.full((64,), 1.0))
    m = torch.linspace(-1, 1, 64, requires_grad=True)
    out = loss.sent(m)
    assert torch.equal(out.detach(), loss.codec(m.detach())) and out.unique().numel() == 4
    out.sum().backward()
    assert torch.equal(m.grad, torch.ones(64))
    with pytest.raises(D2M2NError, match="differs in h"):
        train_memory(
            TrainMemoryConfig(steps=1, init=str(first), **(tiny | {"h": 8})), progress=False
        )


@pytest.mark.slow
def test_a_run_its_budget_stops_ends_annealed_with_anneal_to_budget(tmp_path):
    """cosine_lr follows the steps or the budget, whichever ends first; a memory run stopped by
    its budget saves an optimizer at lr 0 with anneal_to_budget, at the steps' lr without."""
    from d2m2n.train.common import cosine_lr
    from d2m2n.train.distributed import load_state

    assert cosine_lr(2.0, 0, 100) == 2.0 and cosine_lr(2.0, 50, 100) == pytest.approx(1.0)
    assert cosine_lr(2.0, 10, 100, seconds=5.0, budget=10.0) == pytest.approx(1.0)
    assert cosine_lr(2.0, 10, 100, seconds=12.0, budget=10.0) == 0.0
    assert cosine_lr(2.0, 100, 100, seconds=1.0, budget=10.0) == 0.0
    tiny = dict(size=12, h=8, hidden=32, agg_hidden=16, maps=60, batch=8, teams=0, max_walk=6)
    tiny |= dict(steps=100_000, time_budget=0.5, eval_every=100_000)
    lrs = {}
    for anneal in (True, False):
        out = tmp_path / str(anneal)
        train_memory(TrainMemoryConfig(anneal_to_budget=anneal, **tiny), out=out, progress=False)
        lrs[anneal] = load_state(out / "state.pt")["optimizer"]["param_groups"][0]["lr"]
    assert lrs[True] == 0.0 and lrs[False] > 0.99e-3


def test_unknown_aggregator_is_refused():
    with pytest.raises(ValueError, match="aggregator"):
        MemoryModule(MemoryConfig(size=8, h=6, aggregator="sum"))


def test_views_are_ors_of_windows():
    g = make_grids("complex", 6, 12, np.random.default_rng(0))
    path = walks(g, 20, np.random.default_rng(1))
    assert (g[np.arange(6)[:, None], path[..., 0], path[..., 1]] == 0).all()  # walks stay free
    step = np.abs(np.diff(path, axis=1)).max(-1)
    assert (step <= 1).all()
    obs, seen = observations(g, path, 5)
    win = window_masks(path, (12, 12), 5)
    assert (obs <= win).all() and (obs <= (g[:, None] == 1)).all()
    np.testing.assert_array_equal(seen[:, -1], obs.any(1))


@pytest.mark.slow
def test_quick_training_and_evaluation(tmp_path):
    cfg = TrainMemoryConfig(
        size=12,
        h=16,
        maps=300,
        steps=251,
        batch=32,
        unroll=6,
        max_walk=20,
        lr=3e-3,
        teams=8,
        robots=3,
        team_length=16,
    )
    res = train_memory(cfg, out=tmp_path, progress=False)
    first, last = res.history[0], res.history[-1]
    assert last["val_accuracy"] > first["val_accuracy"] + 0.05 and last["val_iou"] > 0.4, last
    model, card = load_checkpoint(tmp_path / "mm.safetensors")
    assert card["model"] == "mm" and card["config"]["size"] == 12
    grids = make_grids("complex", 40, 12, np.random.default_rng(99))
    ev = evaluate_memory(model, grids, pairs=64, walks_n=16)
    assert [d["aggregations"] for d in ev["drift"]] == list(drift_steps(DRIFT))
    assert drift_steps(DRIFT) == (1, 2, 5, 10, 20, 50, 100)
    assert 0 <= ev["accuracy"] <= 1 and 0 <= ev["iou"] <= 1
    for d in ev["drift"]:  # the wrong cells, split three ways, add up to 1 - accuracy
        wrong = d["missed_obstacles"] + d["phantoms_looked"] + d["phantoms_unlooked"]
        assert wrong == pytest.approx((1 - d["accuracy"]) * 144, rel=1e-6, abs=1e-9)
        assert d["missed_obstacles"] <= d["obstacles_seen"]


def test_view_pool_sequences():
    g = make_grids("complex", 5, 12, np.random.default_rng(3))
    pool = ViewPool(g, 30, np.random.default_rng(4), 7)
    obs, seen = pool.sequences(7, 10, np.random.default_rng(5))
    assert obs.shape == (7, 10, 12, 12) and (seen[:, 1:] >= seen[:, :-1]).all()
    o2, s2, looked = pool.sequences(7, 10, np.random.default_rng(5), looked=True)
    np.testing.assert_array_equal(o2, obs)
    assert (looked[:, 1:] >= looked[:, :-1]).all() and (seen <= looked).all()
    assert (looked.sum((2, 3)) >= 25).all()  # a 7x7 window keeps >= 5x5 cells on the map


def test_view_pool_pairs_are_prefix_ors_of_the_walks():
    g = make_grids("complex", 9, 12, np.random.default_rng(3))
    pool = ViewPool(g, 25, np.random.default_rng(4), 5)
    idx, walk, t = np.array([0, 3, 8, 8]), np.array([0, 1, 1, 0]), np.array([0, 7, 25, 13])
    got = pool.views(idx, walk, t)
    for i, (a, k, s) in enumerate(zip(idx, walk, t, strict=True)):
        _, seen = observations(g[a : a + 1], pool.paths[a : a + 1, k], 5)
        np.testing.assert_array_equal(got[i], seen[0, s])
    m1, m2, m = pool.pairs(16, 25, np.random.default_rng(0))
    np.testing.assert_array_equal(m, np.maximum(m1, m2))


def test_team_pool_beliefs_are_the_exact_shared_ors():
    rng = np.random.default_rng(5)
    g = make_grids("complex", 4, 12, rng)
    pool = TeamPool(g, teams=3, robots=3, length=30, rng=rng, noise=False)
    pool.life[:] = 1000  # no restarts during the test
    pool.fov[:] = [3, 5, 7]
    pool.comm[:] = [0, 4, 30]
    pool.count[:] = [3, 2, 3]
    model = MemoryModule(MemoryConfig(size=12, h=4, hidden=8, agg_hidden=8))
    want = np.zeros((3, 3, 12, 12), bool)
    for t in range(12):
        pool.step(model, torch.device("cpu"))
        prev = want.copy()
        for b in range(3):
            pos = pool.paths[pool.slot[b], :, t]
            for i in range(pool.count[b]):
                z = pool.fov[b] // 2
                win = np.zeros((12, 12), bool)
                r, c = pos[i]
                win[max(r - z, 0) : r + z + 1, max(c - z, 0) : c + z + 1] = True
                want[b, i] |= win & (g[pool.slot[b]] == 1)
                for j in range(pool.count[b]):
                    if j != i and np.abs(pos[i] - pos[j]).sum() <= pool.comm[b]:
                        want[b, i] |= prev[b, j]
        np.testing.assert_array_equal(pool.belief, want)
    assert pool.memory.shape == (3, 3, 4) and not pool.memory.requires_grad


def test_max_aggregator_unrolled_loss_is_the_sequential_one_on_the_drawn_prefixes():
    """The batched cumulative-max path equals folding the observations in one by one."""
    import torch.nn.functional as F

    from d2m2n.train.memory import UNROLL_DECODES, unrolled_loss

    torch.manual_seed(0)
    m = MemoryModule(MemoryConfig(size=8, h=6, hidden=16, aggregator="max"))
    obs = torch.rand(3, 20, 8, 8).round()
    seen = torch.from_numpy(np.logical_or.accumulate(obs.numpy() > 0, axis=1)).float()
    torch.manual_seed(7)
    fast = unrolled_loss(m, obs, seen)
    torch.manual_seed(7)
    k = torch.randint(0, 20, (3, UNROLL_DECODES))
    mem, decoded = m.initial(3), []
    for t in range(20):
        mem = m.agg_obs(mem, m.encode(obs[:, t]))
        decoded.append(m.decode(mem))
    logits = torch.stack(decoded, 1)[torch.arange(3)[:, None], k].flatten(0, 1)
    slow = F.binary_cross_entropy_with_logits(
        logits, seen[torch.arange(3)[:, None], k].flatten(0, 1)
    )
    torch.testing.assert_close(fast, slow)
    fast.backward()  # the gradient reaches the encoder
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.enc.parameters())


@pytest.mark.slow
def test_shipped_memories_load_by_name_and_the_max_one_does_not_drift():
    from d2m2n.checkpoints import load_memory
    from d2m2n.errors import D2M2NError

    mlp, card, _ = load_memory("paper", 16)
    mx, mcard, path = load_memory("max", 16)
    assert card["config"].get("aggregator", "mlp") == "mlp"  # cards from before the option
    assert mcard["config"]["aggregator"] == "max" and path.name == "mm-max-complex-16.safetensors"
    grids = make_grids("complex", 60, 16, np.random.default_rng(424_242))  # fresh maps
    ev = evaluate_memory(mx, grids, seed=1, pairs=256, walks_n=48)
    acc = {d["aggregations"]: d["accuracy"] for d in ev["drift"]}
    assert acc[100] >= 0.87 and acc[100] >= acc[20] - 0.06, acc  # measured 0.90 / 0.93 (500 walks)
    with pytest.raises(D2M2NError, match="no shipped mm-max checkpoint for complex 12x12"):
        load_memory("max", 12)
    big, bcard, path = load_memory("max128", 16)
    assert bcard["config"]["aggregator"] == "max" and bcard["config"]["h"] == 128
    assert bcard["command"].startswith("d2m2n train memory --size 16 --H 128 --aggregator max")
    ev = evaluate_memory(big, grids, seed=1, pairs=256, walks_n=48)
    acc = {d["aggregations"]: d["accuracy"] for d in ev["drift"]}
    iou = {d["aggregations"]: d["iou"] for d in ev["drift"]}
    # measured 0.990 / IoU 0.98 after 100, pairs 0.992 (500 maps, 500 walks)
    assert acc[100] >= 0.975 and iou[100] >= 0.93 and ev["accuracy"] >= 0.98, (acc, iou)


@pytest.mark.slow
def test_the_shipped_grid_memory_is_the_default_at_32_and_64_and_does_not_drift():
    from d2m2n.checkpoints import GRID_MEMORY, load_memory

    m32, card, path = load_memory("default", 32)
    m64, _, path64 = load_memory("grid", 64)
    assert path.stem == path64.stem == GRID_MEMORY and card["config"]["kind"] == "grid"
    assert card["command"].startswith("d2m2n train memory --size 32 --kind grid")
    assert m64.cfg.size == 64 and m64.embedding_size == 4 * m32.embedding_size
    with pytest.raises(D2M2NError, match="memory for 32x32 maps, scenarios are 18x18"):
        load_memory("grid", 18)  # its stride, 4, does not divide 18
    grids = make_grids("complex", 40, 32, np.random.default_rng(434_343))  # fresh maps
    ev = evaluate_memory(m32, grids, seed=2, pairs=128, walks_n=32, drift=300)
    acc = {d["aggregations"]: d["accuracy"] for d in ev["drift"]}
    iou = {d["aggregations"]: d["iou"] for d in ev["drift"]}
    # on this sample the shipped memory reads pairs 0.999, 0.989 / IoU 0.963 after 300 and IoU
    # 0.964 after 100 (the target: 0.97 / 0.90 after 300); the max cannot drift
    assert ev["accuracy"] >= 0.99 and acc[300] >= 0.975 and iou[300] >= 0.93, (acc, iou)
    assert iou[300] >= iou[100] - 0.02, iou


@pytest.mark.slow
def test_evaluate_memory_cli_named_checkpoint_and_wrong_size(tmp_path, capsys):
    from d2m2n.cli.app import main

    f = tmp_path / "m.npz"
    assert main(["generate", "complex", "--size", "16", "--episodes", "12", "--out", str(f)]) == 0
    capsys.readouterr()
    assert main(["evaluate-memory", "--maps", str(f), "--memory", "max"]) == 0
    out = capsys.readouterr().out
    assert "drift acc/IoU" in out and "of them lost" in out
    g = tmp_path / "g.npz"
    assert main(["generate", "complex", "--size", "12", "--episodes", "4", "--out", str(g)]) == 0
    capsys.readouterr()
    assert main(["evaluate-memory", "--maps", str(g), "--memory", "max"]) == 2
    assert "d2m2n: error" in capsys.readouterr().err


def test_memory_training_maps_mix_the_authors_style_in_its_share():
    from d2m2n.maps.generators import complex_grids
    from d2m2n.train.memory import training_maps

    plain, plain_val = training_maps(TrainMemoryConfig(maps=40), np.random.default_rng(0))
    assert plain.shape == (40, 16, 16) and plain_val.shape == (500, 16, 16)
    mixed, mixed_val = training_maps(
        TrainMemoryConfig(maps=40, mix_authors=0.25), np.random.default_rng(0)
    )
    assert mixed.shape == (40, 16, 16) and mixed_val.shape == (500, 16, 16)
    assert (mixed[:30] == plain[:30]).all()  # this project's share: the same first maps
    # the rest: the authors' floorplans, drawn after this project's from the same generator
    rng = np.random.default_rng(0)
    complex_grids(30, 16, rng)
    assert (mixed[30:] == complex_grids(10, 16, rng, style="authors")).all()
    assert (mixed_val[:375] == plain_val[:375]).all()
    with pytest.raises(D2M2NError, match="mix-authors"):
        TrainMemoryConfig(mix_authors=1.5).check()


def test_windows_and_subsets_are_the_maps_obstacles_inside_random_masks():
    from d2m2n.maps.views import MaskPairs, random_subsets, random_windows

    rng = np.random.default_rng(3)
    w = random_windows(400, (12, 16), rng)
    for m in w[:50]:  # one axis-aligned rectangle each, never empty
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        assert m.any() and m[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1].all()
        assert m.sum() == len(rows) * len(cols)
    assert w[:, 0].any() and w[:, -1].any() and w[:, :, -1].any()  # every edge is reachable
    s = random_subsets(400, (12, 16), rng)
    assert 0.3 < s.mean() < 0.7 and len({int(x) for x in s.sum((1, 2))}) > 50
    grids = make_grids("complex", 30, 16, np.random.default_rng(5))
    for protocol in ("windows", "subsets"):
        m1, m2, m = MaskPairs(grids, protocol).pairs(64, 0, np.random.default_rng(6))
        assert m1.dtype == np.float32 and m.shape == (64, 16, 16)
        assert (m == np.maximum(m1, m2)).all()
        assert m.sum() > 0 and not (m1.astype(bool) & ~(grids == 1).any(0)).any()
    with pytest.raises(ValueError, match="windows or subsets"):
        MaskPairs(grids, "walks")


@pytest.mark.slow
def test_memory_trains_and_evaluates_on_the_papers_views(tmp_path, capsys):
    """Training on pairs of windows learns (against the all-free guess); evaluation with windows
    and subsets reports pairs and one view's reconstruction, no drift; walks as before."""
    cfg = TrainMemoryConfig(size=12, h=16, maps=300, steps=400, batch=32, lr=3e-3, teams=0)
    res = train_memory(
        TrainMemoryConfig(**{**cfg.__dict__, "protocol": "windows"}), tmp_path, False
    )
    model, card = load_checkpoint(tmp_path / "mm.safetensors")
    assert card["training"]["protocol"] == "windows"
    grids = make_grids("complex", 40, 12, np.random.default_rng(98))
    for protocol in ("windows", "subsets"):
        ev = evaluate_memory(model, grids, pairs=256, protocol=protocol)
        assert ev["protocol"] == protocol and "drift" not in ev
        assert ev["accuracy"] > ev["all_free_accuracy"] + 0.03, ev
        assert 0 < ev["single_iou"] <= 1 and 0 < ev["single_accuracy"] <= 1
    assert res.history[-1]["val_iou"] > 0.3
    walked = evaluate_memory(model, grids, pairs=32, walks_n=8)
    assert walked["protocol"] == "walks" and len(walked["drift"]) == len(drift_steps(DRIFT))
    with pytest.raises(D2M2NError, match="--unroll needs walks"):
        TrainMemoryConfig(protocol="windows", unroll=10).check()
    with pytest.raises(D2M2NError, match="unknown --protocol"):
        evaluate_memory(model, grids, protocol="rings")
    from d2m2n.cli.app import main

    f = tmp_path / "m.npz"
    assert main(["generate", "complex", "--size", "12", "--episodes", "8", "--out", str(f)]) == 0
    capsys.readouterr()
    args = ["evaluate-memory", "--maps", str(f), "--memory", str(tmp_path / "mm.safetensors")]
    assert main([*args, "--protocol", "windows"]) == 0
    assert "memory, windows: pair accuracy" in capsys.readouterr().out
    assert main([*args, "--protocol", "rings"]) == 2
    # no memory trained on subsets ships: the default says so in one line
    assert main(["evaluate-memory", "--maps", str(f), "--protocol", "subsets"]) == 2
    assert "no shipped mm-subsets checkpoint" in capsys.readouterr().err
