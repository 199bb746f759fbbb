#!/usr/bin/env python3
"""How much of a clip changes between small-face checks, outside the face (docs/profile.md,
"Searching only what changed, again"). A measurement, not a test; needs numpy.

    python3 scripts/changed_blocks.py ../shared/data/obama/s01.mp4 ../shared/data/obama/s01.openface.csv

For every 10th frame of a 1280x720 clip: the fraction of 16x16 blocks outside the face (its
landmarks' box, grown) whose mean absolute luma difference from the frame 10 before is above 2
and above 4 grey levels, and the share of the frame that the box around those blocks, grown by
64 px, covers. Then, without a landmark file (`-` for it: the face is not left out), the regions
searched apart: components of changed blocks against each block's reference (its luma when it was
last searched), 8-connected, single blocks dropped as noise, each grown by 64 px, overlapping ones
merged; the share of the frame they cover, and how many.
"""
import csv
import subprocess
import sys

import numpy as np

W, H, B = 1280, 720, 16


def components(mask):
    """Labels of the 8-connected components of a boolean grid."""
    lab = np.zeros(mask.shape, int)
    n = 0
    for y, x in zip(*np.nonzero(mask)):
        if lab[y, x]:
            continue
        n += 1
        lab[y, x] = n
        stack = [(y, x)]
        while stack:
            cy, cx = stack.pop()
            for yy in range(cy - 1, cy + 2):
                for xx in range(cx - 1, cx + 2):
                    if (0 <= yy < mask.shape[0] and 0 <= xx < mask.shape[1] and mask[yy, xx]
                            and not lab[yy, xx]):
                        lab[yy, xx] = n
                        stack.append((yy, xx))
    return lab, n


def regions(changed, margin=64):
    lab, n = components(changed)
    rs = []
    for k in range(1, n + 1):
        ys, xs = np.nonzero(lab == k)
        if len(xs) < 2:
            continue
        rs.append([max(xs.min() * B - margin, 0), max(ys.min() * B - margin, 0),
                   min(xs.max() * B + B + margin, W), min(ys.max() * B + B + margin, H)])
    merged = True
    while merged:
        merged = False
        for i in range(len(rs)):
            for j in range(i + 1, len(rs)):
                a, b = rs[i], rs[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    rs[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])]
                    del rs[j]
                    merged = True
                    break
            if merged:
                break
    return rs


def apart(v):
    for t in (2, 4):
        ref = v[0].copy()
        cells = []
        for n in range(10, len(v), 10):
            d = np.abs(v[n] - ref).reshape(H // B, B, W // B, B).mean(axis=(1, 3))
            rs = regions(d > t)
            for r in rs:
                ref[r[1]:r[3], r[0]:r[2]] = v[n][r[1]:r[3], r[0]:r[2]]
            cells.append(f"{sum((r[2] - r[0]) * (r[3] - r[1]) for r in rs) / (W * H):.2f} ({len(rs)})")
        print(f"regions apart, > {t} grey levels: " + ", ".join(cells))


def main():
    video, landmarks = sys.argv[1], sys.argv[2]
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", video, "-pix_fmt", "gray", "-f", "rawvideo", "-"],
        check=True, capture_output=True).stdout
    v = np.frombuffer(raw, dtype=np.uint8).reshape(-1, H, W).astype(np.int16)
    if landmarks == "-":
        apart(v)
        return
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
