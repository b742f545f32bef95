"""What E8 writes: its table, the report's section and headline rows, its two figures."""

from __future__ import annotations

import os

import numpy as np

from d2m2n.agents import label
from d2m2n.configs.experiments import E8_SIZES as SIZES
from d2m2n.experiments import table_start
from d2m2n.experiments.figures import RULE_NAMES, plt, style
from d2m2n.io import atomic_save


def table(result: dict) -> str:
    """Markdown: one row per point, SPL (success; CSR with bodies) per agent, messages, blocked
    moves."""
    agents = result["agents"]
    head = (
        "| maps | size | robots | rule | "
        + " | ".join(f"{label(a)} SPL (succ.; CSR)" for a in agents)
        + " | Oracle blocked / robot-step | message bytes, whole (incremental mean): "
        + ", ".join(label(a) for a in agents if a not in ("expert", "oracle-alone"))
        + " | bit-packed map |"
    )
    large = result.get("large_episodes_per_point")
    lines = table_start(
        f"E8: {result['episodes_per_point']} held-out episodes per point"
        + (f" ({large} above {max(SIZES)} a side)" if large is not None else "")
        + ", 7x7 view, range 8; "
        "rule: collisions ignored, blocked under the freeze rule, blocked with PIBT.",
        head,
    )
    for p in result["points"]:
        ag = p["agents"]
        cells = [
            f"{ag[a]['spl']:.3f} ({ag[a]['success_rate']:.2f}"
            + (f"; {ag[a]['csr']:.2f})" if "csr" in ag[a] and p["collisions"] == "block" else ")")
            if a in ag
            else "—"
            for a in agents
        ]
        blocked = ag["oracle"].get("blocked_per_robot_step") if p["collisions"] == "block" else None
        msgs = ", ".join(
            (
                str(ag[a]["message_bytes"])
                + (f" ({ag[a]['delta_bytes']:.0f})" if "delta_bytes" in ag[a] else "")
                if a in ag
                else "—"
            )
            for a in agents
            if a not in ("expert", "oracle-alone")
        )
        lines.append(
            f"| {p['family']} | {p['size']} | {p['robots']} | {p['rule']} | "
            + " | ".join(cells)
            + f" | {'—' if blocked is None else f'{blocked:.3f}'} | {msgs} | {p['bitmap_bytes']} |"
        )
    return "\n".join(lines) + "\n"


HEADLINE = {
    ("complex", 32, 8): "COMPLEX 32×32, 8 robots",
    ("mapf", 64, 16): "MAPF-benchmark 64×64, 16 robots",
}
"""E8's points in the headline table (collisions ignored); ``reproduce --quick`` runs these."""


def headline_rows(e8: dict | None) -> list[str]:
    """E8's headline rows (:data:`HEADLINE`), collisions ignored."""
    rows = []
    for (fam, size, k), what in HEADLINE.items():
        p = next(
            (
                p
                for p in (e8 or {}).get("points", [])
                if (p["family"], p["size"], p["robots"], p["collisions"])
                == (fam, size, k, "ignore")
            ),
            None,
        )
        if p is None:
            continue
        a = p["agents"]
        spl = lambda k, a=a: f"{a[k]['spl']:.2f}" if k in a else "—"  # noqa: E731
        rows.append(
            f"| E8 SPL, {what} (no comm.: {spl('oracle-alone')}) | {spl('d2m2n')} "
            f"| {spl('d2m2n-own')} | {spl('magat')} | {spl('oracle')} | — |"
        )
    return rows


def report_section(e8: dict) -> list[str]:
    """The report's E8 section: its table and figure."""
    ran = {(p["family"], p["size"], p["robots"]) for p in e8["points"]}
    only = ran <= set(HEADLINE)
    return [
        "## E8 — scale (beyond the paper): map size, team size, collisions",
        "",
        "COMPLEX floorplans and whole MAPF-benchmark maps with random tasks; D2M2N with the "
        "default memory of each size (16×16: H=128 at 8 bits; 32×32 and 64×64: the grid memory). "
        "Oracle, "
        "no comm.: communication range 0."
        + (
            " This run: the headline's points only (every point: `d2m2n experiment e8`)."
            if only
            else ""
        ),
        "",
        table(e8),
        "![E8](e8/e8.png)",
        "",
    ]


