#!/usr/bin/env python3
"""Edge stage speed: fuzzyvision's Canny vs OpenCV's Canny, same image, one thread.

Usage (from the repository root):

    python3 bench/opencv_canny.py            # builds + runs the Rust criterion bench too
    python3 bench/opencv_canny.py --no-rust  # reuse the last criterion result
    python3 bench/opencv_canny.py --image scene.png   # OpenCV on another PNG

What is compared (honestly):
  * ours: `fuzzyvision::edges::canny` with `CannyParams::default()` (sigma 1,
    low 2, high 5 grey levels/px): Gaussian smoothing + gradient + NMS +
    hysteresis + thinning + linking into ordered chains + sub-pixel positions.
    Time = criterion's mean for `edges/canny_gray/768x576`.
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
ESTIMATES = os.path.join(
    ROOT, "target", "criterion", "edges", "canny_gray_768x576", "new", "estimates.json"
)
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
        ["cargo", "bench", "-p", "fuzzyvision", "--bench", "edges", "--", "canny_gray/768x576"],
        cwd=ROOT,
        env=env,
    )


def median_ms(fn, runs):
    fn()  # warm up
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    return ts[len(ts) // 2]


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

    raw_ms = median_ms(lambda: cv2.Canny(img, lo, hi, L2gradient=True), args.runs)

    def blur_canny():
        b = cv2.GaussianBlur(img, (7, 7), SIGMA)
        return cv2.Canny(b, lo, hi, L2gradient=True)

    blur_ms = median_ms(blur_canny, args.runs)
    n_raw = int(np.count_nonzero(cv2.Canny(img, lo, hi, L2gradient=True)))
    n_blur = int(np.count_nonzero(blur_canny()))

    ours_ms = None
    if os.path.exists(ESTIMATES) and args.image is None:
        with open(ESTIMATES) as f:
            ours_ms = json.load(f)["mean"]["point_estimate"] / 1e6

    h, w = img.shape
    print(f"\nimage {path} ({w}x{h}), thresholds low {LOW} high {HIGH} grey/px (OpenCV x8), one thread")
    print(f"  OpenCV {cv2.__version__} Canny raw (Sobel 3x3, L2)    : {raw_ms:7.3f} ms  ({n_raw} edge px)")
    print(f"  OpenCV GaussianBlur 7x7 s=1 + Canny          : {blur_ms:7.3f} ms  ({n_blur} edge px)")
    if ours_ms is not None:
        print(f"  fuzzyvision canny (chains + sub-pixel)       : {ours_ms:7.3f} ms")
        print(f"  ratio ours / OpenCV raw   : {ours_ms / raw_ms:5.2f}x")
        print(f"  ratio ours / OpenCV blur+ : {ours_ms / blur_ms:5.2f}x  (target <= 1.5x of ~1 ms)")


if __name__ == "__main__":
    main()
