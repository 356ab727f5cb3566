"""Python OpenCV baselines for the vision benchmark (actors/benches/vision.rs runs this).

Usage: bench_vision.py FRAMES_DIR THRESHOLD. Times, on every frame-*.pgm in FRAMES_DIR, on one
thread: OpenCV's SimpleBlobDetector set up for small bright blobs, and the same threshold +
external contours + moments the Rust detector runs. Prints one JSON object.
"""
import glob
import json
import os
import sys
import time

import cv2
import numpy as np

REPEATS = 20


def simple_blob_detector(threshold):
    """OpenCV's SimpleBlobDetector set up for small bright blobs above `threshold`."""
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor = True
    p.blobColor = 255
    p.minThreshold = threshold
    p.maxThreshold = 255
    p.thresholdStep = 20
    p.minRepeatability = 1
    p.filterByArea = True
    p.minArea = 1
    p.maxArea = 20000
    p.filterByCircularity = False
    p.filterByConvexity = False
    p.filterByInertia = False
    return cv2.SimpleBlobDetector_create(p)


def main():
    frames_dir, threshold = sys.argv[1], float(sys.argv[2])
    cv2.setNumThreads(1)
    paths = sorted(glob.glob(os.path.join(frames_dir, "frame-*.pgm")))
    if not paths:
        sys.exit(f"no frames in {frames_dir}")
    frames = [cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p in paths]

    blob = simple_blob_detector(threshold)

    def contours_moments(f):
        _, b = cv2.threshold(f, threshold, 255, cv2.THRESH_BINARY)
        cs, _ = cv2.findContours(b, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        out = []
        for c in cs:
            x, y, w, h = cv2.boundingRect(c)
            m = cv2.moments(f[y : y + h, x : x + w].astype(np.float32))
            if m["m00"] > 0:
                out.append((x + m["m10"] / m["m00"], y + m["m01"] / m["m00"]))
        return out

    def timed(fn):
        ts = []
        for _ in range(REPEATS):
            for f in frames:
                t0 = time.perf_counter()
                fn(f)
                ts.append(time.perf_counter() - t0)
        return float(np.median(ts))

    n_blobs = float(np.mean([len(blob.detect(f)) for f in frames]))
    print(
        json.dumps(
            {
                "cv2": cv2.__version__,
                "frames": len(frames),
                "simple_blob_detector_p50_s": timed(blob.detect),
                "simple_blob_detector_blobs": n_blobs,
                "contours_moments_p50_s": timed(contours_moments),
            }
        )
    )


if __name__ == "__main__":
    main()