def plot_e8(path: str | os.PathLike, result: dict) -> None:
    """E8: SPL against the team size, one panel per (map family, size); collisions ignored
    solid, blocked with PIBT dashed, blocked under the freeze rule dotted; the message bytes of
    the Oracle's map in each panel's title."""

    panels = sorted({(p["family"], p["size"]) for p in result["points"]})
    n = len(panels)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.2 * cols, 3.6 * rows + 0.8), dpi=110, sharey=True, squeeze=False
    )
    names = {"complex": "COMPLEX floorplans", "mapf": "MAPF-benchmark maps"}
    for ax, (fam, size) in zip(axes.flat, panels, strict=False):
        pts = [p for p in result["points"] if p["family"] == fam and p["size"] == size]
        for agent in result["agents"]:
            for col, ls in (("ignore", "-"), ("pibt", "--"), ("freeze", ":")):
                have = sorted(
                    (p["robots"], p["agents"][agent]["spl"])
                    for p in pts
                    if p["rule"] == col and agent in p["agents"]
                )
                if not have:
                    continue
                c, marker, label = style(agent)
                ax.plot(
                    [x for x, _ in have],
                    [y for _, y in have],
                    ls,
                    color=c,
                    marker=marker,
                    label=f"{label}, {RULE_NAMES[col]}",
                )
        ax.set_xscale("log", base=2)
        teams = sorted({p["robots"] for p in pts})
        ax.set_xticks(teams, [str(t) for t in teams])
        ax.set_title(f"{names.get(fam, fam)} {size}x{size} (map {pts[0]['bitmap_bytes']} B)")
        ax.set_xlabel("robots")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("SPL")
    handles: dict = {}
    for ax in axes.flat[:n]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    spare = n < axes.size  # an empty panel holds the legend, else it goes under the panels
    where = axes.flat[-1] if spare else fig
    where.legend(
        list(handles.values()),
        list(handles),
        loc="center" if spare else "lower center",
        ncol=1 if spare else 3,
        fontsize=8,
    )
    fig.suptitle(
        f"E8: scale, {result['episodes_per_point']} held-out episodes per point, 7x7 view, range 8"
    )
    fig.tight_layout(rect=(0, 0 if spare else 0.06 + 0.03 * (len(handles) // 3), 1, 1))
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


def plot_e8_scale(path: str | os.PathLike, result: dict, robots: int | None = None) -> None:
    """E8 against the map size, teams of ``robots`` (default: the team run at the most sizes,
    the larger on a tie): SPL (left) and the agent's time per
    robot-step (right: planning, memory, messages and the world's step),
    collisions ignored solid, blocked with PIBT dashed; COMPLEX circles, benchmark maps squares."""

    if robots is None:
        at = {
            k: len({p["size"] for p in result["points"] if p["robots"] == k})
            for k in {p["robots"] for p in result["points"]}
        }
        robots = max(at, key=lambda k: (at[k], k))
    pts = [p for p in result["points"] if p["robots"] == robots]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.6), dpi=110)
    for agent in result["agents"]:
        c, _, label = style(agent)
        for rule, ls in (("ignore", "-"), ("pibt", "--")):
            for fam, marker in (("complex", "o"), ("mapf", "s")):
                have = sorted(
                    (p["size"], p["agents"][agent])
                    for p in pts
                    if p["rule"] == rule and p["family"] == fam and agent in p["agents"]
                )
                if not have:
                    continue
                xs = [x for x, _ in have]
                name = f"{label}, {RULE_NAMES[rule]}" if fam == "complex" else None
                left.plot(xs, [a["spl"] for _, a in have], ls, color=c, marker=marker, label=name)
                ms = [
                    1e3 * a["wall_seconds"] / max(a["robot_steps"], 1)
                    if "wall_seconds" in a
                    else np.nan
                    for _, a in have
                ]
                right.plot(xs, ms, ls, color=c, marker=marker)
    for ax in (left, right):
        ax.set_xscale("log", base=2)
        sizes = sorted({p["size"] for p in pts})
        ax.set_xticks(sizes, [str(x) for x in sizes])
        ax.set_xlabel("map side")
        ax.grid(alpha=0.3)
    left.set_ylim(0, 1.02)
    left.set_ylabel("SPL")
    right.set_yscale("log")
    right.set_ylabel("ms per robot-step (agent + world)")
    left.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"E8 against the map size: {robots} robots; circles COMPLEX, squares benchmark")
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
