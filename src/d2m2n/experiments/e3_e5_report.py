"""What E3–E5 write: the result files, the report's lines and headline rows, the figure."""

from __future__ import annotations

import os
from pathlib import Path

from d2m2n.experiments.figures import line, plt, style
from d2m2n.io import atomic_save, atomic_write_json


def save(out: Path, name: str, result: dict) -> None:

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / f"{name}.json", result)
    plot_multi(out / f"{name}.png", result)


def at_defaults(e3: dict) -> dict:
    """E3's agents at its defaults (the robots sweep's point at the default team)."""
    return next(
        p["agents"] for p in e3["sweeps"]["robots"] if p["value"] == e3["defaults"]["robots"]
    )


def _spl3(point: dict, agent: str) -> str:
    v = point.get(agent)
    return "—" if v is None else f"{v['spl']:.3f}"


def _e3_lines(e3: dict, agents: list[str], suffix: str) -> list[str]:
    """E3's table of its three sweeps, MAGAT sampled, the defaults with bodies, its figure."""
    lines: list[str] = []
    lines += [
        "### E3 — multi-robot SPL vs robots, range, field of view (paper fig_3exp)",
        "",
        f"Paper at the defaults: D2M2N ≈ {e3['paper']['d2m2n']}, Oracle ≈ {e3['paper']['oracle']},"
        f" MAGAT ≈ {e3['paper']['magat']}. {e3['episodes_per_point']} episodes per point.",
        "",
        "| sweep | value | " + " | ".join(agents) + " |",
        "|---|---|" + "---|" * len(agents),
    ]
    for name, points in e3["sweeps"].items():
        for p in points:
            lines.append(
                f"| {name} | {p['value']} | "
                + " | ".join(_spl3(p["agents"], a) for a in agents)
                + " |"
            )
    sampled = next(
        (
            p["agents"]
            for p in e3["sweeps"]["robots"]
            if "magat-sampled" in p["agents"] and "magat" in p["agents"]
        ),
        None,
    )
    if sampled:
        m, ms = sampled["magat"], sampled["magat-sampled"]
        lines += [
            "",
            f"MAGAT ({m.get('variant', 'F-128')}, {m.get('parameters', '?')} parameters) acts by "
            f"argmax; sampling from its softmax at the defaults gives SPL {ms['spl']:.3f} "
            f"(success {ms['success_rate']:.3f}) against {m['spl']:.3f} ({m['success_rate']:.3f}).",
        ]
    if "bodies" in e3:
        b = e3["bodies"]["agents"]
        lines += [
            "",
            "The defaults' episodes with bodies (collisions blocked, PIBT coordination among "
            "robots in range), SPL (CSR): "
            + ", ".join(
                f"{a} {b[a]['spl']:.3f} ({b[a].get('csr', float('nan')):.2f})"
                for a in agents
                if a in b
            )
            + ".",
        ]
    lines += ["", f"![E3](e3{suffix}/e3{suffix}.png)", ""]
    return lines


def _e4_lines(e4: dict, agents: list[str], suffix: str) -> list[str]:
    """E4's table over the noise levels beside the paper's, and its figure."""
    lines: list[str] = []
    lines += ["### E4 — sensor noise", ""]
    lines += [
        "| p | " + " | ".join(agents) + " | paper D2M2N | paper MAGAT |",
        "|---|" + "---|" * (len(agents) + 2),
    ]
    for k, p in enumerate(e4["points"]):
        lines.append(
            f"| {p['value']} | "
            + " | ".join(_spl3(p["agents"], a) for a in agents)
            + f" | {e4['paper']['d2m2n'][k]} | {e4['paper']['magat'][k]} |"
        )
    lines += ["", f"![E4](e4{suffix}/e4{suffix}.png)", ""]
    return lines


