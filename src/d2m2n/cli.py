"""The ``d2m2n`` command: parses options, calls library functions, prints.

Every user mistake ends as one line ``d2m2n: error: …`` on stderr and exit code 2.
"""

from __future__ import annotations

import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from d2m2n.errors import D2M2NError

app = typer.Typer(
    name="d2m2n",
    help="D2M2N: memory-enabled decentralized multi-robot mapping and navigation.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
bench_app = typer.Typer(help="Benchmarks: ours against a reference, measured in the same run.")
app.add_typer(bench_app, name="bench")
train_app = typer.Typer(help="Train a model; checkpoints are safetensors plus a JSON card.")
app.add_typer(train_app, name="train")
experiment_app = typer.Typer(
    help="The paper's experiments, one command each: results file + table."
)
app.add_typer(experiment_app, name="experiment")


class Generator(StrEnum):
    simple = "simple"
    complex = "complex"
    movingai = "movingai"


class Dataset(StrEnum):
    simple = "simple"
    complex = "complex"


class Rule(StrEnum):
    simple = "simple"
    complex = "complex"
    any = "any"


def _write_json(path: Path | None, obj: dict) -> None:
    from d2m2n.io import atomic_write_json

    if path is not None:
        atomic_write_json(path, obj)


def _fmt_dist(d: dict) -> str:
    return (
        f"mean {d['mean']:.3f}  min {d['min']:.3f}  p50 {d['p50']:.3f}  p90 {d['p90']:.3f}  "
        f"p99 {d['p99']:.3f}  max {d['max']:.3f}"
    )


def _print_stats(st: dict) -> None:
    typer.echo(f"episodes {st['episodes']}, legs {st['legs']}")
    typer.echo(
        f"  occupancy{' (interior)' if not st['occupancy_counts_border'] else ''}: "
        f"{_fmt_dist(st['occupancy'])}"
    )
    typer.echo(f"  leg BFS length:        {_fmt_dist(st['leg_length'])}")
    typer.echo(f"  detour ratio L/manh:   {_fmt_dist(st['detour_ratio'])}")
    typer.echo(
        f"  largest distance to a goal (VIN K must cover it): "
        f"{_fmt_dist(st['largest_distance_to_goal'])}"
    )
    typer.echo(f"  rules satisfied by every leg: {st['rules_checked']}")


def load_any_scenarios(path: Path, crop: int | None, episodes: int, seed: int, scen: Path | None):
    """A scenario .npz, or a MovingAI .map (cropped into windows, or whole with a .scen)."""
    from d2m2n.maps.movingai import crop_scenarios, read_map, read_scen, scen_scenarios
    from d2m2n.maps.scenarios import load_scenarios, validate

    if path.suffix.lower() == ".map":
        grid = read_map(path)
        if crop is not None:
            return crop_scenarios(grid, crop, episodes, seed=seed, source=path.name)
        scen = scen if scen is not None else path.with_suffix(path.suffix + ".scen")
        if not scen.is_file():
            raise D2M2NError(f"{path}: give --crop N, or a .scen file (looked for {scen})")
        sc = scen_scenarios(grid, read_scen(scen), source=path.name)
        validate(sc, str(scen))
        return sc
    return load_scenarios(path)


@app.command()
def generate(
    dataset: Annotated[
        Generator,
        typer.Argument(
            help="Map generator: simple (tetrominoes), complex (floorplans), movingai (crops of --map)."
        ),
    ],
    out: Annotated[Path, typer.Option(help="Scenario file to write (.npz).")],
    size: Annotated[int, typer.Option(help="Map side length (12, 16, 20, 24 in the paper).")] = 16,
    episodes: Annotated[int, typer.Option(help="Number of episodes (maps).")] = 1000,
    robots: Annotated[int, typer.Option(help="Robots per episode (distinct starts).")] = 1,
    goals: Annotated[int, typer.Option(help="Goals per robot, visited in order.")] = 1,
    seed: Annotated[
        int, typer.Option(help="Seed of the numpy Generator: same seed, same file.")
    ] = 0,
    stats: Annotated[
        bool,
        typer.Option(
            "--stats",
            help="Print occupancy, path-length, detour-ratio and largest-distance distributions.",
        ),
    ] = False,
    map_file: Annotated[
        Path | None, typer.Option("--map", help="MovingAI .map file (for movingai).")
    ] = None,
    rule: Annotated[
        Rule,
        typer.Option(
            help="Pair rule for movingai crops: simple (<1.5x Manhattan), complex (>=2x), any."
        ),
    ] = Rule.any,
    no_corner_cutting: Annotated[
        bool,
        typer.Option(
            "--no-corner-cutting", help="Forbid diagonal moves past an occupied orthogonal cell."
        ),
    ] = False,
) -> None:
    """Generate a scenario file: maps, starts and goal chains obeying the dataset's rule."""
    from d2m2n.maps.movingai import crop_scenarios, read_map
    from d2m2n.maps.scenarios import generate_scenarios, save_scenarios, scenario_stats

    cc = not no_corner_cutting
    if dataset is Generator.movingai:
        if map_file is None:
            raise D2M2NError("movingai needs --map FILE.map")
        sc = crop_scenarios(
            read_map(map_file),
            size,
            episodes,
            seed,
            robots,
            goals,
            rule.value,
            source=map_file.name,
        )
    else:
        sc = generate_scenarios(dataset.value, size, episodes, robots, goals, seed, cc)
    save_scenarios(out, sc)
    typer.echo(
        f"wrote {out}: {sc.episodes} episodes, {sc.robots} robot(s), "
        f"{sc.goals_per_robot} goal(s), {size}x{size}"
    )
    if stats:
        _print_stats(scenario_stats(sc, cc))


@app.command()
def labels(
    dataset: Annotated[Dataset, typer.Argument(help="simple or complex.")],
    out: Annotated[Path, typer.Option(help="Folder: writes train.npz and test.npz there.")],
    size: Annotated[int, typer.Option(help="Map side length.")] = 16,
    states: Annotated[
        int, typer.Option(help="Labelled states to generate (train + test).")
    ] = 1_500_000,
    seed: Annotated[int, typer.Option(help="Seed of the numpy Generator.")] = 0,
    goals_per_map: Annotated[int, typer.Option(help="Goals labelled per map.")] = 2,
    test_fraction: Annotated[
        float, typer.Option(help="Share of maps held out for test (5:1 = 1/6).")
    ] = 1 / 6,
) -> None:
    """Dense expert-label dataset: every free cell of each (map, goal), train/test split by map."""
    from d2m2n.maps.labels import make_labels, save_labels

    train, test = make_labels(
        dataset.value, size, states, seed, test_fraction, goals_per_map, progress=True
    )
    save_labels(out / "train.npz", train)
    save_labels(out / "test.npz", test)
    typer.echo(
        f"wrote {out}/train.npz ({train.states} states, {len(train.grids)} maps) and "
        f"{out}/test.npz ({test.states} states, {len(test.grids)} maps)"
    )


MEMORY_OPTION = typer.Option(
    help="d2m2n, d2m2n-own: memory-module checkpoint, 'default' for the shipped one (H=32), "
    "'max' for the shipped one with the max aggregator (no drift; NOTES.md, session 4), or "
    "'max128' for the max-aggregator memory at H=128 (the strongest; NOTES.md, session 7)."
)


@app.command()
def evaluate(
    scenarios: Annotated[
        Path, typer.Option(help="Scenario .npz, or a MovingAI .map (with --crop N, or a .scen).")
    ],
    agent: Annotated[
        str,
        typer.Option(
            help="Agent to roll out: expert (BFS on the true map), vin (the VIN planner; with "
            "--full-observability), d2m2n (memory + VIN, decentralized), d2m2n-own (the same, "
            "each robot also planning on its own map of what it saw), magat (the MAGAT baseline; "
            "also with --full-observability) and oracle (exact shared beliefs + BFS), in the "
            "multi-robot simulator."
        ),
    ] = "expert",
    full_observability: Annotated[
        bool,
        typer.Option(
            "--full-observability",
            help="Every robot sees the whole map (the single-robot table E2).",
        ),
    ] = False,
    fov: Annotated[int, typer.Option(help="Receptive field F = 2Z+1 (odd).")] = 7,
    comm_range: Annotated[int, typer.Option(help="Manhattan communication range c.")] = 8,
    noise: Annotated[
        float, typer.Option(help="Per-step flip probability of each observed cell, in [0, 1].")
    ] = 0.0,
    checkpoint: Annotated[
        str,
        typer.Option(
            help="Planner checkpoint (VIN for vin and d2m2n, MAGAT for magat), or 'default' for "
            "the shipped one."
        ),
    ] = "default",
    memory: Annotated[str, MEMORY_OPTION] = "default",
    belief: Annotated[
        str | None,
        typer.Option(
            help="d2m2n, d2m2n-own: the VIN reads the decoded probabilities (prob) or the "
            "thresholded belief (threshold, the default); exact is a diagnostic: the VIN on the "
            "Oracle's exact shared belief."
        ),
    ] = None,
    repair: Annotated[
        bool,
        typer.Option(
            help="d2m2n, d2m2n-own: when the belief cuts the goal off, plan on the more "
            "confident decoded walls only, until a path opens (--no-repair: plan on it as it is)."
        ),
    ] = True,
    recent: Annotated[
        int | None,
        typer.Option(
            help="d2m2n: steps of its own readings a robot plans on beside its decoded memory "
            "(1: what it sees now; default 16, a short rolling buffer; d2m2n-own keeps all).",
            min=1,
        ),
    ] = None,
    sample: Annotated[
        bool,
        typer.Option("--sample", help="magat: draw actions from the softmax (default: argmax)."),
    ] = False,
    seed: Annotated[int, typer.Option(help="Seed for noise and sampling.")] = 0,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Write the metrics here (JSON).")
    ] = None,
    crop: Annotated[
        int | None, typer.Option(help="For a .map: cut random windows of this side.")
    ] = None,
    episodes: Annotated[int, typer.Option(help="For a .map with --crop: how many windows.")] = 200,
    scen: Annotated[
        Path | None, typer.Option(help="For a .map without --crop: its .scen file.")
    ] = None,
    no_corner_cutting: Annotated[
        bool,
        typer.Option(
            "--no-corner-cutting", help="Forbid diagonal moves past an occupied orthogonal cell."
        ),
    ] = False,
    dataset: Annotated[
        Dataset | None,
        typer.Option(
            help="Which shipped checkpoint --checkpoint default means where the file does not say "
            "(MovingAI maps, your own files)."
        ),
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    collisions: Annotated[
        str,
        typer.Option(help="ignore (robots may share cells, as in the paper) or block (wait)."),
    ] = "ignore",
) -> None:
    """Roll an agent out on scenarios and report ASA, SPL and success rate."""
    from d2m2n.agents import AGENTS
    from d2m2n.evaluation import evaluate as run
    from d2m2n.sim import WorldConfig

    if agent not in AGENTS:
        raise D2M2NError(f"unknown agent {agent!r}; choose one of {', '.join(AGENTS)}")
    WorldConfig(fov, comm_range, noise, collisions).check()  # before reading a large file
    if belief not in (None, "prob", "threshold", "exact"):
        raise D2M2NError(f"unknown belief {belief!r}; choose prob, threshold or exact")
    sc = load_any_scenarios(scenarios, crop, episodes, seed, scen)
    res = run(
        sc,
        agent,
        full_observability,
        fov,
        comm_range,
        noise,
        seed,
        not no_corner_cutting,
        checkpoint,
        dataset.value if dataset else None,
        device,
        collisions,
        memory,
        belief,
        sample,
        repair,
        recent,
    )
    res["scenarios"] = str(scenarios)
    _write_json(json_out, res)
    typer.echo(
        f"{agent}: asa {res['asa']:.4f}  spl {res['spl']:.4f}  success {res['success_rate']:.4f}  "
        f"({res['episodes']} episodes x {res['robots']} robots, {res['decisions']} decisions, "
        f"{res['wall_seconds']:.2f}s)"
    )


@train_app.command("vin")
def train_vin_cmd(
    dataset: Annotated[
        Dataset, typer.Option(help="Training maps: simple or complex.")
    ] = Dataset.complex,
    size: Annotated[int, typer.Option(help="Map side length.")] = 16,
    out: Annotated[
        Path, typer.Option(help="Folder for vin.safetensors, its card and history.json.")
    ] = Path("runs/vin"),
    preset: Annotated[
        str,
        typer.Option(
            help="project (dense set-valued loss, D4, VI init) or paper (one state per sample, RMSprop, 30 epochs)."
        ),
    ] = "project",
    states: Annotated[
        int, typer.Option(help="Labelled states to generate (train + test, 5:1 by map).")
    ] = 1_500_000,
    epochs: Annotated[
        int | None, typer.Option(help="Epochs (default: 12 project, 30 paper).")
    ] = None,
    lr: Annotated[
        float | None, typer.Option(help="Learning rate (default: 0.01 project, 0.002 paper).")
    ] = None,
    k: Annotated[
        int | None,
        typer.Option(help="Value-iteration steps (default: longest BFS distance in the data + 4)."),
    ] = None,
    no_vi_init: Annotated[
        bool,
        typer.Option(
            "--no-vi-init", help="Random initialisation instead of exact value iteration."
        ),
    ] = False,
    no_augment: Annotated[
        bool, typer.Option("--no-augment", help="No D4 rotation/reflection augmentation.")
    ] = False,
    seed: Annotated[int, typer.Option(help="Seed of data and initialisation.")] = 0,
    time_budget: Annotated[
        float | None, typer.Option(help="Stop after this many training seconds.")
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    mix_simple: Annotated[
        float,
        typer.Option(help="Add SIMPLE-map states, as a share of --states (scattered obstacles)."),
    ] = 0.0,
    quick: Annotated[
        bool, typer.Option("--quick", help="Tiny run (60K states, 2 epochs) to check the pipeline.")
    ] = False,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue the interrupted run in --out from its last epoch (out/state.pt; same "
            "options).",
        ),
    ] = False,
) -> None:
    """Train the VIN planner on expert labels of generated maps.

    Multi-process: ``torchrun --nproc_per_node=N -m d2m2n train vin ...`` (gloo on CPU, nccl
    on CUDA) splits every batch over the processes; rank 0 writes.
    """
    from d2m2n.train.vin import TrainVINConfig, train_vin

    cfg = TrainVINConfig(
        dataset=dataset.value,
        size=size,
        preset=preset,
        states=60_000 if quick else states,
        seed=seed,
        epochs=2 if quick and epochs is None else epochs,
        lr=lr,
        k=k,
        vi_init=False if no_vi_init else None,
        augment=False if no_augment else None,
        time_budget=time_budget,
        device=device,
        mix_simple=mix_simple,
    )
    res = train_vin(cfg, out=out, resume=resume)
    if not res.card:  # not rank 0 of a torchrun job
        return
    m = res.card["metrics"]
    typer.echo(
        f"wrote {out / 'vin.safetensors'}: val ASA {m['val_asa']:.4f}, test ASA "
        f"{m['test_asa']:.4f} on {m['test_states']} held-out states "
        f"({m['train_seconds']:.0f}s training, K={res.card['config']['k']})"
    )


@train_app.command("mm")
def train_mm_cmd(
    size: Annotated[int, typer.Option(help="Map side length (COMPLEX maps).")] = 16,
    h: Annotated[
        int, typer.Option("--H", help="Embedding size H (16, 32, 64, 128 in the paper).")
    ] = 32,
    kind: Annotated[str, typer.Option(help="Encoder/decoder kind: mlp or conv.")] = "mlp",
    out: Annotated[
        Path, typer.Option(help="Folder for mm.safetensors, its card and history.json.")
    ] = Path("runs/mm"),
    steps: Annotated[int, typer.Option(help="Optimizer steps.")] = 6000,
    unroll: Annotated[
        int, typer.Option(help="Longest unrolled training sequence (0: pairs only, as the paper).")
    ] = 0,
    teams: Annotated[
        int,
        typer.Option(
            help="Simulated teams trained beside the pairs every step: memories carried across "
            "steps, observations and neighbours' messages folded in as in an episode, decodes "
            "supervised by the exact belief (0: pairs only)."
        ),
    ] = 64,
    robots: Annotated[int, typer.Option(help="Largest team size of the simulated teams.")] = 6,
    hidden: Annotated[int, typer.Option(help="Hidden width of the mlp encoder/decoder.")] = 512,
    agg_hidden: Annotated[int, typer.Option(help="Hidden width of the aggregator.")] = 256,
    blocks: Annotated[
        int,
        typer.Option(
            help="conv kind: residual blocks per resolution in the encoder and decoder "
            "(0: the plain conv autoencoder)."
        ),
    ] = 0,
    batch: Annotated[int, typer.Option(help="Pair examples per step.")] = 128,
    separate_aggregators: Annotated[
        bool,
        typer.Option(
            "--separate-aggregators",
            help="Observation and message aggregators with their own weights (default: shared).",
        ),
    ] = False,
    aggregator: Annotated[
        str,
        typer.Option(
            help="mlp: the paper's learned aggregator; max: element-wise maximum of the "
            "embeddings (OR's algebra: order-free, idempotent, no drift)."
        ),
    ] = "mlp",
    seed: Annotated[int, typer.Option(help="Seed of maps, views and initialisation.")] = 0,
    time_budget: Annotated[
        float | None, typer.Option(help="Stop after this many training seconds.")
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    quick: Annotated[
        bool, typer.Option("--quick", help="Tiny run (500 maps, 40 steps) to check the pipeline.")
    ] = False,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue the interrupted run in --out from its last validation (out/state.pt; "
            "same options); ends with the weights of an uninterrupted run.",
        ),
    ] = False,
) -> None:
    """Train the Memory Maintenance module (encoder, decoder, aggregator) on OR-ed views.

    Multi-process: ``torchrun --nproc_per_node=N -m d2m2n train mm ...``; rank 0 writes.
    """
    from d2m2n.models.memory import AGGREGATORS, KINDS
    from d2m2n.train.memory import TrainMMConfig, train_mm

    if kind not in KINDS:
        raise D2M2NError(f"unknown memory kind {kind!r}; choose one of {', '.join(KINDS)}")
    if aggregator not in AGGREGATORS:
        raise D2M2NError(
            f"unknown aggregator {aggregator!r}; choose one of {', '.join(AGGREGATORS)}"
        )
    if blocks < 0 or (blocks and kind != "conv"):
        raise D2M2NError(f"--blocks must be >= 0 and needs --kind conv, got {blocks} ({kind})")
    if batch < 1:
        raise D2M2NError(f"--batch must be >= 1, got {batch}")
    cfg = TrainMMConfig(
        size=size,
        h=h,
        kind=kind,
        steps=40 if quick else steps,
        maps=500 if quick else 20_000,
        unroll=unroll,
        teams=teams,
        robots=robots,
        hidden=hidden,
        agg_hidden=agg_hidden,
        blocks=blocks,
        batch=batch,
        separate_aggregators=separate_aggregators,
        aggregator=aggregator,
        seed=seed,
        time_budget=time_budget,
        device=device,
    )
    res = train_mm(cfg, out=out, resume=resume)
    if not res.card:  # not rank 0 of a torchrun job
        return
    m = res.card["metrics"]
    typer.echo(
        f"wrote {out / 'mm.safetensors'}: held-out pair accuracy {m['val_accuracy']:.4f}, "
        f"obstacle IoU {m['val_iou']:.3f} ({m['train_seconds']:.0f}s training)"
    )


@train_app.command("d2m2n")
def train_d2m2n_cmd(
    out: Annotated[
        Path, typer.Option(help="Folder for vin.safetensors, mm.safetensors, cards, history.json.")
    ] = Path("runs/d2m2n"),
    size: Annotated[int, typer.Option(help="Map side length (COMPLEX maps).")] = 16,
    checkpoint: Annotated[
        str, typer.Option(help="VIN to start from, or 'default' for the shipped one.")
    ] = "default",
    memory: Annotated[
        str, typer.Option(help="Memory module to start from, or 'default' for the shipped one.")
    ] = "default",
    steps: Annotated[int, typer.Option(help="Optimizer steps.")] = 1500,
    lr: Annotated[float, typer.Option(help="Adam learning rate (cosine schedule).")] = 1e-4,
    memory_weight: Annotated[
        float, typer.Option(help="Weight of the belief loss beside the planning loss.")
    ] = 1.0,
    vin_lr_scale: Annotated[
        float,
        typer.Option(help="VIN learning rate as a multiple of --lr (0: freeze the planner)."),
    ] = 1.0,
    labels: Annotated[
        str,
        typer.Option(
            help="Planning labels: true (BFS on the true map, SPEC §5) or belief (BFS on each "
            "robot's exact shared belief: imitate the Oracle)."
        ),
    ] = "true",
    eval_every: Annotated[
        int, typer.Option(help="Validate (D2M2N SPL on held-out teams) every this many steps.")
    ] = 250,
    seed: Annotated[int, typer.Option(help="Seed of maps, walks and noise.")] = 0,
    time_budget: Annotated[
        float | None, typer.Option(help="Stop after this many training seconds.")
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    quick: Annotated[
        bool,
        typer.Option(
            "--quick", help="Tiny run (300 maps, 20 steps, 8 teams) to check the pipeline."
        ),
    ] = False,
) -> None:
    """Fine-tune the memory and the VIN jointly, end to end, on simulated multi-robot teams."""
    from d2m2n.train.d2m2n import TrainD2M2NConfig, train_d2m2n

    if labels not in ("true", "belief"):
        raise D2M2NError(f"--labels must be true or belief, got {labels!r}")
    if steps < 1 or lr <= 0 or eval_every < 1 or vin_lr_scale < 0 or memory_weight < 0:
        raise D2M2NError(
            "--steps and --eval-every must be >= 1, --lr positive, --vin-lr-scale and "
            "--memory-weight >= 0"
        )
    cfg = TrainD2M2NConfig(
        size=size,
        checkpoint=checkpoint,
        memory=memory,
        steps=20 if quick else steps,
        maps=300 if quick else 5_000,
        teams=8 if quick else 32,
        val_episodes=10 if quick else 100,
        eval_every=10 if quick else eval_every,
        lr=lr,
        memory_weight=memory_weight,
        vin_lr_scale=vin_lr_scale,
        labels=labels,
        seed=seed,
        time_budget=time_budget,
        device=device,
    )
    res = train_d2m2n(cfg, out=out)
    typer.echo(
        f"wrote {out / 'vin.safetensors'} and {out / 'mm.safetensors'}: validation SPL "
        f"{res.card['metrics']['start_spl']:.4f} (separate) -> "
        f"{res.card['metrics']['best_spl']:.4f} (end to end)"
    )


@train_app.command("magat")
def train_magat_cmd(
    setting: Annotated[
        str,
        typer.Option(
            help="multi: ego field-of-view windows in the multi-robot simulator (E3-E5); full: one "
            "robot seeing the whole map (E2)."
        ),
    ] = "multi",
    dataset: Annotated[Dataset, typer.Option(help="Map generator of the training tasks.")] = (
        Dataset.complex
    ),
    size: Annotated[int, typer.Option(help="Map side length.")] = 16,
    fov: Annotated[int, typer.Option(help="multi: field of view F = 2Z+1 (one model per F).")] = 7,
    variant: Annotated[
        str, typer.Option(help="F-128 (1 head, default), F-32-P4 or B-32-P4 (4 heads).")
    ] = "F-128",
    out: Annotated[
        Path, typer.Option(help="Folder for magat.safetensors, its card and history.json.")
    ] = Path("runs/magat"),
    steps: Annotated[int, typer.Option(help="Optimizer steps (batches of 64 team snapshots).")] = (
        12_000
    ),
    dagger_every: Annotated[
        int,
        typer.Option(
            help="Optimizer steps between on-policy collection rounds (states relabelled by BFS)."
        ),
    ] = 400,
    robots: Annotated[int, typer.Option(help="multi: largest team (teams of 1..robots).")] = 6,
    lr: Annotated[float, typer.Option(help="Adam learning rate (cosine schedule).")] = 1e-3,
    seed: Annotated[int, typer.Option(help="Seed of maps, tasks and initialisation.")] = 0,
    time_budget: Annotated[
        float | None,
        typer.Option(help="Stop after this many seconds of training and collection."),
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    quick: Annotated[
        bool,
        typer.Option("--quick", help="Tiny run (300 maps, 60 steps) to check the pipeline."),
    ] = False,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue the interrupted run in --out from its last validation (out/state.pt; "
            "same options; the snapshot buffer is re-collected).",
        ),
    ] = False,
) -> None:
    """Train the MAGAT baseline by imitation of BFS with on-policy relabelling (DAgger).

    Multi-process: ``torchrun --nproc_per_node=N -m d2m2n train magat ...``; each process
    collects its own rounds and trains its share of every batch; rank 0 writes.
    """
    from d2m2n.train.magat import TrainMAGATConfig, train_magat

    cfg = TrainMAGATConfig(
        setting=setting,
        dataset=dataset.value,
        size=size,
        fov=fov,
        variant=variant,
        robots=robots,
        steps=60 if quick else steps,
        dagger_every=30 if quick else dagger_every,
        eval_every=30 if quick else 1_000,
        val_episodes=20 if quick else 200,
        episodes_per_round=60 if quick else 600,
        maps=300 if quick else 20_000,
        lr=lr,
        seed=seed,
        time_budget=time_budget,
        device=device,
    )
    from d2m2n.models.magat import VARIANTS

    if variant not in VARIANTS:
        raise D2M2NError(f"unknown MAGAT variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    cfg.check()
    res = train_magat(cfg, out=out, resume=resume)
    if not res.card:  # not rank 0 of a torchrun job
        return
    m = res.card["metrics"]
    typer.echo(
        f"wrote {out / 'magat.safetensors'} ({cfg.variant}, {m['parameters']} parameters): "
        f"validation success {m['val_success_rate']:.3f}, SPL {m['val_spl']:.3f} "
        f"({m['train_seconds']:.0f}s, {m['steps']} steps, {m['snapshots_seen']} snapshots)"
    )


@app.command("evaluate-memory")
def evaluate_memory_cmd(
    maps: Annotated[Path, typer.Option(help="Scenario .npz whose grids are the (held-out) maps.")],
    checkpoint: Annotated[
        str,
        typer.Option(
            help="Memory checkpoint path, 'default' for the shipped one, 'max' / 'max128' for "
            "the shipped ones with the max aggregator (H=32 / H=128)."
        ),
    ] = "default",
    seed: Annotated[int, typer.Option(help="Seed of the walks and views.")] = 0,
    fov: Annotated[int, typer.Option(help="Field of view of the walks (odd).")] = 7,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Write the metrics here (JSON).")
    ] = None,
) -> None:
    """Reconstruction of OR-ed views (accuracy, obstacle IoU) and the drift curve over 100 steps."""
    from d2m2n.checkpoints import load_memory
    from d2m2n.maps.scenarios import load_scenarios
    from d2m2n.memory_eval import evaluate_memory
    from d2m2n.sim import WorldConfig

    WorldConfig(fov=fov).check()
    sc = load_scenarios(maps)
    if sc.grids.shape[1] != sc.grids.shape[2]:
        raise D2M2NError(f"{maps}: the memory needs square maps, got {sc.grids.shape[1:]}")
    model, _, path = load_memory(checkpoint, sc.grids.shape[1])
    res = evaluate_memory(model, sc.grids, seed=seed, fov=fov)
    res["checkpoint"] = str(path)
    _write_json(json_out, res)
    drift = ", ".join(
        f"{d['aggregations']}: {d['accuracy']:.3f}/{d['iou']:.2f}" for d in res["drift"]
    )
    typer.echo(
        f"memory: pair accuracy {res['accuracy']:.4f}, IoU {res['iou']:.3f} "
        f"({res['pairs']} pairs; all-free guess {res['all_free_accuracy']:.3f}); "
        f"drift acc/IoU after n aggregations: {drift}"
    )
    last = res["drift"][-1]
    typer.echo(
        f"after {last['aggregations']} aggregations, per walk: {last['obstacles_seen']:.1f} "
        f"obstacles seen, {last['missed_obstacles']:.1f} of them lost, "
        f"{last['phantoms_looked']:.1f} phantom obstacles on cells looked at, "
        f"{last['phantoms_unlooked']:.1f} on cells never looked at"
    )


@bench_app.command("expert")
def bench_expert(
    quick: Annotated[bool, typer.Option("--quick", help="500 maps instead of 4000.")] = False,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Write the result here (JSON).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the maps.")] = 0,
) -> None:
    """Batched BFS expert labels vs scipy.sparse.csgraph BFS per map, same maps, same run."""
    from d2m2n.bench.expert import bench_expert as run

    res = run(quick=quick, seed=seed)
    _write_json(json_out, res)
    typer.echo(
        f"bench expert: ours {res['ours'] / 1e6:.2f} M {res['unit']}, reference "
        f"{res['reference'] / 1e6:.3f} M {res['unit']}, ratio {res['ratio']:.1f}x "
        f"({res['pairs']} pairs, outputs agree: {res['agree']})"
    )


@bench_app.command("sim")
def bench_sim_cmd(
    quick: Annotated[bool, typer.Option("--quick", help="40 episodes instead of 200.")] = False,
    agent: Annotated[
        str,
        typer.Option(help="Multi-robot agent to simulate: d2m2n (SPEC §8), oracle or expert."),
    ] = "d2m2n",
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Write the result here (JSON).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of scenarios and noise.")] = 0,
    repeat: Annotated[
        int,
        typer.Option(
            help="Rounds of both loops, run alternately; the medians are reported (a shared "
            "machine's speed drifts from run to run)."
        ),
    ] = 1,
) -> None:
    """Batched multi-robot simulator vs the plain per-robot reference loop, same run."""
    from d2m2n.bench.sim import bench_sim

    res = bench_sim(quick=quick, agent=agent, seed=seed, repeat=repeat)
    _write_json(json_out, res)
    spread = (
        f", {min(res['ratios']):.1f}-{max(res['ratios']):.1f}x over {repeat} rounds"
        if repeat > 1
        else ""
    )
    typer.echo(
        f"bench sim ({agent}): ours {res['ours']:.0f} {res['unit']}, reference "
        f"{res['reference']:.0f} {res['unit']}, ratio {res['ratio']:.1f}x{spread} "
        f"(identical outcomes: {res['identical_outcomes']})"
    )


@bench_app.command("train")
def bench_train_cmd(
    quick: Annotated[
        bool, typer.Option("--quick", help="3-minute budget per recipe instead of 30.")
    ] = False,
    budget: Annotated[
        float | None, typer.Option(help="Budget per recipe in minutes (overrides --quick).")
    ] = None,
    json_out: Annotated[
        Path | None,
        typer.Option("--json", help="Write the result and both learning curves here (JSON)."),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of data and initialisation.")] = 0,
) -> None:
    """VIN training: project recipe vs the paper's, same data, same wall-clock budget."""
    from d2m2n.bench.train import bench_train

    res = bench_train(quick=quick, budget_minutes=budget, seed=seed)
    _write_json(json_out, res)
    t93 = {
        k: (f"{v:.0f}s" if v is not None else "not within budget")
        for k, v in res["time_to_paper_93"].items()
    }
    reached = "reached it at" if res["project_reached_it"] else "did not reach it; credited"
    typer.echo(
        f"bench train: paper recipe best held-out ASA {res['paper_recipe_best_asa']:.4f} at "
        f"{res['reference']:.0f}s; project recipe {reached} {res['ours']:.0f}s; "
        f"ratio {res['ratio']:.1f}x; "
        f"time to 93%: project {t93['project']}, paper {t93['paper']}"
    )


@experiment_app.command("e1")
def experiment_e1(
    out: Annotated[
        Path, typer.Option(help="Folder for e1.json, e1.md, e1-drift.png and the trained models.")
    ] = Path("runs/e1"),
    budget: Annotated[
        float, typer.Option(help="Training seconds per size x H cell (a rerun reuses models).")
    ] = 300.0,
    sizes: Annotated[
        str, typer.Option(help="Comma-separated map sizes of the table.")
    ] = "12,16,20,24",
    hs: Annotated[str, typer.Option("--hs", help="Comma-separated embedding sizes H.")] = (
        "16,32,64,128"
    ),
    maps: Annotated[int, typer.Option(help="Held-out maps per size.")] = 500,
    train_maps: Annotated[int, typer.Option(help="Training maps per cell.")] = 20_000,
    quick: Annotated[
        bool,
        typer.Option("--quick", help="Evaluate the shipped 16x16 H=32 memory only; no training."),
    ] = False,
) -> None:
    """E1: memory reconstruction per size x H (paper Table "mm_res") and the drift curve."""
    from d2m2n.experiments.e1 import run_e1

    def ints(text: str, what: str) -> tuple[int, ...]:
        try:
            vals = tuple(int(x) for x in text.split(",") if x.strip())
        except ValueError:
            raise D2M2NError(f"{what} must be comma-separated integers, got {text!r}") from None
        if not vals or min(vals) < 4:
            raise D2M2NError(f"{what} must be integers >= 4, got {text!r}")
        return vals

    sz, hh = ints(sizes, "--sizes"), ints(hs, "--hs")
    if budget <= 0 or maps < 1 or train_maps < 10:
        raise D2M2NError("--budget must be positive, --maps >= 1 and --train-maps >= 10")
    run_e1(out, budget=budget, sizes=sz, hs=hh, quick=quick, maps=maps, train_maps=train_maps)
    typer.echo((out / "e1.md").read_text())
    typer.echo(f"wrote {out / 'e1.json'}, {out / 'e1.md'} and {out / 'e1-drift.png'}")


@experiment_app.command("e2")
def experiment_e2(
    out: Annotated[Path, typer.Option(help="Folder for e2.json and e2.md.")] = Path("runs/e2"),
    quick: Annotated[
        bool,
        typer.Option(
            "--quick",
            help="200 episodes per cell, shipped checkpoints only (no extra training seeds).",
        ),
    ] = False,
    maps: Annotated[
        Path | None,
        typer.Option(help="Folder of MovingAI .map files to evaluate crops of (16 and 24)."),
    ] = Path("data/movingai"),
    episodes: Annotated[
        int | None,
        typer.Option(help="Held-out episodes per cell (default 200 with --quick, else 1000)."),
    ] = None,
    states: Annotated[
        int | None,
        typer.Option(
            help="Held-out labelled states per cell for the ASA (default 20 000 quick, else "
            "200 000)."
        ),
    ] = None,
) -> None:
    """E2: the VIN and MAGAT alone under full observability (paper Table "vin_res"), ours beside
    the paper's."""
    from d2m2n.experiments.e2 import run_e2

    if (episodes is not None and episodes < 1) or (states is not None and states < 1):
        raise D2M2NError("--episodes and --states must be at least 1")
    maps_dir = maps if maps is not None and maps.is_dir() else None
    res = run_e2(out, quick=quick, maps_dir=maps_dir, episodes=episodes, states=states)
    typer.echo((out / "e2.md").read_text())
    missed = [f"{r['dataset']} {r['size']}" for r in res["rows"] if not r["meets_target"]]
    typer.echo(
        f"wrote {out / 'e2.json'} and {out / 'e2.md'}; below target: {', '.join(missed) or 'none'}"
    )


AGENTS_OPTION = typer.Option(
    help="Comma-separated agents to run (default: all); the other agents' results already in "
    "--out for the same --episodes are kept (e.g. after retraining one model)."
)


def _multi_cmd(
    name: str, out: Path, episodes: int, agents: str | None = None, memory: str = "default"
) -> None:
    from d2m2n.checkpoints import choose_memory
    from d2m2n.experiments import multi

    if episodes < 1:
        raise D2M2NError(f"--episodes must be >= 1, got {episodes}")
    memory = choose_memory(memory)  # a wrong --memory fails now, not after the first point
    chosen = [a.strip() for a in agents.split(",") if a.strip()] if agents else None
    run = getattr(multi, f"run_{name}")
    res = run(out, episodes=episodes, agents=chosen, models=multi.memory_models(memory))
    typer.echo(
        f"wrote {out / (name + '.json')} and {out / (name + '.png')} "
        f"(agents: {', '.join(res['agents'])})"
    )


@experiment_app.command("e3")
def experiment_e3(
    out: Annotated[Path, typer.Option(help="Folder for e3.json and e3.png.")] = Path("runs/e3"),
    episodes: Annotated[
        int, typer.Option(help="Episodes per point (held-out, freshly generated).")
    ] = 500,
    agents: Annotated[str | None, AGENTS_OPTION] = None,
    memory: Annotated[str, MEMORY_OPTION] = "default",
) -> None:
    """E3: SPL vs robots (1-6), communication range (4-14), field of view (5-15)."""
    _multi_cmd("e3", out, episodes, agents, memory)


@experiment_app.command("e4")
def experiment_e4(
    out: Annotated[Path, typer.Option(help="Folder for e4.json and e4.png.")] = Path("runs/e4"),
    episodes: Annotated[
        int, typer.Option(help="Episodes per point (held-out, freshly generated).")
    ] = 500,
    agents: Annotated[str | None, AGENTS_OPTION] = None,
    memory: Annotated[str, MEMORY_OPTION] = "default",
) -> None:
    """E4: SPL vs sensor noise p in {0, .005, .01, .02, .05}."""
    _multi_cmd("e4", out, episodes, agents, memory)


@experiment_app.command("e5")
def experiment_e5(
    out: Annotated[Path, typer.Option(help="Folder for e5.json and e5.png.")] = Path("runs/e5"),
    episodes: Annotated[int, typer.Option(help="Episodes (held-out, freshly generated).")] = 500,
    agents: Annotated[str | None, AGENTS_OPTION] = None,
    memory: Annotated[str, MEMORY_OPTION] = "default",
) -> None:
    """E5: five goals per robot, SPL of each goal index."""
    _multi_cmd("e5", out, episodes, agents, memory)


@experiment_app.command("e6")
def experiment_e6(
    out: Annotated[Path, typer.Option(help="Folder for e6.png and e6.json.")] = Path("runs/e6"),
    seed: Annotated[int, typer.Option(help="First scenario seed to try.")] = 0,
) -> None:
    """E6: the paper's qualitative example (fig_example) from a real D2M2N run."""
    from d2m2n.experiments.e6 import run_e6

    res = run_e6(out, seed=seed)
    typer.echo(
        f"wrote {out / 'e6.png'} ({res['panels']} panels: robot {res['robot']} at t={res['t']} "
        f"hearing robot {res['neighbour']}, {res['false_negatives']} FN / "
        f"{res['false_positives']} FP of {res['known_obstacles']} known obstacles) and "
        f"{out / 'e6.json'}"
    )


@experiment_app.command("e7")
def experiment_e7(
    out: Annotated[Path, typer.Option(help="Folder for e7.png and e7.json.")] = Path("runs/e7"),
    seed: Annotated[int, typer.Option(help="Seed of the samples (seed + size per panel).")] = (
        6_000_001
    ),
) -> None:
    """E7: SIMPLE and COMPLEX samples at 12/16/20/24 with start and goal (paper fig_2dataset)."""
    from d2m2n.experiments.e7 import run_e7

    res = run_e7(out, seed=seed)
    typer.echo(f"wrote {out / 'e7.png'} ({res['panels']} panels) and {out / 'e7.json'}")


@app.command()
def reproduce(
    out: Annotated[
        Path, typer.Option(help="Folder for every results file, figure and report.md.")
    ] = (Path("runs/reproduce")),
    quick: Annotated[
        bool,
        typer.Option(
            "--quick", help="Shipped checkpoints and small samples (about 6 min on 2 cores)."
        ),
    ] = False,
    episodes: Annotated[
        int | None,
        typer.Option(help="Held-out episodes per multi-robot point (default 100 quick, 500 full)."),
    ] = None,
    e1_budget: Annotated[
        float, typer.Option(help="Full run: training seconds per E1 memory (17 of them).")
    ] = 300.0,
    device: Annotated[
        str,
        typer.Option(
            help="Full run: where models train (cpu or cuda); evaluations run on the CPU."
        ),
    ] = "cpu",
    memory: Annotated[
        str,
        typer.Option(
            help="The memory of E3-E5's D2M2N agents: 'default' (H=32, the paper's E3 "
            "setting), 'max', 'max128' (H=128) or a checkpoint path; the full run retrains it "
            "with the settings on its card. Results of another memory in --out are refused."
        ),
    ] = "default",
) -> None:
    """Run E1-E7 and write report.md with every number beside the paper's (reruns skip done ones).

    The full run (no --quick) trains every model it uses from scratch with the shipped models'
    settings (E1's memories, E2's VIN seeds, every MAGAT, E3-E5's VIN and memory; resumable);
    the summary table (headline.md) is printed at the end."""
    from d2m2n.checkpoints import choose_memory
    from d2m2n.experiments.reproduce import run_reproduce
    from d2m2n.train.common import resolve_device

    resolve_device(device)
    memory = choose_memory(memory)  # a wrong --memory fails now, not after E1 and E2
    if episodes is not None and episodes < 1:
        raise D2M2NError(f"--episodes must be >= 1, got {episodes}")
    if e1_budget <= 0:
        raise D2M2NError(f"--e1-budget must be positive, got {e1_budget}")
    run_reproduce(
        out, quick=quick, episodes=episodes, e1_budget=e1_budget, device=device, memory=memory
    )
    typer.echo((out / "headline.md").read_text())
    typer.echo(f"wrote {out / 'report.md'} (E1-E7, figures beside it) and {out / 'headline.md'}")


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Folder for the pictures and results.")] = Path(
        "d2m2n-demo"
    ),
    seed: Annotated[int, typer.Option(help="Seed of the scenario.")] = 0,
    robots: Annotated[int, typer.Option(help="Number of robots.")] = 4,
    size: Annotated[int, typer.Option(help="Map side length.")] = 16,
    map_file: Annotated[
        Path | None,
        typer.Option(
            "--map",
            help="Scenario .npz or MovingAI .map (cropped to --size) instead of a generated map.",
        ),
    ] = None,
    memory: Annotated[str, MEMORY_OPTION] = "default",
) -> None:
    """The main job: a COMPLEX scenario, the agents that exist so far, a table and a picture."""
    from d2m2n.demo import run_demo

    run_demo(out, seed=seed, robots=robots, size=size, map_file=map_file, memory=memory)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        app(args=argv, prog_name="d2m2n", standalone_mode=False)
    except D2M2NError as e:
        print(f"d2m2n: error: {e}", file=sys.stderr)
        return 2
    except typer.Exit as e:
        return int(getattr(e, "exit_code", 0))
    except (typer.Abort, KeyboardInterrupt):
        print("d2m2n: interrupted", file=sys.stderr)
        return 130
    except _PARSER_ERRORS as e:  # bad option, missing value, invalid choice: exit code 2
        msg = " ".join(e.format_message().split())
        print(f"d2m2n: error: {msg}", file=sys.stderr)
        return int(getattr(e, "exit_code", 2))
    return 0


def _parser_errors() -> tuple[type[Exception], ...]:
    """Typer's parser errors: its own exception base, or click's where Typer still uses click."""
    errors: list[type[Exception]] = [typer.exceptions.TyperException]
    try:
        import click

        errors.append(click.ClickException)
    except ImportError:
        pass
    return tuple(errors)


_PARSER_ERRORS = _parser_errors()


if __name__ == "__main__":
    sys.exit(main())
