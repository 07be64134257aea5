"""Dry-run benchmark: how fast "try get coffee" runs Figure 5's task in a private world.

Runs the get coffee task (tests/golden/fig5_get_coffee.graph.json) with executor/dryrun.py in
the open and the closed cafe (sim/worlds/get_coffee.json, get_coffee_closed.json), with each
perception (geometry: the default; camera: every frame rendered and detected as the sim process
does), --runs times each (--camera-runs for the camera, which is slow), in this process: no
zenoh, no sim process. Prints one table: the sim
seconds the run takes, the wall seconds of the whole dry run (world built, run, summary), and
their ratio, sim seconds per wall second (median and the slowest run).

Usage: python bench/dryrun_bench.py [--runs 5] [--camera-runs 1] [--perception geometry camera]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from executor.dryrun import PERCEPTIONS, dry_run  # noqa: E402
from graph.store import read_task  # noqa: E402

WORLDS = ("get_coffee", "get_coffee_closed")
TASK = ROOT / "tests" / "golden" / "fig5_get_coffee.graph.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5,
                        help="dry runs per row with geometry perception (default 5)")
    parser.add_argument("--camera-runs", type=int, default=1,
                        help="dry runs per row with camera perception (default 1)")
    parser.add_argument("--perception", nargs="+", choices=PERCEPTIONS, default=list(PERCEPTIONS),
                        help="the perceptions to time (default: both)")
    args = parser.parse_args(argv)
    graph = read_task(TASK)
    print(f"dry run of get coffee: {args.runs} run(s) per geometry row, {args.camera_runs} per "
          "camera row")
    print(f"{'world':<18} {'perception':<10} {'outcome':<9} {'sim s':>7} {'wall s':>7} "
          f"{'sim s / wall s':>15} {'slowest':>8}")
    for perception in args.perception:
        for world in WORLDS:
            runs = args.camera_runs if perception == "camera" else args.runs
            results = [dry_run(graph, world=world, perception=perception) for _ in range(runs)]
            speeds = [r.speed for r in results]
            print(f"{world:<18} {perception:<10} {str(results[0].trace.outcome):<9} "
                  f"{statistics.median(r.sim_seconds for r in results):7.1f} "
                  f"{statistics.median(r.wall_seconds for r in results):7.2f} "
                  f"{statistics.median(speeds):15.1f} {min(speeds):8.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
