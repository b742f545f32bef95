"""Pictures of maps and episodes: a map with its paths, the episode GIF with the robots' beliefs, the
animated SVG of a paths file (never trains, never simulates)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from d2m2n.configs.evaluate import RenderConfig  # noqa: E402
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
    from PIL import ImageDraw

    base = _map_image(grid, cell)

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


def _map_image(grid: np.ndarray, cell: int):
    """The map as an image: walls dark, free cells white, a light grid between cells."""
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
    return base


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
    pos, here = _unpadded(positions[episode], present[episode])  # (R, T+1, 2), (R, T+1)
    grid = sc.grids[episode]
    h, w = grid.shape
    r, t1 = here.shape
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

    anim = f'dur="{dur}" repeatCount="indefinite"'
    goals = sc.goals[episode, :, -1]  # (R, 2)
    out += [_robot(pos[i], here[i], goals[i], colours[i], cell, anim) for i in range(r)]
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


def _unpadded(pos: np.ndarray, here: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One episode's positions ``(R, T+1, 2)`` and presence ``(R, T+1)`` without the padding a
    paths file repeats after the episode ended."""
    last = here.shape[1] - 1
    while (
        last > 0
        and (pos[:, last] == pos[:, last - 1]).all()
        and (here[:, last] == here[:, last - 1]).all()
    ):
        last -= 1
    return pos[:, : last + 1], here[:, : last + 1]


def _robot(pos: np.ndarray, here: np.ndarray, goal: np.ndarray, colour: str, cell: int, anim: str):
    """One robot of the SVG: a disc gliding along ``pos`` ``(T+1, 2)``, ringed while it waits off
    its goal, fading out when it leaves the map."""

    def values(xs) -> str:
        return ";".join(str(x) for x in xs)

    cx = (pos[:, 1] * cell + cell // 2).tolist()
    cy = (pos[:, 0] * cell + cell // 2).tolist()
    wait = [0] + [
        int(here[t] and (pos[t] == pos[t - 1]).all() and (pos[t] != goal).any())
        for t in range(1, len(pos))
    ]
    return (
        f'<circle cx="{cx[0]}" cy="{cy[0]}" r="{cell * 0.38:.1f}" fill="{colour}" '
        f'stroke="#000" stroke-width="{max(1, cell // 8)}" stroke-opacity="0">'
        f'<animate attributeName="cx" values="{values(cx)}" {anim}/>'
        f'<animate attributeName="cy" values="{values(cy)}" {anim}/>'
        f'<animate attributeName="stroke-opacity" values="{values(wait)}" calcMode="discrete" '
        f"{anim}/>"
        f'<animate attributeName="opacity" values="{values(here.astype(int).tolist())}" '
        f'calcMode="discrete" {anim}/></circle>'
    )


def command(scenarios: Path, cfg: RenderConfig, out: Path) -> str:
    """``d2m2n render``: episode ``cfg.episode`` of ``cfg.paths`` on ``scenarios`` into ``out``."""
    from d2m2n.world.paths import load_paths
    from d2m2n.world.scenarios import load_scenarios

    pos, present, _ = load_paths(Path(cfg.paths))
    paths_svg(out, pos, present, load_scenarios(scenarios), cfg.episode, cfg.fps)
    return f"wrote {out}"
