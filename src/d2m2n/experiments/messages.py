"""Messages smaller than the map (beyond the paper): D2M2N's SPL against the bytes one message
costs, with the memory's ``H`` values sent as codes of 1…16 bits (``--message-bits``) or as
float32, beside the Oracle, whose message is the bit-packed map, and the Oracle without
communication (0 bytes).

The setting is E3's defaults (COMPLEX 16×16, 4 robots, range 8, 7×7 view) on E3's own held-out
scenario file for that point, so the float32 figures are E3's. Every (agent, bits) is one task
of a sweep (:mod:`d2m2n.sweep`); ``messages.json``, ``messages.md`` and ``messages.png``.
"""

from __future__ import annotations

from pathlib import Path

from d2m2n.evaluation import evaluate
from d2m2n.experiments import multi
from d2m2n.io import atomic_write_bytes, atomic_write_json
from d2m2n.maps.scenarios import generate_scenarios
from d2m2n.sweep import Plan, Task, run_plan

BITS = (1, 2, 3, 4, 6, 8, 16)
AGENTS = ("d2m2n", "d2m2n-own")
SIZE = 16


def defaults_seed(style: str = "project") -> int:
    """The seed of E3's scenario file at its defaults (the robots sweep's point of 4 robots)."""
    i = multi.SWEEPS["robots"].index(multi.DEFAULTS["robots"])
    return multi.SEED + 100 * i + multi.STYLE_SEED[style]


def _run(
    agent: str, bits: int | None, episodes: int, style: str, memory: str, comm_range: int
) -> dict:
    """One point: ``agent`` with ``bits``-bit messages (``None``: its own kind of message)."""
    seed = defaults_seed(style)
    sc = generate_scenarios(
        "complex", SIZE, episodes, robots=multi.DEFAULTS["robots"], seed=seed, style=style
    )
    r = evaluate(
        sc,
        agent,
        fov=multi.DEFAULTS["fov"],
        comm_range=comm_range,
        seed=seed,
        memory=memory,
        message_bits=bits,
    )
    keep = ("spl", "success_rate", "message_bytes", "message_bits", "bytes_received_per_robot_step")
    out = {k: r[k] for k in keep if r.get(k) is not None}
    if comm_range == 0:
        out["message_bytes"] = 0  # no one in range: nothing is sent
    return out


def plan_messages(
    out: Path,
    episodes: int = 500,
    bits: tuple[int, ...] = BITS,
    style: str = "project",
    memory: str = "default",
    command: str | None = None,
) -> Plan:
    """Every (agent, bits) as a task; finishing writes the JSON, the table and the figure."""
    command = command or (
        f"d2m2n experiment messages --out {out} --episodes {episodes} "
        f"--bits {','.join(map(str, bits))} --style {style} --memory {memory}"
    )
    runs = [(a, b, multi.DEFAULTS["comm_range"]) for a in AGENTS for b in (*bits, None)]
    runs += [("oracle", None, multi.DEFAULTS["comm_range"]), ("oracle", None, 0)]
    name = lambda a, b, c: f"{a}-{'float' if b is None else b}" + ("-alone" if c == 0 else "")  # noqa: E731
    tasks = [
        Task(
            f"messages/{name(a, b, c)}",
            _run,
            {
                "agent": a,
                "bits": b,
                "episodes": episodes,
                "style": style,
                "memory": memory,
                "comm_range": c,
            },
            command=command,
            result=out / "tasks" / f"{name(a, b, c)}.json",
            cost=2 if a.startswith("d2m2n") else 1,
        )
        for a, b, c in runs
    ]

    def finish(results: dict) -> dict:
        points = [
            {"agent": a, "bits": b, "comm_range": c, **results[t.key]}
            for (a, b, c), t in zip(runs, tasks, strict=True)
        ]
        result = {
            "experiment": "messages",
            "style": style,
            "size": SIZE,
            "episodes": episodes,
            "seed": defaults_seed(style),
            "memory": memory,
            "defaults": multi.DEFAULTS,
            "bitmap_bytes": (SIZE * SIZE + 7) // 8,
            "points": points,
        }
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "messages.json", result)
        atomic_write_bytes(out / "messages.md", table(result).encode())
        from d2m2n.plots import plot_messages

        plot_messages(out / "messages.png", result)
        return result

    return Plan("messages", tasks, finish)


def run_messages(
    out: Path,
    episodes: int = 500,
    bits: tuple[int, ...] = BITS,
    style: str = "project",
    memory: str = "default",
    progress: bool = True,
    workers: int = 1,
    ray: str | None = None,
) -> dict:
    """Run the sweep (see :func:`plan_messages`; ``workers`` / ``ray``: :mod:`d2m2n.sweep`)."""
    return run_plan(plan_messages(out, episodes, bits, style, memory), workers, ray, progress)


def table(result: dict) -> str:
    """Markdown: SPL (success) and bytes per message, per agent and bits."""
    lines = [
        f"Messages at E3's defaults ({result['episodes']} held-out episodes x 4 robots, COMPLEX "
        f"{result['size']}x{result['size']}, seed {result['seed']}); the bit-packed map is "
        f"{result['bitmap_bytes']} bytes.",
        "",
        "| agent | message | bytes | SPL | success |",
        "|---|---|---|---|---|",
    ]
    for p in result["points"]:
        kind = (
            "none (range 0)"
            if p["comm_range"] == 0
            else "bit-packed map"
            if p["agent"] == "oracle"
            else "float32"
            if p["bits"] is None
            else f"{p['bits']} bits a value"
        )
        lines.append(
            f"| {p['agent']} | {kind} | {p['message_bytes']} | {p['spl']:.3f} "
            f"| {p['success_rate']:.3f} |"
        )
    return "\n".join(lines) + "\n"
