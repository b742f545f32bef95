"""Pictures from results and scenario files (never trains, never simulates)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from d2m2n.io import atomic_save  # noqa: E402

ROBOT_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2")


def draw_grid(ax, grid: np.ndarray) -> None:
    """Occupancy grid: obstacles dark grey, free white, thin cell lines."""
    ax.imshow(grid, cmap="Greys", vmin=0, vmax=1.4, interpolation="nearest")
    h, w = grid.shape
    ax.set_xticks(np.arange(-0.5, w, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, h, 1), minor=True)
    ax.grid(which="minor", color="#dddddd", linewidth=0.4)
    ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)


def figure_size(shape: tuple[int, int], side: float = 5.2) -> tuple[float, float]:
    """Inches of a one-map figure: ``side`` square, the longer side stretched for a map of
    another aspect (at most 2.5 times)."""
    h, w = shape[:2]
    stretch = min(2.5, max(h, w) / min(h, w))
    return (side * stretch, side) if w >= h else (side, side * stretch)


def plot_episode(
    path: str | os.PathLike,
    grid: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    paths: list[np.ndarray] | None = None,
    title: str = "",
) -> None:
    """One episode: map, each robot's start (circle), goals (numbered squares), path."""
    fig, ax = plt.subplots(figsize=figure_size(grid.shape), dpi=120)
    draw_grid(ax, grid)
    for k, s in enumerate(starts):
        col = ROBOT_COLOURS[k % len(ROBOT_COLOURS)]
        if paths is not None:
            p = paths[k]
            ax.plot(p[:, 1], p[:, 0], "-", color=col, linewidth=2, alpha=0.8)
        ax.plot(
            s[1], s[0], "o", color=col, markersize=11, markeredgecolor="black", label=f"robot {k}"
        )
        for j, gl in enumerate(goals[k]):
            ax.plot(gl[1], gl[0], "s", color=col, markersize=11, markeredgecolor="black")
            ax.text(gl[1], gl[0], str(j + 1), ha="center", va="center", fontsize=7, color="white")
    ax.set_title(title or "episode: start ○, goal ■", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=min(4, len(starts)), fontsize=8)
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


AGENT_STYLE = {
    "d2m2n": ("#1f77b4", "o", "D2M2N"),
    "d2m2n-own": ("#9467bd", "D", "D2M2N + own map"),
    "d2m2n-bfs": ("#aec7e8", "o", "D2M2N, BFS for the VIN"),
    "d2m2n-paper": ("#1f77b4", "*", "D2M2N, the paper's H=32 memory"),
    "oracle": ("#2ca02c", "s", "Oracle"),
    "oracle-bayes": ("#17becf", "P", "Oracle, Bayesian grid"),
    "magat": ("#d62728", "^", "MAGAT"),
    "expert": ("#7f7f7f", "x", "expert (true map)"),
    "oracle-alone": ("#8c564b", "v", "Oracle, no comm."),
}
AXIS_LABEL = {
    "robots": "number of robots",
    "comm_range": "communication range (Manhattan)",
    "fov": "field of view F (F x F)",
}


