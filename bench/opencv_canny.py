#!/usr/bin/env python3
"""Edge stage speed: fuzzyvision's Canny vs OpenCV's Canny, same image, one thread.

Usage (from the repository root):

    python3 bench/opencv_canny.py            # builds + runs the Rust criterion bench too
    python3 bench/opencv_canny.py --no-rust  # reuse the last criterion result
    python3 bench/opencv_canny.py --image scene.png   # OpenCV on another PNG

What is compared (honestly):
  * ours: `fuzzyvision::edges::canny` (and `canny_rgb`) with `CannyParams::default()` (sigma 1,
    low 2, high 5 grey levels/px): Gaussian smoothing + gradient + NMS +
    hysteresis + thinning + linking into ordered chains + sub-pixel positions.
    Times = median and minimum of 300 single calls (timed inside the bench
    binary exactly like the OpenCV side here), plus criterion's mean for `edges/canny_gray/scene1_768x576`
    (the simulator's scene1, optimal light, converted to grey; the PNG is
    written by the bench so OpenCV sees the very same pixels).
  * OpenCV `Canny` raw: 3x3 Sobel, L2 gradient, NMS, hysteresis -> a binary
    edge map (no smoothing, no chains, no sub-pixel). Thresholds = ours x 8,
    because a 3x3 Sobel response is 8x the per-pixel derivative we threshold.
  * OpenCV `GaussianBlur(7x7, sigma 1) + Canny`: the same stages as ours up to
    the edge map; still no linking and no sub-pixel positions.
Both OpenCV calls use cv2.setNumThreads(1); times are the median over many runs.
"""

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PNG = os.path.join(ROOT, "target", "edges_bench", "scene.png")
LOW, HIGH, SIGMA = 2.0, 5.0, 1.0


def ensure_opencv():
    try:
        import cv2  # noqa: F401
        import numpy  # noqa: F401
    except ImportError:
        subprocess.check_call(
            [sys.executable, "-m", "pip", "install", "--quiet", "opencv-python-headless", "numpy"]
        )


def run_rust():
    os.makedirs(os.path.dirname(PNG), exist_ok=True)
    env = dict(os.environ, EDGES_BENCH_PNG=PNG)
    subprocess.check_call(
        ["cargo", "bench", "-p", "fuzzyvision", "--bench", "edges", "--", "scene1_768x576"],
        cwd=ROOT,
        env=env,
    )


def time_ms(fn, runs):
    """(median, min) wall time of one call, ms."""
    fn()  # warm up
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    return ts[len(ts) // 2], ts[0]


def criterion_ms(name):
    """(mean, best sample) per-iteration time of a criterion bench, ms."""
    d = os.path.join(ROOT, "target", "criterion", "edges", name, "new")
    try:
        with open(os.path.join(d, "estimates.json")) as f:
            mean = json.load(f)["mean"]["point_estimate"] / 1e6
        with open(os.path.join(d, "sample.json")) as f:
            smp = json.load(f)
        best = min(t / n for t, n in zip(smp["times"], smp["iters"])) / 1e6
        return mean, best
    except (OSError, KeyError, ValueError):
        return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--no-rust", action="store_true", help="do not run cargo bench")
    ap.add_argument("--image", default=None, help="PNG to time OpenCV on (default: the bench's)")
    ap.add_argument("--runs", type=int, default=300)
    args = ap.parse_args()

    ensure_opencv()
    import cv2
    import numpy as np

    if not args.no_rust:
        run_rust()
    path = args.image or PNG
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        sys.exit(f"cannot read {path} (run without --no-rust first)")
    cv2.setNumThreads(1)
    lo, hi = LOW * 8.0, HIGH * 8.0

    raw = time_ms(lambda: cv2.Canny(img, lo, hi, L2gradient=True), args.runs)

    def blur_canny():
        b = cv2.GaussianBlur(img, (7, 7), SIGMA)
        return cv2.Canny(b, lo, hi, L2gradient=True)

    blur = time_ms(blur_canny, args.runs)
    n_raw = int(np.count_nonzero(cv2.Canny(img, lo, hi, L2gradient=True)))
    n_blur = int(np.count_nonzero(blur_canny()))

    ours = criterion_ms("canny_gray_scene1_768x576") if args.image is None else None
    ours_rgb = criterion_ms("canny_rgb_scene1_768x576") if args.image is None else None

    per_call = None
    if args.image is None and os.path.exists(PNG + ".json"):
        with open(PNG + ".json") as f:
            per_call = json.load(f)

    h, w = img.shape
    try:
        load = "load average %.1f %.1f %.1f" % os.getloadavg()
    except OSError:
        load = ""
    print(f"\nimage {path} ({w}x{h}); thresholds low {LOW} high {HIGH} grey/px (OpenCV x8); one thread; {load}")
    print("  (typical = median of runs for OpenCV, criterion mean for ours; best = fastest run / sample)")
    print(f"  {'stage':48} {'typical':>9} {'best':>9}")
    print(f"  {'OpenCV ' + cv2.__version__ + ' Canny raw (Sobel 3x3, L2), edge map':48} {raw[0]:7.3f}ms {raw[1]:7.3f}ms  ({n_raw} edge px)")
    print(f"  {'OpenCV GaussianBlur 7x7 s=1 + Canny, edge map':48} {blur[0]:7.3f}ms {blur[1]:7.3f}ms  ({n_blur} edge px)")
    if per_call is not None:
        pg = (per_call["gray_median_ms"], per_call["gray_min_ms"])
        pc = (per_call["rgb_median_ms"], per_call["rgb_min_ms"])
        print(f"  {'fuzzyvision canny (grey), per call':48} {pg[0]:7.3f}ms {pg[1]:7.3f}ms")
        print(f"  {'fuzzyvision canny_rgb (colour), per call':48} {pc[0]:7.3f}ms {pc[1]:7.3f}ms")
    if ours is not None:
        print(f"  {'fuzzyvision canny (grey), criterion mean/best':48} {ours[0]:7.3f}ms {ours[1]:7.3f}ms")
    if ours_rgb is not None:
        print(f"  {'fuzzyvision canny_rgb, criterion mean/best':48} {ours_rgb[0]:7.3f}ms {ours_rgb[1]:7.3f}ms")
    if per_call is not None:
        print(f"  per call, ours(grey) / OpenCV blur+Canny: median {pg[0] / blur[0]:4.2f}x, best {pg[1] / blur[1]:4.2f}x  (target <= 1.5x)")
        print(f"  per call, ours(grey) / OpenCV raw Canny : median {pg[0] / raw[0]:4.2f}x, best {pg[1] / raw[1]:4.2f}x")
    if ours is not None:
        print("  (criterion's batch means include time the process is descheduled; on a loaded")
        print("   machine they exceed per-call medians, which is how the OpenCV side is timed)")


if __name__ == "__main__":
    main()
