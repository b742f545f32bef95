"""Bring POGEMA's Random and Mazes suites into src/d2m2n/data/pogema (run once, by a maintainer,
with a copy of the pogema-benchmark repository's files at SOURCE): the maps and MAPF configs
verbatim, and the published per-instance results of LaCAM, SCRIMP, DCC and MAMBA reduced to
the metrics the project compares (CSR, ISR, SoC, makespan, episode length) in one JSON a suite.

    python scripts/pogema-import.py SOURCE
"""

import json
import shutil
import sys
from pathlib import Path

SUITES = {"random": "01-random", "mazes": "02-mazes"}
METRICS = ("CSR", "ISR", "SoC", "makespan", "ep_length")


def main(source: Path) -> None:
    dest = Path(__file__).resolve().parents[1] / "src" / "d2m2n" / "data" / "pogema"
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy(source / "LICENSE", dest / "LICENSE")
    commit = (source / "SOURCE_COMMIT").read_text().strip()
    for name, folder in SUITES.items():
        out = dest / name
        out.mkdir(exist_ok=True)
        shutil.copy(source / folder / "maps.yaml", out / "maps.yaml")
        shutil.copy(source / folder / f"{folder}-mapf.yaml", out / "mapf.yaml")
        published: dict = {}
        for f in sorted((source / folder / "published").glob("*.json")):
            rows = json.loads(f.read_text())
            method = published.setdefault(f.stem, {})
            for r in rows:
                grid = r["env_grid_search"]
                point = method.setdefault(str(grid["num_agents"]), {})
                point[grid["map_name"]] = {m: r["metrics"][m] for m in METRICS}
        text = json.dumps({"source_commit": commit, "methods": published}, sort_keys=True)
        (out / "published.json").write_text(text + "\n")
    print(f"wrote {dest}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
