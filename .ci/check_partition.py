#!/usr/bin/env python3
"""Independent check of `orphan-remesh partition --vtk` against the input mesh.

usage: check_partition.py SURFMESH_IO_DIR MESH PARTITION.vtk [--angle 40] [--margin 5]

Reads MESH with the shared tools' own reader (surfmesh_io, not our Rust code), computes the
dihedral angle of every element edge with two elements from the element normals (quads: the
normal of the two diagonals' cross product), and checks against the partition picture:
  * every triangle of the picture has a face id (every facet is in a face);
  * every element edge sharper than ANGLE + MARGIN degrees is a feature line of the picture
    (sharp input features survive as edge chains), except those the partitioner pruned as
    scars (allowed up to the JSON's scars_pruned when --scars N is given);
  * every free edge of the input is a feature line.
Prints one line of counts; exit 1 on a failed check.
"""
import argparse
import sys

import os

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import vtk_legacy  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("tools")
    ap.add_argument("mesh")
    ap.add_argument("vtk")
    ap.add_argument("--angle", type=float, default=40.0)
    ap.add_argument("--margin", type=float, default=5.0)
    ap.add_argument("--scars", type=int, default=0)
    a = ap.parse_args()
    sys.path.insert(0, a.tools)
    import surfmesh_io

    m = surfmesh_io.read_mesh(a.mesh)
    pts = np.asarray(m.points, float)
    elems = [list(t) for t in np.asarray(m.tris).reshape(-1, 3)] + [list(q) for q in np.asarray(m.quads).reshape(-1, 4)]
    vtk_pts, cells, data = vtk_legacy.read(a.vtk)
    face, cls = data["FaceId"].astype(int), data["FeatureClass"].astype(int)
    ok = True
    tri_no_face = int(sum(1 for c, f, k in zip(cells, face, cls) if len(c) == 3 and f < 0))
    if tri_no_face:
        ok = False
    # our picture's points are the view's nodes (label-sorted, used only): map by coordinates
    lines_xyz = set()
    key = lambda p: (round(p[0], 6), round(p[1], 6), round(p[2], 6))
    for c, k in zip(cells, cls):
        if len(c) == 2 and k > 0:
            lines_xyz.add(frozenset((key(vtk_pts[c[0]]), key(vtk_pts[c[1]]))))
    # element normals and edges
    normals = []
    for e in elems:
        p = pts[e]
        if len(e) == 3:
            n = np.cross(p[1] - p[0], p[2] - p[0])
        else:
            n = np.cross(p[2] - p[0], p[3] - p[1])
        ln = np.linalg.norm(n)
        normals.append(n / ln if ln > 0 else n)
    edges = {}
    for ei, e in enumerate(elems):
        k = len(e)
        for s in range(k):
            u, v = e[s], e[(s + 1) % k]
            if u == v:
                continue
            edges.setdefault((min(u, v), max(u, v)), []).append((ei, u))
    sharp = missing = free = free_missing = 0
    for (u, v), uses in edges.items():
        ek = frozenset((key(pts[u]), key(pts[v])))
        if len(uses) == 1:
            free += 1
            if ek not in lines_xyz:
                free_missing += 1
            continue
        if len(uses) != 2:
            continue
        (e0, s0), (e1, s1) = uses
        n0, n1 = normals[e0], normals[e1]
        if s0 == s1:  # same direction: inconsistent orientation
            n1 = -n1
        ang = np.degrees(np.arctan2(np.linalg.norm(np.cross(n0, n1)), np.dot(n0, n1)))
        if ang >= a.angle + a.margin:
            sharp += 1
            if ek not in lines_xyz:
                missing += 1
    if missing > a.scars or free_missing:
        ok = False
    print(f"{a.mesh.split('/')[-1]}: facets without face {tri_no_face}; sharp edges (>= {a.angle + a.margin:g} deg) {sharp}, "
          f"not feature lines {missing} (scars pruned {a.scars}); free edges {free}, not feature lines {free_missing}: "
          f"{'ok' if ok else 'FAIL'}")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
