"""RMS height of the Rosensweig layer's surface by ring of the dish.

Usage: rosensweig_rings.py RUN.mcap [T0]
Reads /sph/particles of each recorded frame from T0 (s) on; the surface
height of each 1 mm column (x, y) is its top-most particle's z; prints, per
frame, the RMS of those heights about each ring's mean, in spacings of
1 mm, for the rings 0-10, 10-20, 20-30, 30-41 and 41-45 mm from the axis
(docs/rosensweig.md, "The field held above onset"). A ring over a beach
includes the slope's own profile.
"""

import sys

import numpy as np

from tip_flow import clouds

SPACING = 0.001
EDGES = [0, 0.010, 0.020, 0.030, 0.041, 0.045]


def main(path, t0=0.0):
    parts = clouds(path, "/sph/particles")
    print("t s   " + "  ".join(f"{a*1e3:.0f}-{b*1e3:.0f}" for a, b in zip(EDGES, EDGES[1:])))
    for t in sorted(parts):
        if t / 1e9 < t0:
            continue
        p = parts[t]
        i = np.floor(p["x"] / SPACING).astype(int)
        j = np.floor(p["y"] / SPACING).astype(int)
        key = i * 100000 + j
        order = np.lexsort((p["z"], key))
        k = key[order]
        last = np.r_[k[1:] != k[:-1], True]
        top = p["z"][order][last]
        r = np.hypot((i[order][last] + 0.5) * SPACING, (j[order][last] + 0.5) * SPACING)
        row = []
        for a, b in zip(EDGES, EDGES[1:]):
            h = top[(r >= a) & (r < b)]
            row.append(np.sqrt(np.mean((h - h.mean()) ** 2)) / SPACING if len(h) > 3 else float("nan"))
        print(f"{t / 1e9:.3f} " + "  ".join(f"{v:5.2f}" for v in row))


if __name__ == "__main__":
    main(sys.argv[1], *(float(a) for a in sys.argv[2:3]))
