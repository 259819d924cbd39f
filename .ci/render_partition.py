#!/usr/bin/env python3
"""Render a `partition --vtk` file to PNG: facets coloured by FaceId, feature edges by class.

usage: render_partition.py IN.vtk OUT.png [--elev E] [--azim A] [--title T]
Needs numpy + matplotlib (the tools venv).
"""
import argparse
import os
import sys

import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from mpl_toolkits.mplot3d.art3d import Poly3DCollection, Line3DCollection

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import vtk_legacy  # noqa: E402

CLASS = {1: ("u_strong", "red"), 2: ("l_strong", "blue"), 3: ("clue", "orange"), 4: ("free", "black"),
         5: ("frozen", "magenta"), 6: ("non_manifold", "lime"), 7: ("part_change", "cyan"), 8: ("cut", "yellow")}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("vtk")
    ap.add_argument("out")
    ap.add_argument("--elev", type=float, default=30)
    ap.add_argument("--azim", type=float, default=-60)
    ap.add_argument("--title", default=None)
    a = ap.parse_args()
    pts, cells, data = vtk_legacy.read(a.vtk)
    face = data["FaceId"].astype(int)
    cls = data["FeatureClass"].astype(int)
    tris = [c for c, f in zip(cells, face) if f >= 0]
    tface = face[face >= 0]
    rng = np.random.default_rng(7)
    pal = rng.uniform(0.25, 0.95, size=(max(tface.max() + 1, 1), 3))
    fig = plt.figure(figsize=(10, 8), dpi=110)
    ax = fig.add_subplot(111, projection="3d")
    pc = Poly3DCollection([pts[t] for t in tris], facecolors=pal[tface], edgecolors="none", linewidths=0)
    ax.add_collection3d(pc)
    for k, (name, col) in CLASS.items():
        segs = [pts[c] for c, q in zip(cells, cls) if q == k]
        if segs:
            ax.add_collection3d(Line3DCollection(segs, colors=col, linewidths=1.2, label=f"{name} ({len(segs)})"))
    lo, hi = pts.min(0), pts.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r); ax.set_ylim(c[1] - r, c[1] + r); ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=a.elev, azim=a.azim)
    ax.set_axis_off()
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(a.title or f"{a.vtk}: {tface.max() + 1} faces")
    fig.tight_layout()
    fig.savefig(a.out)


if __name__ == "__main__":
    main()
