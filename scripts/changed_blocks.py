#!/usr/bin/env python3
"""How much of a clip changes between small-face checks, outside the face (docs/profile.md,
"Searching only what changed, again"). A measurement, not a test; needs numpy.

    python3 scripts/changed_blocks.py ../shared/data/obama/s01.mp4 ../shared/data/obama/s01.openface.csv

For every 10th frame of a 1280x720 clip: the fraction of 16x16 blocks outside the face (its
landmarks' box, grown) whose mean absolute luma difference from the frame 10 before is above 2
and above 4 grey levels, and the share of the frame that the box around those blocks, grown by
64 px, covers.
"""
import csv
import subprocess
import sys

import numpy as np

W, H, B = 1280, 720, 16


def main():
    video, landmarks = sys.argv[1], sys.argv[2]
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", video, "-pix_fmt", "gray", "-f", "rawvideo", "-"],
        check=True, capture_output=True).stdout
    v = np.frombuffer(raw, dtype=np.uint8).reshape(-1, H, W).astype(np.int16)
    rows = list(csv.reader(open(landmarks)))
    head = [h.strip() for h in rows[0]]
    xi = [head.index(f"x_{i}") for i in range(68)]
    yi = [head.index(f"y_{i}") for i in range(68)]
    cy, cx = np.mgrid[0:H // B, 0:W // B] * B + B // 2
    print("| frame | blocks > 2 | blocks > 4 | box around > 2 | box around > 4 |")
    print("|---|---|---|---|---|")
    for n in range(10, len(v), 10):
        r = rows[1 + n]
        xs, ys = [float(r[i]) for i in xi], [float(r[i]) for i in yi]
        w, h = max(xs) - min(xs), max(ys) - min(ys)
        face = ((cx >= min(xs) - 0.3 * w) & (cx <= max(xs) + 0.3 * w)
                & (cy >= min(ys) - 0.45 * h) & (cy <= max(ys) + 0.1 * h))
        d = np.abs(v[n] - v[n - 10]).reshape(H // B, B, W // B, B).mean(axis=(1, 3))
        cells = []
        for t in (2, 4):
            changed = (d > t) & ~face
            by, bx = np.nonzero(changed)
            if len(bx) == 0:
                cells.append((changed[~face].mean(), 0.0))
                continue
            x0, x1 = max(bx.min() * B - 64, 0), min(bx.max() * B + B + 64, W)
            y0, y1 = max(by.min() * B - 64, 0), min(by.max() * B + B + 64, H)
            cells.append((changed[~face].mean(), (x1 - x0) * (y1 - y0) / (W * H)))
        print(f"| {n} | {cells[0][0]:.2f} | {cells[1][0]:.2f} | {cells[0][1]:.2f} | {cells[1][1]:.2f} |")


if __name__ == "__main__":
    main()
