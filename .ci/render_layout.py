#!/usr/bin/env python3
"""Render a `flatten --vtk` layout file (2D domains side by side) to PNG, coloured by a cell field.

usage: render_layout.py IN.vtk OUT.png [--field Conformal|Area|FaceId] [--title T]
Needs numpy + matplotlib (the tools venv).
"""
import argparse
import os
import sys

import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.collections import PolyCollection

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import vtk_legacy  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("vtk")
    ap.add_argument("out")
    ap.add_argument("--field", default="Conformal")
    ap.add_argument("--title", default=None)
    a = ap.parse_args()
    pts, cells, data = vtk_legacy.read(a.vtk)
    pts, cells = pts[:, :2], np.array(cells)
    v = data[a.field]
    fig, ax = plt.subplots(figsize=(12, 9), dpi=110)
    pc = PolyCollection(pts[cells], array=v, cmap="viridis", edgecolors="k", linewidths=0.05)
    if a.field == "Conformal":
        pc.set_clim(1.0, max(1.1, float(np.nanmax(v))))
    ax.add_collection(pc)
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_axis_off()
    fig.colorbar(pc, ax=ax, shrink=0.6, label=a.field)
    ax.set_title(a.title or a.vtk)
    fig.tight_layout()
    fig.savefig(a.out)


if __name__ == "__main__":
    main()
