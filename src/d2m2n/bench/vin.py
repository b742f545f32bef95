"""``d2m2n bench vin``: the VIN's inference FLOP rate against this machine's dense-matmul peak,
measured in the same run (a roofline ratio).

FLOPs of one dense forward pass of a map (the network of docs/planner.md, counted as defined, over
the padded ``(H+2) × (W+2)`` map): ``2 ×`` the multiply-adds of ``h`` (2→l_h, 3×3), ``r`` (l_h→1,
1×1), ``q`` (1→l_q, 3×3) and of the ``K − 1`` feedback convolutions (1→l_q, 3×3) that run (the first
iteration is ``q``'s output itself). The implementation folds ``h`` and ``r`` into one 2→1
convolution (``VIN.reward``), which does less work than counted; at the K of real maps the feedback
convolutions are over 90% of the count. The reference is the best ``torch.mm`` rate of 2048×2048
float32 matrices on the same threads. Maps are held-out COMPLEX floorplans, K is the per-map K of
``VINAgent(k="auto")`` (the largest of the batch, so one pass serves all), in the agent's chunks
(``VINAgent.chunk``).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import torch

from d2m2n.agents.vin import VINAgent
from d2m2n.configs.bench import BenchVINConfig
from d2m2n.maps.generate import generate_scenarios

SIZES = (16, 32, 64)


def vin_flops(cfg, h: int, w: int, k: int) -> int:
    """FLOPs of one dense forward pass of one ``h × w`` map (see the module docstring)."""
    cells = (h + 2) * (w + 2)
    macs = cells * (2 * cfg.l_h * 9 + cfg.l_h + cfg.l_q * 9 + (k - 1) * cfg.l_q * 9)
    return 2 * macs


def matmul_peak(n: int = 2048, repeat: int = 5) -> float:
    """Best dense float32 matmul rate (FLOP/s) of ``repeat`` runs."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)  # warm up
    best = 0.0
    for _ in range(repeat):
        t = time.perf_counter()
        torch.mm(a, b)
        best = max(best, 2 * n**3 / (time.perf_counter() - t))
    return best


def _time(fn, repeat: int) -> float:
    fn()  # warm up
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_vin(cfg: BenchVINConfig = BenchVINConfig(), **fields) -> dict:
    """Run the benchmark (``cfg`` with ``fields`` replaced); returns the JSON-ready result
    (``ours``, ``reference`` and ``ratio`` at 64×64, and each size under ``sizes``)."""
    c = replace(cfg, **fields)
    c.check()
    quick, seed, repeat = c.quick, c.seed, c.repeat
    peak = matmul_peak()
    maps_per_size = {16: 256, 32: 64, 64: 16} if not quick else {16: 64, 32: 16, 64: 4}
    sizes = {}
    for size in SIZES:
        n = maps_per_size[size]
        sc = generate_scenarios("complex", size, n, seed=seed + 41 + size)
        agent = VINAgent("default", "complex", size, k="auto")
        maps = torch.from_numpy(sc.grids).float()
        goals = torch.from_numpy(sc.goals[:, 0, 0].copy())
        k = int(agent.steps_needed(maps, goals).max())
        step = agent.chunk(size, size)
        with torch.no_grad():

            def run(agent=agent, maps=maps, goals=goals, k=k, step=step):
                for lo in range(0, len(maps), step):
                    agent.model.forward_maps(maps[lo : lo + step], goals[lo : lo + step], k)

            seconds = _time(run, repeat)
        flops = n * vin_flops(agent.model.cfg, size, size, k)
        sizes[str(size)] = {
            "maps": n,
            "maps_per_pass": agent.chunk(size, size),
            "k": k,
            "checkpoint": agent.path.name,
            "flops": flops,
            "seconds": seconds,
            "flop_rate": flops / seconds,
            "ratio": flops / seconds / peak,
            "maps_per_second": n / seconds,
        }
    top = sizes[str(SIZES[-1])]
    return {
        "what": "VIN inference FLOP rate against the dense-matmul peak (float32, same threads)",
        "ours": top["flop_rate"],
        "reference": peak,
        "ratio": top["ratio"],
        "unit": "FLOP/s",
        "sizes": sizes,
        "threads": torch.get_num_threads(),
        "repeat": repeat,
        "seed": seed,
    }


def summary(res: dict) -> str:
    """The lines ``d2m2n bench vin`` prints."""
    per = ", ".join(
        f"{s}x{s}: {v['flop_rate'] / 1e9:.1f} GFLOP/s ({v['ratio']:.3f}, K={v['k']})"
        for s, v in res["sizes"].items()
    )
    return (
        f"bench vin: ours {res['ours'] / 1e9:.1f} GFLOP/s at 64x64, matmul peak "
        f"{res['reference'] / 1e9:.1f} GFLOP/s, ratio {res['ratio']:.3f} ({per}; "
        f"{res['threads']} threads)"
    )


def command(cfg: BenchVINConfig, json_out: Path | None) -> str:
    """``d2m2n bench vin``: the benchmark on ``cfg``; its result written to ``json_out`` (if
    given), its summary returned."""
    from d2m2n.bench import report

    return report(bench_vin(cfg), json_out, summary)
