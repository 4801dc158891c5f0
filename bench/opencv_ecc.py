#!/usr/bin/env python3
"""Peer for fine-positioning: OpenCV findTransformECC (MOTION_EUCLIDEAN) against the
reference image, on the same start images and offsets as our Table-2 benchmark.

Produce the images first (the Rust harness writes them with their true offsets and
our own estimates):

    cargo run --release -- grasp simulate --part all --light all --trials 50 \
        --export-ecc bench/out/ecc
    python3 bench/opencv_ecc.py bench/out/ecc [--out docs/positioning/ecc.md]

ECC is given what our method does not need: the reference image at the grasp pose
and the image scale (px per mm at the part's top face) to turn its pixel warp into
millimetres. It aligns each start image in one call (it iterates internally), so the
fair comparison is with our single-shot estimate from the same image; our closed-loop
result is shown as well.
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


def rms(values):
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", nargs="?", default="bench/out/ecc")
    ap.add_argument("--out", help="also write the Markdown table here")
    ap.add_argument("--fail-mm", type=float, default=2.0,
                    help="an estimate off by more than this (or --fail-deg) counts as a failure")
    ap.add_argument("--fail-deg", type=float, default=5.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    index = json.load(open(os.path.join(args.folder, "index.json")))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
    rows = []
    for sc in index:
        ref = grey(os.path.join(args.folder, sc["reference"]))
        s = sc["symmetry_deg"]
        errs, ok_errs, ours, fails, times = [], [], [], 0, []
        for im in sc["images"]:
            img = grey(os.path.join(args.folder, im["file"]))
            t = im["truth"]
            warp = np.eye(2, 3, dtype=np.float32)
            start = time.perf_counter()
            try:
                _, warp = cv2.findTransformECC(ref, img, warp, cv2.MOTION_EUCLIDEAN,
                                               criteria, None, 5)
                est = offset_from_warp(warp, ref.shape, sc["px_per_mm"], s)
            except cv2.error:
                est = None
            times.append(time.perf_counter() - start)
            o = im["ours_single_shot"]
            ours.append((o["x_mm"] - t["x_mm"], o["y_mm"] - t["y_mm"],
                         wrap(o["angle_deg"] - t["angle_deg"], s)))
            if est is None:
                fails += 1
                continue
            e = (est[0] - t["x_mm"], est[1] - t["y_mm"], wrap(est[2] - t["angle_deg"], s))
            errs.append(e)
            if abs(e[0]) > args.fail_mm or abs(e[1]) > args.fail_mm or abs(e[2]) > args.fail_deg:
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
            "ours_loop": [sc["ours"]["rms_x_mm"], sc["ours"]["rms_y_mm"], sc["ours"]["rms_angle_deg"]],
            "ours_ms": sc["ours"]["predict_ms_per_step"],
            "ours_steps": sc["ours"]["mean_steps"],
        })
    f3 = lambda v: "/".join("–" if math.isnan(x) else f"{x:.2f}" for x in v)
    lines = [
        "| object | light | ECC failed | ECC RMS x/y/α (all) | ECC RMS x/y/α (converged) | ECC ms/call "
        "| ours single-shot RMS x/y/α | ours closed loop RMS x/y/α | ours steps | ours ms/step |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['light']} | {r['ecc_fail']}/{r['n']} | {f3(r['ecc_rms'])} "
            f"| {f3(r['ecc_rms_ok'])} | {r['ecc_ms']:.2f} | {f3(r['ours_single'])} "
            f"| {f3(r['ours_loop'])} | {r['ours_steps']:.2f} | {r['ours_ms']:.3f} |")
    lines.append("")
    lines.append(
        f"Same start images (most remote start of the training range). ECC fails when it "
        f"raises or is off by more than {args.fail_mm} mm / {args.fail_deg}°. mm and ° errors; "
        f"the angle modulo the part's symmetry. ECC: OpenCV {cv2.__version__}, one thread.")
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
