#!/usr/bin/env python3
"""Peer for fine-positioning: OpenCV findTransformECC (MOTION_EUCLIDEAN) against the
reference image — single-shot on our Table-2 start images, and in the same closed loop.

Produce the start images first (the Rust harness writes them with their true offsets,
our own estimates and our closed-loop results):

    cargo build --release -p fuzzyvision-cli
    target/release/fuzzyvision grasp simulate --part all --light all --trials 50 \\
        --export-ecc bench/out/ecc
    python3 bench/opencv_ecc.py bench/out/ecc [--out docs/positioning/ecc.md]

1. Closed loop (the like-for-like comparison): the script runs
   `fuzzyvision grasp simulate ... --peer-loop DIR` with the loop arguments of the
   export run (same scenarios, start offsets, sensor and execution noise, convergence
   test |x|, |y| < 0.5 mm and |α| < 1°, step limit, seed) and answers every hand image
   of that loop with ECC's estimate (JSON lines over the child's stdin/stdout, see
   crates/cli/src/cmd/grasp/sim.rs). The loop's statistics are computed by the same
   Rust code as ours.
2. Single shot: ECC on each exported start image, against our single-shot estimate.

ECC is given what our method does not need: the reference image at the grasp pose and
the image scale (px per mm at the part's top face) to turn its pixel warp into
millimetres. When ECC raises (no convergence), the sequence ends there, unconverged.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time

try:
    import cv2
    import numpy as np
except ImportError:
    subprocess.check_call([sys.executable, "-m", "pip", "install", "--quiet",
                           "opencv-python-headless", "numpy"])
    import cv2
    import numpy as np

CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
GAUSS_FILT = 5


def wrap(angle, s):
    a = math.fmod(angle, s)
    if a < 0:
        a += s
    if a > s / 2:
        a -= s
    return a


def canonical(x, y, a, s):
    """The offset relative to the nearest symmetric grasp pose (as the Rust side)."""
    w = wrap(a, s)
    turn = math.radians(-(a - w))
    c, sn = math.cos(turn), math.sin(turn)
    return c * x - sn * y, sn * x + c * y, w


def offset_from_warp(warp, shape, px_per_mm, s):
    """ECC's warp maps reference pixels to input pixels: input(W x) ~ reference(x).

    Image x is the gripper's x axis, image y points along the gripper's -y.
    The part's pose in the gripper frame is the inverse of the offset O = (t, alpha):
    (-R(-alpha) t, -alpha).
    """
    h, w = shape
    c0 = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    moved = warp[:, :2] @ c0 + warp[:, 2]
    u = (moved - c0) / px_per_mm
    p_g = np.array([u[0], -u[1]])  # part position in the gripper frame, mm
    alpha = math.degrees(math.atan2(warp[1, 0], warp[0, 0]))
    ca, sa = math.cos(math.radians(alpha)), math.sin(math.radians(alpha))
    t = -np.array([ca * p_g[0] - sa * p_g[1], sa * p_g[0] + ca * p_g[1]])
    return canonical(float(t[0]), float(t[1]), alpha, s)


def grey(path):
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"cannot read {path}")
    return img.astype(np.float32) / 255.0


def ecc(ref, img, px_per_mm, s):
    """ECC's offset estimate (or None if it raises) and the CPU seconds of this thread it
    took (OpenCV runs on the calling thread with setNumThreads(1); CPU time, as for ours,
    so that a loaded machine does not inflate it)."""
    warp = np.eye(2, 3, dtype=np.float32)
    start = time.thread_time()
    try:
        _, warp = cv2.findTransformECC(ref, img, warp, cv2.MOTION_EUCLIDEAN,
                                       CRITERIA, None, GAUSS_FILT)
        est = offset_from_warp(warp, ref.shape, px_per_mm, s)
    except cv2.error:
        est = None
    return est, time.thread_time() - start


def rms(values):
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else float("nan")


def num(v):
    return float("nan") if v is None else float(v)


def single_shot(folder, index, fail_mm, fail_deg):
    rows = []
    for sc in index:
        ref = grey(os.path.join(folder, sc["reference"]))
        s = sc["symmetry_deg"]
        errs, ok_errs, ours, fails, times = [], [], [], 0, []
        for im in sc["images"]:
            img = grey(os.path.join(folder, im["file"]))
            t = im["truth"]
            est, dt = ecc(ref, img, sc["px_per_mm"], s)
            times.append(dt)
            o = im["ours_single_shot"]
            ours.append((o["x_mm"] - t["x_mm"], o["y_mm"] - t["y_mm"],
                         wrap(o["angle_deg"] - t["angle_deg"], s)))
            if est is None:
                fails += 1
                continue
            e = (est[0] - t["x_mm"], est[1] - t["y_mm"], wrap(est[2] - t["angle_deg"], s))
            errs.append(e)
            if abs(e[0]) > fail_mm or abs(e[1]) > fail_mm or abs(e[2]) > fail_deg:
                fails += 1
            else:
                ok_errs.append(e)
        n = len(sc["images"])
        col = lambda es, k: rms([e[k] for e in es])
        rows.append({
            "scenario": sc["scenario"], "light": sc["light"], "n": n,
            "ecc_fail": fails,
            "ecc_rms": [col(errs, k) for k in range(3)],
            "ecc_rms_ok": [col(ok_errs, k) for k in range(3)],
            "ecc_ms": 1e3 * sum(times) / max(len(times), 1),
            "ours_single": [col(ours, k) for k in range(3)],
        })
    return rows


def closed_loop(fuzzyvision, loop_args, loop_dir):
    """Runs the peer loop; returns {index: (scenario message, result, ECC seconds)}."""
    cmd = [fuzzyvision, "grasp", "simulate", *loop_args, "--peer-loop", loop_dir]
    print("peer loop:", " ".join(cmd), file=sys.stderr)
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, bufsize=1)
    scenarios, results, times = {}, {}, {}
    ref = None
    done = False
    for line in proc.stdout:
        msg = json.loads(line)
        kind = msg["type"]
        if kind == "scenario":
            i = msg["index"]
            scenarios[i] = msg
            times[i] = []
            ref = grey(msg["reference"])
            print(f"  {msg['scenario']} ({msg['light']}) ...", file=sys.stderr)
        elif kind == "image":
            sc = scenarios[msg["index"]]
            est, dt = ecc(ref, grey(msg["image"]), sc["px_per_mm"], sc["symmetry_deg"])
            times[msg["index"]].append(dt)
            if est is None:
                reply = {"failed": "findTransformECC did not converge", "ms": 1e3 * dt}
            else:
                reply = {"x_mm": est[0], "y_mm": est[1], "angle_deg": est[2], "ms": 1e3 * dt}
            proc.stdin.write(json.dumps(reply) + "\n")
            proc.stdin.flush()
        elif kind == "result":
            results[msg["index"]] = msg["result"]
        elif kind == "done":
            done = True
    proc.stdin.close()
    if proc.wait() != 0 or not done:
        raise SystemExit(f"the peer loop failed (exit {proc.returncode})")
    return {i: (scenarios[i], results[i], times[i]) for i in scenarios}


def f3(v, digits=3):
    return "/".join("–" if math.isnan(num(x)) else f"{num(x):.{digits}f}" for x in v)


def verdict(ours, ecc_r, n):
    """Ours "no worse" than ECC: the target reached (final true offset within the loop's
    tolerance) at least as often, and each RMS (x, y, α, over all sequences) at most
    ECC's plus two standard errors of an RMS of n values (≈ RMS·(1 + 2/√(2n))), the
    resolution of n sequences. Steps are reported beside it."""
    slack = 1.0 + 2.0 / math.sqrt(2.0 * n)
    keys = [("rms_x_mm", "x"), ("rms_y_mm", "y"), ("rms_angle_deg", "α")]
    worse = [name for k, name in keys if num(ours[k]) > slack * num(ecc_r[k])]
    if ours["reached"] < ecc_r["reached"]:
        worse.append("reached")
    if worse:
        text = "**ours worse** (" + ", ".join(worse) + ")"
    else:
        text = "no worse"
        if ecc_r["reached"] < ours["reached"]:
            text += f"; ECC reaches the target in {ecc_r['reached']}/{n} only"
    if ours["mean_steps"] > ecc_r["mean_steps"] + 0.1:
        text += f"; ours needs more steps"
    elif ours["mean_steps"] < ecc_r["mean_steps"] - 0.1:
        text += f"; ours needs fewer steps"
    return text


def loop_table(index, loop):
    lines = [
        "| object | light | ours RMS x/y/α | ECC RMS x/y/α "
        "| ours steps mean/median | ECC steps mean/median | ours converged/reached "
        "| ECC converged/reached (no estimate) | ours ms/step | ECC ms/step | ours vs ECC |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, sc in enumerate(index):
        o = sc["ours"]
        msg, r, times = loop[i]
        if (msg["scenario"], msg["light"]) != (sc["scenario"], sc["light"]):
            raise SystemExit(f"scenario {i}: peer loop ran {msg['scenario']} ({msg['light']}),"
                             f" the export has {sc['scenario']} ({sc['light']})")
        ecc_ms = 1e3 * sum(times) / max(len(times), 1)
        n = r["trials"]
        lines.append(
            f"| {sc['scenario']} | {sc['light']} "
            f"| {f3([o['rms_x_mm'], o['rms_y_mm'], o['rms_angle_deg']])} "
            f"| {f3([r['rms_x_mm'], r['rms_y_mm'], r['rms_angle_deg']])} "
            f"| {o['mean_steps']:.2f}/{o['median_steps']:.1f} "
            f"| {r['mean_steps']:.2f}/{r['median_steps']:.1f} "
            f"| {o['converged']}/{o['reached']} of {o['trials']} "
            f"| {r['converged']}/{r['reached']} of {n} ({r['failed']}) "
            f"| {o['predict_ms_per_step']:.3f} | {ecc_ms:.2f} "
            f"| {verdict(o, r, n)} |")
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", nargs="?", default="bench/out/ecc")
    ap.add_argument("--out", help="also write the Markdown tables here")
    ap.add_argument("--fuzzyvision", default="target/release/fuzzyvision",
                    help="the fuzzyvision binary that runs the closed loop")
    ap.add_argument("--no-loop", action="store_true", help="single-shot comparison only")
    ap.add_argument("--fail-mm", type=float, default=2.0,
                    help="single shot: an estimate off by more than this (or --fail-deg) "
                         "counts as a failure")
    ap.add_argument("--fail-deg", type=float, default=5.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    with open(os.path.join(args.folder, "index.json")) as f:
        index = json.load(f)
    if not index:
        raise SystemExit("index.json lists no scenario")
    lines = []
    if not args.no_loop:
        loop_args = index[0].get("loop_args")
        if loop_args is None:
            raise SystemExit("index.json has no loop_args: re-export with the current "
                             "fuzzyvision grasp simulate --export-ecc")
        loop = closed_loop(args.fuzzyvision, loop_args,
                           os.path.join(args.folder, "loop"))
        if len(loop) != len(index):
            raise SystemExit(f"peer loop ran {len(loop)} scenarios, the export has {len(index)}")
        lines += [
            "## ECC in the same closed loop",
            "",
            "Command: `fuzzyvision grasp simulate " + " ".join(loop_args) +
            " --peer-loop DIR` driven by `bench/opencv_ecc.py` (ECC answers every hand image;"
            " ours: the export run's own loop, same arguments).",
            "",
        ]
        lines += loop_table(index, loop)
        lines += [
            "",
            "Both loops: same scenarios, start offsets, sensor noise, execution noise "
            "(applied after every move, also the last), stop when the estimate is below "
            "0.5 mm / 1° (that last correction is applied) or after the step limit; RMS of "
            "the final true offset over all sequences. \"converged\": the estimator's own "
            "estimate fell below the tolerance (it stopped); \"reached\": the final true "
            "offset is below it. A sequence ends unconverged when ECC raises (\"no "
            "estimate\"). \"no worse\": ours reached the target at least as often and each "
            "RMS is at most ECC's times 1 + 2/√(2n) (two standard errors of an RMS over n "
            "sequences); steps differing by more than 0.1 on average are named. "
            "ms/step: thread CPU time, ours of `predict` (from the export run), ECC of "
            "`findTransformECC` and the warp's conversion. "
            f"Times: one thread; ECC OpenCV {cv2.__version__} (`findTransformECC`, "
            f"Euclidean, {CRITERIA[1]} iterations / ε {CRITERIA[2]}, Gaussian {GAUSS_FILT}).",
            "",
        ]
    rows = single_shot(args.folder, index, args.fail_mm, args.fail_deg)
    lines += [
        "## Single shot on the start images",
        "",
        "| object | light | ECC failed | ECC RMS x/y/α (all) | ECC RMS x/y/α (converged) "
        "| ECC ms/call | ours single-shot RMS x/y/α |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['light']} | {r['ecc_fail']}/{r['n']} "
            f"| {f3(r['ecc_rms'], 2)} | {f3(r['ecc_rms_ok'], 2)} | {r['ecc_ms']:.2f} "
            f"| {f3(r['ours_single'], 2)} |")
    lines += [
        "",
        f"Same start images (most remote start of the training range). ECC fails when it "
        f"raises or is off by more than {args.fail_mm} mm / {args.fail_deg}°. mm and ° "
        f"errors; the angle modulo the part's symmetry; ms: thread CPU time. A single shot "
        f"includes no move, so "
        f"it is not limited by the robot's execution noise; the closed loop above is.",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
