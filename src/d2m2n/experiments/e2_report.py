"""What E2 writes: its table (the paper's Table vin_res beside ours), the report's section and
its headline rows."""

from __future__ import annotations


def _fmt(stat: dict, pct: bool = False) -> str:
    f = (lambda x: f"{100 * x:.2f}") if pct else (lambda x: f"{x:.3f}")
    if stat["min"] == stat["max"]:
        return f(stat["mean"])
    return f"{f(stat['mean'])} ({f(stat['min'])}–{f(stat['max'])})"


def _magat_cells(row: dict) -> str:
    m, p = row.get("magat"), row["paper"]
    ours = (
        f" {100 * m['dataset_asa']:.2f} / {100 * m['rollout_asa']:.2f} / {m['spl']:.3f} / "
        f"{m['success_rate']:.3f} |"
        if m
        else " – |"
    )
    return ours + f" {100 * p['magat_asa']:.0f} / {p['magat_spl']:.2f} |"


def e2_table(result: dict) -> str:
    """Markdown table of an E2 results dict, our numbers beside the paper's."""
    lines = [
        "| dataset | size | ASA % (states) | rollout ASA % | SPL | success | paper ASA / SPL | target | runs × episodes "
        "| MAGAT ASA % / rollout ASA % / SPL / success | paper MAGAT ASA / SPL |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        p, t = r["paper"], r["target"]
        n = r["runs"][0]
        lines.append(
            f"| {r['dataset']} | {r['size']} | {_fmt(r['dataset_asa'], True)} ({n['dataset_states']}) "
            f"| {_fmt(r['rollout_asa'], True)} | {_fmt(r['spl'])} | {_fmt(r['success_rate'])} "
            f"| {100 * p['asa']:.0f} / {p['spl']:.2f} | {100 * t['asa']:.1f} / {t['spl']:.2f}"
            f"{' ✓' if r['meets_target'] else ' ✗'} | {len(r['runs'])} × {n['episodes']} |"
            + _magat_cells(r)
        )
    if result.get("authors_rows"):
        lines += [
            "",
            "| COMPLEX, the authors' floorplans (the shipped VIN) | size | K | ASA % (states) | "
            "SPL | success | paper ASA / SPL | target | episodes |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in result["authors_rows"]:
            p, t = r["paper"], r["target"]
            lines.append(
                f"| held out | {r['size']} | {r['k']} | {100 * r['dataset_asa']:.2f} "
                f"({r['dataset_states']}) | {r['spl']:.3f} | {r['success_rate']:.3f} "
                f"| {100 * p['asa']:.0f} / {p['spl']:.2f} | {100 * t['asa']:.1f} / {t['spl']:.2f}"
                f"{' ✓' if r['meets_target'] else ' ✗'} | {r['episodes']} |"
            )
    if result.get("movingai_crops"):
        lines += [
            "",
            "| MovingAI map (COMPLEX-trained VIN) | crop | pair rule | ASA % | SPL | success | episodes |",
            "|---|---|---|---|---|---|---|",
        ]
        for c in result["movingai_crops"]:
            lines.append(
                f"| {c['map']} | {c['size']} | {c['rule']} | {100 * c['asa']:.2f} | "
                f"{c['spl']:.3f} | {c['success_rate']:.3f} | {c['episodes']} |"
            )
    if result.get("ablation"):
        lines += [
            "",
            "| recipe (COMPLEX 16×16, same time budget) | trained | ASA % (states) | SPL | success |",
            "|---|---|---|---|---|",
        ]
        for a in result["ablation"]:
            lines.append(
                f"| {a['recipe']} | {a.get('train_seconds') or a['budget_seconds']:.0f}s of {a['budget_seconds']:.0f}s | {100 * a['dataset_asa']:.2f} "
                f"({a['dataset_states']}) | {a['spl']:.3f} | {a['success_rate']:.3f} |"
            )
    magat = [r for r in result["rows"] if r.get("magat")]
    if magat:
        params = ", ".join(dict.fromkeys(f"{r['size']}: {r['magat']['parameters']}" for r in magat))
        lines += [
            "",
            f"MAGAT: variant {magat[0]['magat']['variant']}, the whole map as input (one model "
            f"per dataset and size; parameters by size {params}), argmax actions, on the same "
            "held-out episodes as the VIN (its own training maps dropped too); its state-level "
            f"ASA on a uniform sample of {magat[0]['magat']['dataset_states']} of the VIN's "
            "held-out states (one forward pass per state).",
        ]
    seeds = ", ".join(str(x["seed"]) for r in result["rows"] for x in r["runs"][:1])
    lines += [
        "",
        f"Evaluation seed {result['eval_seed']}; training seed of each first run: {seeds}. "
        "Ranges are min–max over training seeds.",
    ]
    return "\n".join(lines) + "\n"


def missed(res: dict) -> str:
    """The cells of an E2 result below the project's target (``none`` when every one meets it)."""
    below = [f"{r['dataset']} {r['size']}" for r in res["rows"] if not r["meets_target"]]
    return ", ".join(below) or "none"


REPORT_TITLE = "E2 — VIN, single robot, full observability (paper Table vin_res)"


def report_section(result: dict) -> list[str]:
    """The reproduction report's E2 section."""
    return [e2_table(result), ""]


def headline_rows(e2: dict) -> list[str]:
    """E2's rows of the headline table: SIMPLE 12×12, COMPLEX 16×16 and 24×24."""
    rows = {(r["dataset"], r["size"]): r for r in e2["rows"]}
    lines = []
    for ds, n in (("simple", 12), ("complex", 16), ("complex", 24)):
        r = rows[(ds, n)]
        m = r.get("magat")
        paper = f"{r['paper']['spl']:.2f} / {r['paper']['magat_spl']:.2f}"
        lines.append(
            f"| E2 SPL, one robot sees the map, {ds.upper()} {n}×{n} "
            f"| {r['spl']['mean']:.2f} (VIN) | — | {m['spl']:.2f} | — | {paper} |"
            if m
            else f"| E2 SPL, {ds.upper()} {n}×{n} | {r['spl']['mean']:.2f} (VIN) | — | — "
            f"| — | {paper} |"
        )
    return lines
