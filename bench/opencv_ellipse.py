#!/usr/bin/env python3
"""Ellipse fitting: fuzzyvision's fit_ellipse vs OpenCV fitEllipse / fitEllipseDirect.

Usage (from the repository root):

    python3 bench/opencv_ellipse.py            # generates the point sets, then compares
    python3 bench/opencv_ellipse.py SETS.json  # compares on an existing file

The point sets (noisy partial arcs, seeded) come from the Rust example
`cargo run --release -p fuzzyvision --example ellipse_sets -- SETS.json`,
which also records fuzzyvision's fits (direct: `fit_ellipse`; refined:
`fit_ellipse_refined`) and their times (best of 5) per set; see
that file for the generator. This script fits the very same points with
OpenCV (single thread, best of 5 per set) and prints, per arc span and noise
level: median centre error (px), median semi-axis error (px), the 90th
percentile centre error, the failure rate (no ellipse, or centre error
> 50 px), and the median time per fit (microseconds).
"""

import json
import os
import subprocess
import sys
import tempfile
import time


def ensure_deps():
    try:
        import cv2  # noqa: F401
        import numpy  # noqa: F401
    except ImportError:
        subprocess.check_call(
            [sys.executable, "-m", "pip", "install", "--quiet", "opencv-python-headless", "numpy"]
        )


def median(v):
    s = sorted(v)
    n = len(s)
    if n == 0:
        return float("nan")
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def pct(v, q):
    s = sorted(v)
    if not s:
        return float("nan")
    return s[int(round((len(s) - 1) * q))]


def errors(fit, truth):
    """(centre error, mean |semi-axis error|) or None."""
    if fit is None:
        return None
    (cx, cy), (a, b) = fit
    tc, ta = truth["center"], truth["semi_axes"]
    ce = ((cx - tc[0]) ** 2 + (cy - tc[1]) ** 2) ** 0.5
    a, b = max(a, b), min(a, b)
    ae = 0.5 * (abs(a - ta[0]) + abs(b - ta[1]))
    if not (ce == ce) or ce > 50.0:
        return None
    return ce, ae


def main():
    ensure_deps()
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    if len(sys.argv) > 1:
        path = sys.argv[1]
    else:
        path = os.path.join(tempfile.gettempdir(), "fuzzyvision_ellipse_sets.json")
        subprocess.check_call(
            ["cargo", "run", "--release", "-q", "-p", "fuzzyvision", "--example", "ellipse_sets", "--", path]
        )
    with open(path) as f:
        sets = json.load(f)["sets"]

    def cv_fit(fn, pts):
        best, res = float("inf"), None
        for _ in range(5):
            t = time.perf_counter()
            try:
                res = fn(pts)
            except cv2.error:
                res = None
            best = min(best, (time.perf_counter() - t) * 1e6)
        if res is None:
            return None, best
        (cx, cy), (w, h), _ang = res
        return ((cx, cy), (w / 2.0, h / 2.0)), best

    methods = ["fuzzyvision", "fuzzyvision+refine", "cv.fitEllipse", "cv.fitEllipseDirect"]
    table = {}
    for s in sets:
        key = (s["span_deg"], s["sigma_px"])
        pts = np.asarray(s["points"], dtype=np.float32).reshape(-1, 1, 2)
        ours = s["ours"]
        fits = {
            "fuzzyvision": (
                (tuple(ours["center"]), tuple(ours["semi_axes"])) if ours else None,
                s["ours_us"],
            ),
            "fuzzyvision+refine": (
                (tuple(s["refined"]["center"]), tuple(s["refined"]["semi_axes"])) if s["refined"] else None,
                s["refined_us"],
            ),
            "cv.fitEllipse": cv_fit(cv2.fitEllipse, pts),
            "cv.fitEllipseDirect": cv_fit(cv2.fitEllipseDirect, pts),
        }
        for m in methods:
            fit, us = fits[m]
            row = table.setdefault(key, {}).setdefault(m, {"ce": [], "ae": [], "fail": 0, "n": 0, "us": []})
            row["n"] += 1
            row["us"].append(us)
            e = errors(fit, s["truth"])
            if e is None:
                row["fail"] += 1
            else:
                row["ce"].append(e[0])
                row["ae"].append(e[1])

    print(f"{len(sets)} point sets from {path}; OpenCV {cv2.__version__}, 1 thread")
    print(f"{'span':>5} {'sigma':>5}  {'method':20} {'med centre px':>13} {'p90 centre':>10} "
          f"{'med axis px':>11} {'fail':>6} {'med us':>7}")
    for key in sorted(table):
        for m in methods:
            r = table[key][m]
            print(f"{key[0]:5.0f} {key[1]:5.1f}  {m:20} {median(r['ce']):13.3f} {pct(r['ce'], 0.9):10.3f} "
                  f"{median(r['ae']):11.3f} {r['fail'] / r['n']:6.3f} {median(r['us']):7.2f}")
    # Overall per method.
    print("overall:")
    for m in methods:
        ce = [c for k in table for c in table[k][m]["ce"]]
        us = [u for k in table for u in table[k][m]["us"]]
        fail = sum(table[k][m]["fail"] for k in table) / sum(table[k][m]["n"] for k in table)
        print(f"  {m:20} median centre {median(ce):.3f} px, fail {fail:.3f}, median {median(us):.2f} us/fit")


if __name__ == "__main__":
    main()