def _e5_lines(e5: dict, agents: list[str], suffix: str) -> list[str]:
    """E5's table of SPL per goal index beside the paper's, and its figure."""
    lines: list[str] = []
    lines += ["### E5 — multiple goals (SPL per goal index)", ""]
    lines += [
        "| agent | " + " | ".join(str(g + 1) for g in range(e5["goals"])) + " |",
        "|---|" + "---|" * e5["goals"],
    ]
    for a in agents:
        spls = e5["results"][a]["spl_per_goal"]
        lines.append(f"| {a} | " + " | ".join(f"{x:.3f}" for x in spls) + " |")
    for a, ys in e5["paper"].items():
        lines.append(f"| paper {a} | " + " | ".join(str(x) for x in ys) + " |")
    lines += ["", f"![E5](e5{suffix}/e5{suffix}.png)", ""]
    return lines


def report_lines(results: dict, suffix: str, missing: dict | None = None) -> list[str]:
    """The report's E3, E4 and E5 tables and figures of one floorplan style (``suffix``: ``""``
    or ``"-authors"``); an experiment the run left out is skipped, one that did not finish
    (``missing``) named."""
    lines: list[str] = []
    e3, e4, e5 = (results.get(e + suffix) for e in ("e3", "e4", "e5"))
    lines += [
        f"Missing: {e.upper()}: {why}."
        for e, why in (missing or {}).items()
        if e in (f"e3{suffix}", f"e4{suffix}", f"e5{suffix}")
    ]
    present = [e for e in (e3, e4, e5) if e is not None]
    if not present:
        return lines + [""]
    agents = present[0]["agents"]
    if e3 is not None:
        lines += _e3_lines(e3, agents, suffix)
    if e4 is not None:
        lines += _e4_lines(e4, agents, suffix)
    if e5 is not None:
        lines += _e5_lines(e5, agents, suffix)
    return lines


def report_block(results: dict, quick: bool, missing: dict) -> list[str]:
    """The report's E3–E5 section: both floorplan styles, their tables and figures."""
    lines = ["## E3–E5 — the multi-robot task on this project's floorplans", ""]
    lines += report_lines(results, "", missing)
    if "e3-authors" in results or "e3-authors" in missing:
        lines += [
            "## E3–E5 on the authors' floorplans",
            "",
            "The same experiments on held-out floorplans of the authors' style (docs/world.md), "
            "most likely the maps behind the paper's numbers, on scenario seeds of their own"
            + (" (the quick run: E3 at its defaults only)." if quick else "."),
            "",
        ]
        lines += report_lines(results, "-authors", missing)
    return lines


def _spl2(point: dict, agent: str) -> str:
    v = point.get(agent)
    return "—" if v is None else f"{v['spl']:.2f}"


def headline_rows(results: dict) -> list[str]:
    """E3's (both styles, and with bodies), E4's and E5's rows of the headline table."""
    spl = _spl2
    lines = []
    pe3 = (results.get("e3") or results.get("e3-authors") or {}).get("paper")
    for e, what in (
        ("e3", "4 robots, range 8, 7×7 view"),
        ("e3-authors", "the same on the authors' floorplans"),
    ):
        if e in results:
            a = at_defaults(results[e])
            also = f" (paper's H=32 memory: {spl(a, 'd2m2n-paper')})" if "d2m2n-paper" in a else ""
            lines.append(
                f"| E3 SPL, {what}{also} | {spl(a, 'd2m2n')} | {spl(a, 'd2m2n-own')} "
                f"| {spl(a, 'magat')} | {spl(a, 'oracle')} | {pe3['d2m2n']} / {pe3['magat']} |"
            )
        if e == "e3" and "bodies" in results.get(e, {}):
            a = results[e]["bodies"]["agents"]
            lines.append(
                f"| E3 SPL, the same with bodies (collisions blocked, PIBT) | {spl(a, 'd2m2n')} "
                f"| {spl(a, 'd2m2n-own')} | {spl(a, 'magat')} | {spl(a, 'oracle')} | — |"
            )
    if "e4" in results:
        e4, pe4 = results["e4"]["points"][-1], results["e4"]["paper"]
        bayes = e4["agents"].get("oracle-bayes")
        also = f" (Bayesian Oracle: {bayes['spl']:.2f})" if bayes else ""
        lines.append(
            f"| E4 SPL, sensor noise p = {e4['value']}{also} | {spl(e4['agents'], 'd2m2n')} "
            f"| {spl(e4['agents'], 'd2m2n-own')} | {spl(e4['agents'], 'magat')} "
            f"| {spl(e4['agents'], 'oracle')} | {pe4['d2m2n'][-1]} / {pe4['magat'][-1]} |"
        )
    if "e5" in results:
        e5, pe5 = results["e5"]["results"], results["e5"]["paper"]
        last = lambda agent: (  # noqa: E731 - SPL at the last goal of E5
            f"{e5[agent]['spl_per_goal'][-1]:.2f}" if agent in e5 else "—"
        )
        g = len(pe5["d2m2n"])
        lines.append(
            f"| E5 SPL at goal {g} of {g} | {last('d2m2n')} | {last('d2m2n-own')} "
            f"| {last('magat')} | {last('oracle')} | {pe5['d2m2n'][-1]} / {pe5['magat'][-1]} |"
        )
    return lines


