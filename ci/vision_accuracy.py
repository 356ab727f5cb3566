"""Centroid accuracy of `deckland detect` against OpenCV's SimpleBlobDetector on frames drawn
here, independently of deckland's renderer, with lights of known centres.

Usage: vision_accuracy.py DECKLAND_BIN OUT_DIR [--frames N] [--seed S] [--noise DN]
       [--background DN] [--threshold DN]

Each 752×480 frame holds four LEDs: Gaussian spots (σ 0.9–2.0 px, peak 90–200 DN above the
background) placed at random sub-pixel centres at least 40 px apart, each pixel the spot's mean
over its square (exact, from the error function; integer coordinates are pixel centres, as in
OpenCV), plus Gaussian noise, rounded and clipped to 8 bits. Both detectors run on the same PGM
files; a light is found when a detection lies within 1.5 px of its centre, and every other
detection is a false light. Prints one JSON object: per detector the mean and worst centroid
error of the found lights, the lights missed and the false lights.
"""
import argparse
import json
import math
import os
import subprocess
import sys

import cv2
import numpy as np

from bench_vision import simple_blob_detector

WIDTH, HEIGHT, LIGHTS = 752, 480, 4
MATCH_PX = 1.5


def erf(x):
    return np.vectorize(math.erf)(x)


def draw(rng, noise, background):
    """One frame and its light centres."""
    centres = []
    while len(centres) < LIGHTS:
        p = (rng.uniform(30, WIDTH - 30), rng.uniform(30, HEIGHT - 30))
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= 40 for q in centres):
            centres.append(p)
    img = np.full((HEIGHT, WIDTH), float(background))
    for cx, cy in centres:
        s = rng.uniform(0.9, 2.0)
        peak = rng.uniform(90, 200)
        x0, x1 = int(cx) - 12, int(cx) + 13
        y0, y1 = int(cy) - 12, int(cy) + 13
        xs = np.arange(x0, x1)
        ys = np.arange(y0, y1)
        k = 1.0 / (s * math.sqrt(2.0))
        # Mean of the spot over [i − ½, i + ½]: a product of 1-D integrals.
        fx = 0.5 * (erf((xs + 0.5 - cx) * k) - erf((xs - 0.5 - cx) * k))
        fy = 0.5 * (erf((ys + 0.5 - cy) * k) - erf((ys - 0.5 - cy) * k))
        # The spot's total flux is peak·2πσ², and the 1-D integrals are normalised.
        img[y0:y1, x0:x1] += peak * 2 * math.pi * s * s * np.outer(fy, fx)
    img += rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), centres


def score(found, centres):
    """Errors of the found lights, the lights missed, the false lights."""
    errors, used = [], set()
    for c in centres:
        best = None
        for k, p in enumerate(found):
            d = math.hypot(p[0] - c[0], p[1] - c[1])
            if d <= MATCH_PX and (best is None or d < best[0]):
                best = (d, k)
        if best is not None:
            errors.append(best[0])
            used.add(best[1])
    return errors, len(centres) - len(errors), len(found) - len(used)


def summary(errors, missed, false):
    return {
        "lights_found": len(errors),
        "mean_error_px": float(np.mean(errors)) if errors else None,
        "worst_error_px": float(np.max(errors)) if errors else None,
        "missed": missed,
        "false_lights": false,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("deckland")
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise", type=float, default=2.0)
    ap.add_argument("--background", type=float, default=12.0)
    ap.add_argument("--threshold", type=int, default=40)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    cv2.setNumThreads(1)

    sbd = simple_blob_detector(a.threshold)

    totals = {"deckland": ([], 0, 0), "simple_blob_detector": ([], 0, 0)}

    def add(name, found, centres):
        e, m, f = score(found, centres)
        t = totals[name]
        totals[name] = (t[0] + e, t[1] + m, t[2] + f)

    for n in range(a.frames):
        img, centres = draw(rng, a.noise, a.background)
        path = os.path.join(a.out, f"frame-{n:03}.pgm")
        cv2.imwrite(path, img)
        r = subprocess.run(
            [a.deckland, "detect", path, "--json", "--threshold", str(a.threshold)],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            sys.exit(f"deckland detect failed on {path}: {r.stderr}")
        lights = json.loads(r.stdout.strip().splitlines()[-1])["lights"]
        add("deckland", [tuple(l["pixel"]) for l in lights], centres)
        add("simple_blob_detector", [k.pt for k in sbd.detect(img)], centres)

    print(
        json.dumps(
            {
                "frames": a.frames,
                "lights": a.frames * LIGHTS,
                "noise_dn": a.noise,
                "background_dn": a.background,
                "threshold_dn": a.threshold,
                "cv2": cv2.__version__,
                **{k: summary(*v) for k, v in totals.items()},
            }
        )
    )


if __name__ == "__main__":
    main()