def _line(ax, xs, ys, agent, paper: bool = False, memory: str | None = None) -> None:
    col, marker, label = AGENT_STYLE.get(agent, ("#333333", ".", agent))
    if memory not in (None, "default"):  # a memory agent run on another memory (--memory)
        label = f"{label} [memory {Path(memory).stem}]"
    if paper:
        ax.plot(xs, ys, "--", color=col, marker=marker, alpha=0.5, label=f"{label} (paper)")
    elif agent == "oracle":  # wide and light, underneath: an agent level with it stays visible
        ax.plot(xs, ys, "-", color=col, marker=marker, lw=4, alpha=0.45, zorder=1, label=label)
    else:
        ax.plot(xs, ys, "-", color=col, marker=marker, label=label)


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
                _line(ax, [x for x, _ in have], [y for _, y in have], agent, memory=mem.get(agent))
            for agent, v in result.get("paper", {}).items():
                d = result["defaults"][name]
                col, marker, label = AGENT_STYLE.get(agent, ("#333", ".", agent))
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
                _line(ax, xs, ys, agent, memory=mem.get(agent))
            ax.set_xlabel("sensor noise p (flip probability per cell and step)")
            title = f"E4: noise, {maps}, {result['episodes_per_point']} episodes per point"
        else:
            xs = list(range(1, result["goals"] + 1))
            for agent in result["agents"]:
                ys = result["results"][agent]["spl_per_goal"]
                _line(ax, xs, ys, agent, memory=mem.get(agent))
            ax.set_xlabel("goal index")
            ax.set_xticks(xs)
            title = f"E5: multiple goals, {maps}, {result['episodes']} episodes"
        for agent, ys in result.get("paper", {}).items():
            n = min(len(xs), len(ys))  # E5 with fewer goals than the paper's five
            _line(ax, xs[:n], ys[:n], agent, paper=True)
        ax.set_ylabel("SPL")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(title)
    fig.tight_layout(rect=rect)
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