AXIS_LABEL = {
    "robots": "number of robots",
    "comm_range": "communication range (Manhattan)",
    "fov": "field of view F (F x F)",
}


def plot_multi(path: str | os.PathLike, result: dict) -> None:
    """E3 (three panels), E4 or E5 from their results dicts; lines per agent, paper dashed."""
    exp = result["experiment"]
    mem = result.get("memory", {})
    maps = "the authors' floorplans" if result.get("style") == "authors" else "COMPLEX"
    if exp == "E3":
        n = len(result["sweeps"])  # three sweeps, or the defaults point alone
        fig, axes = plt.subplots(
            1,
            n,
            figsize=(max(4.3 * n + 0.1, 7.5), 4.4 + (n == 1)),
            dpi=110,
            sharey=True,
            squeeze=False,
        )
        axes = axes[0]
        for ax, (name, points) in zip(axes, result["sweeps"].items(), strict=True):
            xs = [p["value"] for p in points]
            for agent in result["agents"]:
                have = [
                    (p["value"], p["agents"][agent]["spl"]) for p in points if agent in p["agents"]
                ]
                line(ax, [x for x, _ in have], [y for _, y in have], agent, memory=mem.get(agent))
            for agent, v in result.get("paper", {}).items():
                d = result["defaults"][name]
                col, marker, label = style(agent)
                ax.plot(
                    [d],
                    [v],
                    marker,
                    color=col,
                    alpha=0.5,
                    markersize=9,
                    label=f"{label} (paper, defaults)",
                )
            ax.set_xlabel(AXIS_LABEL[name])
            ax.set_ylim(0, 1.02)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("SPL")
        # one legend under the panels, where it covers no line
        handles, labels = axes[-1].get_legend_handles_labels()
        fig.legend(
            handles, labels, loc="lower center", ncol=4 if n > 1 else 3, fontsize=8, frameon=False
        )
        fig.suptitle(f"E3: {maps} 16x16, {result['episodes_per_point']} episodes per point")
        rect = (0, 0.13 if n > 1 else 0.2, 1, 1)
    else:
        rect = (0, 0, 1, 1)
        fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
        if exp == "E4":
            xs = [p["value"] for p in result["points"]]
            for agent in result["agents"]:
                ys = [p["agents"][agent]["spl"] for p in result["points"]]
                line(ax, xs, ys, agent, memory=mem.get(agent))
            ax.set_xlabel("sensor noise p (flip probability per cell and step)")
            title = f"E4: noise, {maps}, {result['episodes_per_point']} episodes per point"
        else:
            xs = list(range(1, result["goals"] + 1))
            for agent in result["agents"]:
                ys = result["results"][agent]["spl_per_goal"]
                line(ax, xs, ys, agent, memory=mem.get(agent))
            ax.set_xlabel("goal index")
            ax.set_xticks(xs)
            title = f"E5: multiple goals, {maps}, {result['episodes']} episodes"
        for agent, ys in result.get("paper", {}).items():
            n = min(len(xs), len(ys))  # E5 with fewer goals than the paper's five
            line(ax, xs[:n], ys[:n], agent, paper=True)
        ax.set_ylabel("SPL")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(title)
    fig.tight_layout(rect=rect)
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
