#!/usr/bin/env python3
"""Recognition over many seed sets, pooled: the #4 benchmark's figures in one command.

    python3 bench/recognition_sets.py M.json                # the eleven tuning sets, seeds 1000..11000
    python3 bench/recognition_sets.py M.json --held-out     # five sets never tuned on, seeds 20000..24000
    python3 bench/recognition_sets.py M.json --seeds 1000 5000 --jobs 1

Runs `recognition_bench M.json 20 SEED --quick` (the preset + 20 random scenes
per kind from SEED on, fuzzy + colour) for every seed, `--jobs` at a time, and
prints per set and pooled: recall, precision, false detections, unknown parts
reported as known, 5/7-hole slat confusions and detections declined as
ambiguous, marking every figure short of the issue's targets (recall 0.95 /
0.90 / 0.90, precision 0.99). The model base M.json comes from
`fuzzyvision learn-catalogue --model M.json`. Standard library only; it builds
the example first (`cargo build --release`).
"""

import argparse
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "target" / "release" / "examples" / "recognition_bench"
TUNING = list(range(1000, 11001, 1000))
HELD_OUT = list(range(20000, 24001, 1000))
RECALL_TARGET = {"scene1": 0.95, "scene2": 0.90, "scene3": 0.90}
PRECISION_TARGET = 0.99

LINE = re.compile(
    r"(scene\d)\s+fuzzy\+colour\s+recall [\d.]+ \((\d+)/(\d+)\)\s+"
    r"precision [\d.]+ \((\d+)/(\d+)\)\s+unknown-as-known (\d+)\s+"
    r"slat5→slat7 (\d+)\s+slat7→slat5 (\d+)\s+declined as ambiguous (\d+) \((\d+)"
)
FIELDS = ("found", "instances", "correct", "detections", "unknown", "s5to7", "s7to5",
          "declined", "declined_correct")


def run_set(model: str, seed: int, scenes: int) -> dict:
    out = subprocess.run(
        [str(BENCH), model, str(scenes), str(seed), "--quick"],
        capture_output=True, text=True, check=False,
    )
    if out.returncode != 0:
        sys.exit(f"recognition_bench failed on seed {seed}:\n{out.stderr.strip()}")
    kinds = {}
    for line in out.stdout.splitlines():
        m = LINE.match(line)
        if m:
            kinds[m.group(1)] = dict(zip(FIELDS, map(int, m.groups()[1:])))
    if len(kinds) != 3:
        sys.exit(f"seed {seed}: could not read the three kinds' figures from recognition_bench")
    return kinds


def figures(k: dict) -> tuple:
    recall = k["found"] / max(k["instances"], 1)
    precision = k["correct"] / max(k["detections"], 1)
    return recall, precision, k["detections"] - k["correct"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="model base (fuzzyvision learn-catalogue --model M.json)")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--held-out", action="store_true",
                       help="seeds 20000..24000, never used to tune the method")
    group.add_argument("--seeds", type=int, nargs="+", help="first seed of each set")
    ap.add_argument("--scenes", type=int, default=20, help="random scenes per kind and set")
    ap.add_argument("--jobs", type=int, default=2, help="sets run at once")
    args = ap.parse_args()
    if not Path(args.model).is_file():
        sys.exit(f"no model base at {args.model}: make one with "
                 f"`fuzzyvision learn-catalogue --model {args.model}`")
    seeds = args.seeds or (HELD_OUT if args.held_out else TUNING)
    build = subprocess.run(
        ["cargo", "build", "--release", "-q", "-p", "fuzzyvision", "--example", "recognition_bench"],
        cwd=ROOT, check=False,
    )
    if build.returncode != 0:
        sys.exit("building recognition_bench failed")
    with ThreadPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        results = list(pool.map(lambda s: run_set(args.model, s, args.scenes), seeds))

    def mark(value: float, target: float) -> str:
        return f"{value:.3f}" + ("*" if value < target else " ")

    print("seed    kind    recall   precision  false  unknown  5→7  7→5  declined (correct)")
    pooled = {}
    for seed, kinds in zip(seeds, results):
        for kind, k in sorted(kinds.items()):
            recall, precision, false = figures(k)
            print(f"{seed:<7} {kind}  {mark(recall, RECALL_TARGET[kind])}   "
                  f"{mark(precision, PRECISION_TARGET)}     {false:>3}    {k['unknown']:>3}   "
                  f"{k['s5to7']:>3}  {k['s7to5']:>3}  {k['declined']:>4} ({k['declined_correct']})")
            p = pooled.setdefault(kind, dict.fromkeys(FIELDS, 0))
            for f in FIELDS:
                p[f] += k[f]
    print(f"\npooled over {len(seeds)} sets (* short of the target):")
    for kind, k in sorted(pooled.items()):
        recall, precision, false = figures(k)
        print(f"  {kind}: recall {mark(recall, RECALL_TARGET[kind])} "
              f"({k['found']}/{k['instances']})  precision {mark(precision, PRECISION_TARGET)} "
              f"({false} false of {k['detections']})  unknown-as-known {k['unknown']}  "
              f"5→7 {k['s5to7']}  7→5 {k['s7to5']}  declined {k['declined']} "
              f"({k['declined_correct']} correct)")


if __name__ == "__main__":
    main()
