"""The grid memory's nets on crops give the whole-map numbers (d2m2n.models.grid_crops)."""

import numpy as np
import pytest
import torch

from d2m2n.models.grid_crops import decode_changed, encode_sparse, reach
from d2m2n.models.memory import MemoryConfig, MemoryModule

TOL = dict(rtol=0, atol=1e-4)  # float rounding of convolutions on other sizes


def _memory(stride: int, shape: tuple[int, int], blocks: int = 1) -> MemoryModule:
    torch.manual_seed(stride + shape[1])
    cfg = MemoryConfig(
        size=shape[0],
        width=shape[1],
        h=4,
        kind="grid",
        channels=8,
        blocks=blocks,
        stride=stride,
        aggregator="max",
    )
    return MemoryModule(cfg).eval()


def _views(shape: tuple[int, int], n: int, rng: np.random.Generator) -> torch.Tensor:
    """Sparse maps: a 7x7 view each (corners and edges among them), one empty, one spread."""
    h, w = shape
    x = torch.zeros(n, h, w)
    corners = [(0, 0), (h - 7, w - 7), (0, w - 7), (h - 7, 0)]
    for b in range(n - 2):
        r, c = corners[b] if b < 4 else (rng.integers(0, h - 6), rng.integers(0, w - 6))
        x[b, r : r + 7, c : c + 7] = torch.from_numpy(rng.random((7, 7)) < 0.4).float()
    x[n - 1, 2, 3] = x[n - 1, h - 2, w // 2] = 1.0  # two cells far apart: a crop of most of it
    return x


CASES = [(4, (128, 96)), (4, (64, 200)), (8, (96, 128))]


@pytest.mark.parametrize("stride,shape", CASES)
def test_encoding_on_crops_is_the_whole_map_encoding(stride, shape):
    mm = _memory(stride, shape)
    x = _views(shape, 9, np.random.default_rng(stride))
    with torch.no_grad():
        m0 = mm.initial(1)[0]
        want, got = mm.encode(x), encode_sparse(mm, x, m0)
    torch.testing.assert_close(got, want, **TOL)
    assert torch.equal(got[-2], m0)  # an empty view is the empty map's encoding


@pytest.mark.parametrize("stride,shape", CASES)
def test_decoding_the_changed_tiles_is_the_whole_map_decoding(stride, shape):
    mm = _memory(stride, shape)
    rng = np.random.default_rng(stride + 1)
    with torch.no_grad():
        old = torch.maximum(mm.initial(9), mm.encode(_views(shape, 9, rng)))
        new = torch.maximum(old, mm.encode(_views(shape, 9, rng)))
        new[0] = old[0]  # nothing changed
        new[1] = old[1] + 1.0  # everything changed: decoded whole
        logits = mm.decode(old)
        got = decode_changed(mm, new, old, logits)
        want = mm.decode(new)
    torch.testing.assert_close(got, want, **TOL)
    assert torch.equal(got[0], logits[0])
    assert not torch.equal(logits, want)  # the case changed something, and was not modified


def test_a_team_step_on_crops_is_the_whole_map_step():
    shape, b, r = (128, 128), 2, 5
    mm = _memory(4, shape)
    rng = np.random.default_rng(5)
    obs = _views(shape, b * r, rng).view(b, r, *shape)
    with torch.no_grad():
        mem = torch.maximum(mm.initial(b * r), mm.encode(_views(shape, b * r, rng))).view(b, r, -1)
        adj = torch.from_numpy(rng.random((b, r, r)) < 0.4)
        want = mm.step(mem, obs, mem, adj)
        got = mm.step(mem, obs, mem, adj, mm.initial(1)[0])
    torch.testing.assert_close(got, want, **TOL)


def test_reach_bounds_what_an_output_reads():
    """A change of the input beyond the reach of an embedding cell leaves that cell as it was;
    one at the reach changes it (the bound is the nets' own, not a loose guess)."""
    mm = _memory(4, (64, 64), blocks=1)
    r = reach(mm.enc.net, 1)
    assert r == 12  # four map cells a position after the 4x4 patches, three 3x3 convolutions
    x = torch.zeros(2, 64, 64)
    x[1, 32, 32 + 4 + r] = 1.0  # just past the reach of the cell covering columns 32..35
    with torch.no_grad():
        e = mm.enc(x)
        assert torch.equal(e[0, :, 8, 8], e[1, :, 8, 8])
        x[1, 32, 32 + 3 + r] = 1.0  # at the reach
        assert not torch.equal(mm.enc(x)[1, :, 8, 8], e[0, :, 8, 8])
    assert reach(mm.dec.net, 4) == 12


@pytest.mark.slow
def test_d2m2n_on_crops_moves_as_on_whole_maps(monkeypatch, tmp_path):
    """At 128x128 the agent runs its grid memory on crops; with them turned off (the whole-map
    nets) the same episode gives the same paths."""
    import d2m2n.agents.d2m2n as agent
    from d2m2n.evaluation import evaluate
    from d2m2n.maps.generate import generate_scenarios
    from d2m2n.world.paths import load_paths

    sc = generate_scenarios("complex", 128, 1, robots=3, seed=11)
    on = evaluate(sc, "d2m2n", seed=3, paths=tmp_path / "on.npz")
    monkeypatch.setattr(agent, "CROPS_FROM", 10**9)
    off = evaluate(sc, "d2m2n", seed=3, paths=tmp_path / "off.npz")
    assert on["decisions"] > 100 and on["spl"] == off["spl"]
    np.testing.assert_array_equal(
        load_paths(tmp_path / "on.npz")[0], load_paths(tmp_path / "off.npz")[0]
    )
