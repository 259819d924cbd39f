#!/usr/bin/env python3
"""The peer's partition: Gmsh classifySurfaces (angle 40°, boundary, for reparametrization,
curve angle 180°) + createGeometry on a mesh without CAD, as peer_gmsh.py does before it meshes.

usage: peer_partition.py TOOLS_DIR MESH [--angle 40] [--timeout 300]
Prints one JSON line: surfaces, curves, points after classify, and the seconds of both phases
(a timeout or crash is reported, not raised). Needs the `gmsh` Python package.
"""
import argparse
import json
import math
import multiprocessing as mp
import sys
import time


def work(tools, mesh, angle, q):
    sys.path.insert(0, tools)
    import gmsh
    from surfmesh_io import read_mesh
    r = {"file": mesh.split("/")[-1]}
    try:
        ref = read_mesh(mesh).compact()
        tri = ref.triangulated()
        gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add("peer")
        s = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, s, list(range(1, len(ref.points) + 1)), ref.points.ravel().tolist())
        gmsh.model.mesh.addElementsByType(s, 2, [], (tri + 1).ravel().tolist())
        t = time.perf_counter()
        gmsh.model.mesh.classifySurfaces(angle * math.pi / 180, True, True, math.pi)
        r["classify_s"] = round(time.perf_counter() - t, 4)
        r["surfaces"] = len(gmsh.model.getEntities(2))
        r["curves"] = len(gmsh.model.getEntities(1))
        r["points"] = len(gmsh.model.getEntities(0))
        t = time.perf_counter()
        gmsh.model.mesh.createGeometry()
        r["create_geometry_s"] = round(time.perf_counter() - t, 4)
        r["surfaces_after_create_geometry"] = len(gmsh.model.getEntities(2))
        r["status"] = "ok"
    except Exception as ex:
        r["status"] = f"failed: {type(ex).__name__}: {ex}"
    q.put(r)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("tools")
    ap.add_argument("mesh")
    ap.add_argument("--angle", type=float, default=40.0)
    ap.add_argument("--timeout", type=float, default=300.0)
    a = ap.parse_args()
    q = mp.Queue()
    p = mp.Process(target=work, args=(a.tools, a.mesh, a.angle, q))
    t0 = time.perf_counter()
    p.start()
    p.join(a.timeout)
    if p.is_alive():
        p.kill()
        print(json.dumps({"file": a.mesh.split("/")[-1], "status": f"timeout after {a.timeout:g} s"}))
        return
    r = q.get() if not q.empty() else {"file": a.mesh.split("/")[-1], "status": f"crashed (exit {p.exitcode})"}
    r["wall_s"] = round(time.perf_counter() - t0, 3)
    print(json.dumps(r))


if __name__ == "__main__":
    main()
