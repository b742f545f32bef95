"""Messages smaller than the map (beyond the paper): D2M2N's SPL against the bytes one message
costs, with the memory's ``H`` values sent as codes of 1…16 bits (``--message-bits``) or as
float32, beside the Oracle, whose message is the bit-packed map, and the Oracle without
communication (0 bytes). Every point with communication runs with incremental messages
(:mod:`d2m2n.world.comms`: only the blocks changed since the sender last reached that neighbour),
which changes nothing the robots do, so it reports both sizes: ``message_bytes`` (a whole
message) and ``delta_bytes`` (the mean a link carried; ``delta_bytes_max`` the largest).

At 16×16 the setting is E3's defaults (COMPLEX, 4 robots, range 8, 7×7 view) on E3's own
held-out scenario file for that point, so the float32 figures are E3's; at 32×32 and 64×64 it is
E8's point of :data:`SETTINGS` (COMPLEX 32×32 with 8 robots, whole 64×64 MAPF-benchmark maps
with 16; collisions ignored) on E8's file, with the default memory of that size. Every (size,
agent, bits) is one task of a sweep (:mod:`d2m2n.sweep`); ``messages.json``, ``messages.md`` and
``messages.png`` (a panel a size).
"""

from __future__ import annotations

import os
from pathlib import Path

from d2m2n.configs import command_line
from d2m2n.configs.experiments import MESSAGES_SETTINGS as SETTINGS
from d2m2n.configs.experiments import MESSAGES_SIZE as SIZE
from d2m2n.configs.experiments import MessagesConfig
from d2m2n.evaluation import evaluate
from d2m2n.experiments import save_result
from d2m2n.experiments.episodes import (
    E3_DEFAULTS,
    e3_defaults_seed,
    e8_point_seed,
    e8_scenarios,
)
from d2m2n.experiments.figures import plt, style
from d2m2n.io import atomic_save
from d2m2n.maps.generate import generate_scenarios
from d2m2n.sweep import Plan, Task, run_plan

AGENTS = ("d2m2n", "d2m2n-own")


def seed_of(size: int, style: str = "project") -> int:
    """The seed of one size's file (and of its evaluation): E3's at 16, E8's point above."""
    if size == SIZE:
        return e3_defaults_seed(style)
    family, robots = SETTINGS[size]
    return e8_point_seed(family, size, robots)


def scenarios(size: int, episodes: int, style: str = "project"):
    """The held-out file of one size: E3's defaults at 16, E8's point above."""
    if size == SIZE:
        seed = e3_defaults_seed(style)
        robots = E3_DEFAULTS["robots"]
        return generate_scenarios("complex", SIZE, episodes, robots=robots, seed=seed, style=style)
    family, robots = SETTINGS[size]
    return e8_scenarios(family, size, robots, episodes)


def _run(
    agent: str,
    bits: int | None,
    episodes: int,
    style: str,
    memory: str,
    comm_range: int,
    size: int = SIZE,
) -> dict:
    """One point: ``agent`` with ``bits``-bit messages (``None``: its own kind of message)."""
    sc, seed = scenarios(size, episodes, style), seed_of(size, style)
    r = evaluate(
        sc,
        agent,
        fov=E3_DEFAULTS["fov"],
        comm_range=comm_range,
        seed=seed,
        memory=memory,
        message_bits=bits,
        messages="full" if comm_range == 0 else "delta",
    )
    keep = ("spl", "success_rate", "message_bits")
    out = {k: r[k] for k in keep if r.get(k) is not None}
    if comm_range == 0:  # no one in range: nothing is sent
        return out | {"message_bytes": 0, "delta_bytes": 0, "delta_bytes_max": 0}
    return out | {
        "message_bytes": r["message_bytes_full"],
        "delta_bytes": r["message_bytes"],
        "delta_bytes_max": r["message_bytes_max"],
        "bytes_received_per_robot_step": r["bytes_received_per_robot_step"],
    }


def plan_messages(
    out: Path,
    episodes: int = MessagesConfig.episodes,
    bits: tuple[int, ...] = MessagesConfig.bits,
    style: str = MessagesConfig.style,
    memory: str = MessagesConfig.memory,
    command: str | None = None,
    sizes: tuple[int, ...] = MessagesConfig.sizes,
) -> Plan:
    """Every (size, agent, bits) as a task; finishing writes the JSON, the table and the
    figure. ``memory`` is the 16×16 one; larger maps take their size's default memory."""
    cfg = MessagesConfig(episodes, tuple(bits), str(memory), style, tuple(sizes))
    cfg.check()
    command = command or command_line("d2m2n experiment messages", cfg, out=out)
    c8 = E3_DEFAULTS["comm_range"]
    runs = [(s, a, b, c8) for s in sizes for a in AGENTS for b in (*bits, None)]
    runs += [(s, "oracle", None, c) for s in sizes for c in (c8, 0)]
    name = lambda s, a, b, c: (  # noqa: E731
        ("" if s == SIZE else f"{s}-")
        + f"{a}-{'float' if b is None else b}"
        + ("-alone" if c == 0 else "")
    )
    tasks = [
        Task(
            f"messages/{name(s, a, b, c)}",
            _run,
            {
                "agent": a,
                "bits": b,
                "episodes": episodes,
                "style": style,
                "memory": memory if s == SIZE else "default",
                "comm_range": c,
                **({} if s == SIZE else {"size": s}),
            },
            command=command,
            result=out / "tasks" / f"{name(s, a, b, c)}.json",
            cost=(2 if a.startswith("d2m2n") else 1) * s * s,
        )
        for s, a, b, c in runs
    ]

    def finish(results: dict) -> dict:
        points = [
            {"size": s, "agent": a, "bits": b, "comm_range": c, **results[t.key]}
            for (s, a, b, c), t in zip(runs, tasks, strict=True)
        ]
        result = {
            "experiment": "messages",
            "style": style,
            "sizes": list(sizes),
            "settings": {
                str(s): {
                    "maps": SETTINGS[s][0],
                    "robots": SETTINGS[s][1],
                    "seed": seed_of(s, style),
                    "bitmap_bytes": (s * s + 7) // 8,
                }
                for s in sizes
            },
            "episodes": episodes,
            "seed": e3_defaults_seed(style),
            "memory": memory,
            "defaults": E3_DEFAULTS,
            "points": points,
        }

        return save_result(out, "messages", result, table, plot_messages)

    return Plan("messages", tasks, finish)