def animate_episode(
    path: str | os.PathLike,
    grid: np.ndarray,
    paths: np.ndarray,
    goals: np.ndarray,
    comm_range: int | None = None,
    cell: int = 24,
    ms_per_frame: int = 250,
    beliefs: np.ndarray | None = None,
    exact: np.ndarray | None = None,
) -> int:
    """Animated GIF of an episode: map, trails, robots, goals, communication links, and with
    ``beliefs`` each robot's decoded belief beside the map (dark = likely occupied, the robot's
    cell in its colour); with ``exact`` (the exact shared beliefs) its errors are marked: red
    dots = an obstacle it has seen or heard of but lost, blue dots = a phantom obstacle.

    Args:
        paths: ``(R, T+1, 2)`` positions per step; goals: ``(R, G, 2)``;
        beliefs: ``(T, R, H, W)`` in [0, 1], the belief each robot plans on at step ``t``;
        exact: ``(T, R, H, W)`` bool, the exact OR of what it has observed and heard of.
    Returns:
        The number of frames written.
    """
    from PIL import Image, ImageDraw

    h, w = grid.shape
    base = Image.new("RGB", (w * cell, h * cell), "white")
    d = ImageDraw.Draw(base)
    for r, c in np.argwhere(grid == 1):
        d.rectangle([c * cell, r * cell, (c + 1) * cell - 1, (r + 1) * cell - 1], fill=(90, 90, 90))
    for x in range(0, w * cell, cell):
        d.line([x, 0, x, h * cell], fill=(225, 225, 225))
    for y in range(0, h * cell, cell):
        d.line([0, y, w * cell, y], fill=(225, 225, 225))

    def centre(p):
        return (int(p[1]) * cell + cell // 2, int(p[0]) * cell + cell // 2)

    frames = []
    for t in range(paths.shape[1]):
        im = base.copy()
        dr = ImageDraw.Draw(im)
        for k in range(len(paths)):
            col = ROBOT_COLOURS[k % len(ROBOT_COLOURS)]
            for g in goals[k]:
                x, y = centre(g)
                dr.rectangle(
                    [x - cell // 3, y - cell // 3, x + cell // 3, y + cell // 3],
                    outline=col,
                    width=3,
                )
            trail = [centre(p) for p in paths[k, : t + 1]]
            if len(trail) > 1:
                dr.line(trail, fill=col, width=3)
        if comm_range is not None:
            for i in range(len(paths)):
                for j in range(i + 1, len(paths)):
                    if np.abs(paths[i, t] - paths[j, t]).sum() <= comm_range:
                        dr.line(
                            [centre(paths[i, t]), centre(paths[j, t])], fill=(255, 170, 0), width=2
                        )
        for k in range(len(paths)):
            x, y = centre(paths[k, t])
            dr.ellipse(
                [x - cell // 3, y - cell // 3, x + cell // 3, y + cell // 3],
                fill=ROBOT_COLOURS[k % len(ROBOT_COLOURS)],
                outline="black",
            )
        dr.rectangle([0, 0, 52, 12], fill="white")
        dr.text((3, 1), f"t = {t}", fill=(0, 0, 0))
        if beliefs is not None:
            k = min(t, len(beliefs) - 1)
            im = _with_beliefs(im, beliefs[k], paths[:, t], None if exact is None else exact[k])
        frames.append(im)
    atomic_save(
        path,
        lambda f: frames[0].save(
            f, format="GIF", save_all=True, append_images=frames[1:], duration=ms_per_frame, loop=0
        ),
    )
    return len(frames)


def _with_beliefs(im, belief: np.ndarray, pos: np.ndarray, exact, cell: int = 10):
    """``im`` with one small belief panel per robot to its right (two columns)."""
    from PIL import Image, ImageDraw

    r, h, w = belief.shape
    cols = 2
    rows = (r + cols - 1) // cols
    pw, ph = w * cell + 10, h * cell + 22
    out = Image.new("RGB", (im.width + cols * pw + 6, max(im.height, rows * ph + 4)), "white")
    out.paste(im, (0, 0))
    d = ImageDraw.Draw(out)
    for k in range(r):
        x0 = im.width + 6 + (k % cols) * pw
        y0 = 4 + (k // cols) * ph
        col = ROBOT_COLOURS[k % len(ROBOT_COLOURS)]
        d.text((x0, y0), f"robot {k} belief", fill=col)
        y0 += 12
        grey = (255 * (1 - belief[k])).astype(np.uint8)  # dark = occupied
        tile = Image.fromarray(grey, "L").resize((w * cell, h * cell), Image.NEAREST)
        out.paste(tile.convert("RGB"), (x0, y0))
        marks = []
        if exact is not None:
            marks = [
                ((belief[k] < 0.5) & exact[k], (220, 30, 30)),
                ((belief[k] >= 0.5) & ~exact[k], (30, 90, 220)),
            ]
        for mask, fill in marks:
            for rr, cc in np.argwhere(mask):
                cx, cy = x0 + cc * cell + cell // 2, y0 + rr * cell + cell // 2
                d.ellipse([cx - 2, cy - 2, cx + 2, cy + 2], fill=fill)
        pr, pc = pos[k]
        d.rectangle(
            [x0 + pc * cell, y0 + pr * cell, x0 + (pc + 1) * cell - 1, y0 + (pr + 1) * cell - 1],
            fill=col,
        )
        d.rectangle([x0 - 1, y0 - 1, x0 + w * cell, y0 + h * cell], outline=col, width=1)
    return out


def plot_dataset_samples(path: str | os.PathLike, samples: dict[str, list]) -> int:
    """E7 (the paper's figure ``fig_2dataset``): one row per dataset, one panel per sample.

    Args:
        samples: ``{row title: [(grid, start, goal, caption), ...]}``.
    Returns:
        The number of panels drawn.
    """
    rows = list(samples)
    cols = max(len(v) for v in samples.values())
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.6 * cols, 2.9 * len(rows)), dpi=110)
    axes = np.atleast_2d(axes)
    panels = 0
    for r, name in enumerate(rows):
        for c in range(cols):
            ax = axes[r, c]
            if c >= len(samples[name]):
                ax.axis("off")
                continue
            grid, start, goal, caption = samples[name][c]
            draw_grid(ax, grid)
            ax.plot(start[1], start[0], "o", color="#1f77b4", markersize=8, markeredgecolor="k")
            ax.plot(goal[1], goal[0], "s", color="#d62728", markersize=8, markeredgecolor="k")
            ax.set_title(caption, fontsize=8)
            if c == 0:
                ax.set_ylabel(name, fontsize=10)
            panels += 1
    fig.suptitle("E7: dataset samples (start ●, goal ■)", fontsize=11)
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
    return panels


RULE_NAMES = {"ignore": "collisions ignored", "pibt": "bodies, PIBT", "freeze": "bodies, freeze"}


def plot_e8(path: str | os.PathLike, result: dict) -> None:
    """E8: SPL against the team size, one panel per (map family, size); collisions ignored
    solid, blocked with PIBT dashed, blocked under the freeze rule dotted; the message bytes of
    the Oracle's map in each panel's title."""
    from d2m2n.experiments.e8 import point_rule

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
                    if point_rule(p) == col and agent in p["agents"]
                )
                if not have:
                    continue
                c, marker, label = AGENT_STYLE.get(agent, ("#333333", ".", agent))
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
    from d2m2n.experiments.e8 import point_rule

    if robots is None:
        at = {
            k: len({p["size"] for p in result["points"] if p["robots"] == k})
            for k in {p["robots"] for p in result["points"]}
        }
        robots = max(at, key=lambda k: (at[k], k))
    pts = [p for p in result["points"] if p["robots"] == robots]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.6), dpi=110)
    for agent in result["agents"]:
        c, _, label = AGENT_STYLE.get(agent, ("#333333", ".", agent))
        for rule, ls in (("ignore", "-"), ("pibt", "--")):
            for fam, marker in (("complex", "o"), ("mapf", "s")):
                have = sorted(
                    (p["size"], p["agents"][agent])
                    for p in pts
                    if point_rule(p) == rule and p["family"] == fam and agent in p["agents"]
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
            c, marker, label = AGENT_STYLE.get(agent, ("#333333", ".", agent))
            for key, ls, mfc, what, _ in kinds:
                have = sorted((p[key], p["spl"]) for p in mine if key in p)
                if have:
                    what = what.format(max(x for x, _ in have))
                    xs, ys = zip(*have, strict=True)
                    ax.plot(xs, ys, ls, color=c, marker=marker, mfc=mfc, label=f"{label} ({what})")
        c, marker, label = AGENT_STYLE.get("oracle", ("#000000", "*", "Oracle"))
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


def paths_svg(
    path: str | os.PathLike,
    positions: np.ndarray,
    present: np.ndarray,
    sc,
    episode: int = 0,
    fps: float = 4.0,
) -> None:
    """An animated SVG (SMIL, plays in any browser) of one episode of a paths file: walls,
    each robot's final goal as a square of its colour, robots as discs that glide from cell to
    cell, a dark ring on a robot that waits, a robot that leaves the map fading out, and the
    step count."""
    from d2m2n.errors import D2M2NError
    from d2m2n.io import atomic_write_bytes

    if not 0 <= episode < len(positions):
        raise D2M2NError(f"episode {episode} is not in the paths file ({len(positions)} episodes)")
    if positions.shape[:2] != sc.starts.shape[:2]:
        raise D2M2NError("the paths file and the scenarios hold different episodes or robots")
    pos, here = positions[episode], present[episode]  # (R, T+1, 2), (R, T+1)
    grid = sc.grids[episode]
    h, w = grid.shape
    r, t1 = here.shape
    last = t1 - 1
    while (
        last > 0
        and (pos[:, last] == pos[:, last - 1]).all()
        and (here[:, last] == here[:, last - 1]).all()
    ):
        last -= 1  # drop the padding after the episode ended
    pos, here = pos[:, : last + 1], here[:, : last + 1]
    t1 = last + 1
    cell = max(6, min(24, 720 // max(h, w)))
    if pos.size == 0:
        raise D2M2NError("the paths file holds no robot")
    dur = f"{max(t1 - 1, 1) / fps:.3f}s"
    cmap = plt.get_cmap("tab20")
    colours = [matplotlib.colors.to_hex(cmap(i % 20)) for i in range(r)]
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w * cell}" height="{h * cell + 24}" '
        f'viewBox="0 0 {w * cell} {h * cell + 24}">',
        f'<rect width="{w * cell}" height="{h * cell}" fill="#ffffff"/>',
    ]
    rows, cols = np.nonzero(grid)
    out += [
        f'<rect x="{c * cell}" y="{rr * cell}" width="{cell}" height="{cell}" fill="#333"/>'
        for rr, c in zip(rows.tolist(), cols.tolist(), strict=True)
    ]
    for i in range(r):
        gr, gc = (int(x) for x in sc.goals[episode, i, -1])
        out.append(
            f'<rect x="{gc * cell + 2}" y="{gr * cell + 2}" width="{cell - 4}" height="{cell - 4}"'
            f' fill="none" stroke="{colours[i]}" stroke-width="2"/>'
        )

    def values(xs) -> str:
        return ";".join(str(x) for x in xs)

    anim = f'dur="{dur}" repeatCount="indefinite"'
    for i in range(r):
        cx = (pos[i, :, 1] * cell + cell // 2).tolist()
        cy = (pos[i, :, 0] * cell + cell // 2).tolist()
        wait = [0] + [
            int(
                here[i, t]
                and (pos[i, t] == pos[i, t - 1]).all()
                and (pos[i, t] != sc.goals[episode, i, -1]).any()
            )
            for t in range(1, t1)
        ]
        out.append(
            f'<circle cx="{cx[0]}" cy="{cy[0]}" r="{cell * 0.38:.1f}" fill="{colours[i]}" '
            f'stroke="#000" stroke-width="{max(1, cell // 8)}" stroke-opacity="0">'
            f'<animate attributeName="cx" values="{values(cx)}" {anim}/>'
            f'<animate attributeName="cy" values="{values(cy)}" {anim}/>'
            f'<animate attributeName="stroke-opacity" values="{values(wait)}" calcMode="discrete" '
            f"{anim}/>"
            f'<animate attributeName="opacity" values="{values(here[i].astype(int).tolist())}" '
            f'calcMode="discrete" {anim}/></circle>'
        )
    out.append(  # the episode's progress, left to right
        f'<rect x="0" y="{h * cell + 20}" width="0" height="4" fill="#1f77b4">'
        f'<animate attributeName="width" values="0;{w * cell}" {anim}/></rect>'
    )
    out.append(
        f'<text x="4" y="{h * cell + 15}" font-family="sans-serif" font-size="13">'
        f"{r} robots, {t1 - 1} steps; dark ring: waiting; square: final goal</text>"
    )
    out.append("</svg>")
    atomic_write_bytes(path, "\n".join(out).encode())


def plot_mapf(path: str | os.PathLike, result: dict) -> None:
    """The MAPF-benchmark sweep: CSR (solid) and SPL (dashed) against the team size, one panel
    per map."""
    maps = list(dict.fromkeys(p["map"] for p in result["points"]))
    fig, axes = plt.subplots(1, len(maps), figsize=(4 * len(maps), 3.8), dpi=110, squeeze=False)
    styles = dict(AGENT_STYLE) | {"expert-freeze": ("#999999", "x", "expert, freeze rule")}
    for ax, m in zip(axes[0], maps, strict=True):
        pts = sorted((p for p in result["points"] if p["map"] == m), key=lambda p: p["robots"])
        for agent in result["agents"]:
            have = [(p["robots"], p["agents"][agent]) for p in pts if agent in p["agents"]]
            if not have:
                continue
            c, marker, label = styles.get(agent, ("#333333", ".", agent))
            xs = [k for k, _ in have]
            ax.plot(xs, [a["csr"] for _, a in have], "-", color=c, marker=marker, label=label)
            ax.plot(xs, [a["spl"] for _, a in have], "--", color=c, marker=marker, alpha=0.6)
        ax.set_xscale("log", base=2)
        teams = sorted({p["robots"] for p in pts})
        ax.set_xticks(teams, [str(t) for t in teams])
        ax.set_ylim(0, 1.02)
        ax.set_title(m)
        ax.set_xlabel("robots")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("CSR (solid), SPL (dashed)")
    axes[0, -1].legend(fontsize=7, loc="lower left")
    fig.suptitle("MAPF benchmark, 32x32, collisions blocked, PIBT among robots in range 8")
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