def run_messages(
    out: Path,
    episodes: int = MessagesConfig.episodes,
    bits: tuple[int, ...] = MessagesConfig.bits,
    style: str = MessagesConfig.style,
    memory: str = MessagesConfig.memory,
    progress: bool = True,
    workers: int = 1,
    ray: str | None = None,
    sizes: tuple[int, ...] = MessagesConfig.sizes,
) -> dict:
    """Run the sweep (see :func:`plan_messages`; ``workers`` / ``ray``: :mod:`d2m2n.sweep`)."""
    plan = plan_messages(out, episodes, bits, style, memory, sizes=sizes)
    return run_plan(plan, workers, ray, progress)


def table(result: dict) -> str:
    """Markdown: SPL (success) and bytes per message (whole and incremental), per agent and
    bits."""
    lines = [
        f"Messages, {result['episodes']} held-out episodes a size (range 8, 7x7 view): "
        + "; ".join(
            f"{s}x{s}: {v['maps']} maps, {v['robots']} robots, seed {v['seed']}, bit-packed map "
            f"{v['bitmap_bytes']} bytes"
            for s, v in result["settings"].items()
        )
        + ".",
        "",
        "| size | agent | message | bytes | incremental bytes, mean / max | SPL | success |",
        "|---|---|---|---|---|---|---|",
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
            f"| {p['size']} | {p['agent']} | {kind} | {p['message_bytes']} | "
            + (f"{p['delta_bytes']:.1f} / {p['delta_bytes_max']}" if "delta_bytes" in p else "—")
            + f" | {p['spl']:.3f} | {p['success_rate']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def command(cfg: MessagesConfig, out: Path, **sweep) -> str:
    """``d2m2n experiment messages``: run ``cfg`` into ``out``; returns the table and what was
    written."""
    from dataclasses import asdict

    from d2m2n.checkpoints import choose_memory

    choose_memory(cfg.memory)  # a clear error for an unknown memory, before the first point
    res = run_messages(out, **asdict(cfg), **sweep)
    files = f"{out / 'messages.json'}, {out / 'messages.md'} and {out / 'messages.png'}"
    return f"{table(res)}\nwrote {files}"


def plot_messages(path: str | os.PathLike, result: dict) -> None:
    """SPL against bytes per message, a panel a map size: D2M2N's quantised and float32
    messages, the Oracle's bit-packed map, and the Oracle without communication (0 bytes, a
    dashed line); hollow markers: the same runs' incremental messages (mean bytes a link
    carried)."""
    sizes = result["sizes"]
    fig, axes = plt.subplots(1, len(sizes), figsize=(6.4 * len(sizes), 5.6), dpi=110, squeeze=False)
    for ax, size in zip(axes[0], sizes, strict=True):
        pts = [p for p in result["points"] if p["size"] == size]
        setting = result["settings"][str(size)]
        kinds = (  # whole messages (filled markers), incremental ones (hollow): the same runs
            ("message_bytes", "-", None, "B bits a value; float32 at {} B", ": the bit-packed map"),
            ("delta_bytes", ":", "none", "incremental, mean bytes", ", incremental (mean bytes)"),
        )
        for agent in ("d2m2n", "d2m2n-own"):
            mine = [p for p in pts if p["agent"] == agent]
            c, marker, label = style(agent)
            for key, ls, mfc, what, _ in kinds:
                have = sorted((p[key], p["spl"]) for p in mine if key in p)
                if have:
                    what = what.format(max(x for x, _ in have))
                    xs, ys = zip(*have, strict=True)
                    ax.plot(xs, ys, ls, color=c, marker=marker, mfc=mfc, label=f"{label} ({what})")
        c, marker, label = style("oracle")
        for p in pts:
            if p["agent"] != "oracle":
                continue
            if p["comm_range"] == 0:
                ax.axhline(p["spl"], color=c, ls="--", lw=1, label=f"{label} without communication")
                continue
            for key, _, mfc, _, what in kinds:
                if key in p:
                    ax.plot([p[key]], [p["spl"]], "*", ms=12, color=c, mfc=mfc, label=label + what)
        ax.axvline(setting["bitmap_bytes"], color="#999", ls=":", lw=1)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("bytes per message (the dotted vertical line: the bit-packed map)")
        ax.set_ylabel("SPL")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
        maps = "COMPLEX" if setting["maps"] == "complex" else "MAPF-benchmark"
        ax.set_title(
            f"{maps} {size}x{size}, {setting['robots']} robots, range 8 "
            f"({result['episodes']} episodes)",
            fontsize=10,
        )
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
