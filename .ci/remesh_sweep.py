#!/usr/bin/env python3
"""Real-data remesh sweep: every mesh, coarser and finer, whole and by part, judged by the shared
tools (not by our own report), optionally beside the peer (Gmsh's discrete remesh, tri mode).

usage: remesh_sweep.py BIN TOOLS_DIR OUT_DIR FILE... [--factors 2,0.5] [--peer] [--peer-timeout S]
                       [--samples N] [--table OUT.md]

For each file, H = factor x the input's median element edge length (mesh_quality's size hint), and
for each of `whole` and `by part` (`--by-part`: part boundaries frozen):
  orphan-remesh remesh FILE -o OUT --size H [--by-part] --report R.json
then, with the shared tools' own reader and metrics (mesh_quality.py):
  - quality of the output (triangles: scaled Jacobian min / mean, min angle), edge length / H;
  - every output node on the input surface: exact point-to-triangle distance / bbox diagonal
    (to the input's triangles and either diagonal split of each quad);
  - the input's boundary nodes present in the output (boundary_preservation);
  - free-edge loops of the output = those of the input, and no fold / orientation flips added.
It FAILS (exit 1) on a broken invariant: the remesh command erred (exit not 0 or 3), a frozen or
hard node was not kept (report), a node off the surface (> 1e-9 of the diagonal; for STL output,
whose coordinates are float32, 2^-23 of the largest coordinate), boundary loops
changed, an output the tools cannot read. Quality below the issue's bars is reported in the table
(column `bars`), not failed: the table is the measurement.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def run(cmd, timeout):
    t = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        return p.returncode, time.perf_counter() - t, p.stdout, p.stderr
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - t, "", f"timeout after {timeout}s"


def nastran_fields(line):
    """Card name and data fields of a Nastran line (small, large or free field)."""
    line = line.rstrip("\r\n")
    if "," in line[:72]:
        f = [x.strip() for x in line.split(",")]
        return f[0].rstrip("*").upper(), f[1:]
    name = line[:8].strip().upper()
    w = 16 if name.endswith("*") else 8
    return name.rstrip("*"), [line[8 + w * i:8 + w * (i + 1)].strip() for i in range((72 - 8) // w)]


def dangling_element_loads(path):
    """PLOAD4 cards of a Nastran deck whose element id no element card defines (written
    apart from the library: first lines of cards only)."""
    elems, loads = set(), []
    for line in open(path, errors="replace"):
        if not line.strip() or line[0] in "$+* " or line.startswith("ENDDATA"):
            continue
        name, f = nastran_fields(line)
        if not f or not f[0]:
            continue
        if name.startswith("C") or name.startswith("RBE") or name in ("PLOTEL",):
            elems.add(f[0])
        elif name == "PLOAD4" and len(f) > 1:
            loads.append(f[1])
    return len(loads), [e for e in loads if e not in elems]


def fmt(x, nd=3):
    return "-" if x is None else (f"{x:.{nd}f}" if isinstance(x, float) else str(x))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("tools")
    ap.add_argument("out")
    ap.add_argument("files", nargs="+")
    ap.add_argument("--factors", default="2,0.5")
    ap.add_argument("--peer", action="store_true")
    ap.add_argument("--peer-timeout", type=float, default=120.0)
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--table", default=None)
    a = ap.parse_args()
    sys.path.insert(0, a.tools)
    import numpy as np
    import mesh_quality as mq
    from surfmesh_io import read_mesh

    os.makedirs(a.out, exist_ok=True)
    factors = [float(x) for x in a.factors.split(",")]
    rows, fail = [], False
    header = ("| file | H (×median) | mode | result | elements in → out | tri SJ min / mean | min angle | "
              "edge/H mean | node dist / diag | boundary nodes kept | frozen kept | hard kept | "
              "time | bars | peer tri SJ min / mean | peer elements | peer time |")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for f in a.files:
        name = os.path.basename(f)
        try:
            ref = read_mesh(f)
        except Exception as ex:  # the tools cannot read it: not ours to judge
            print(f"{name}: the shared tools cannot read it ({ex}); skipped")
            continue
        hint = mq.input_size_hint(ref) or {}
        median = hint.get("median_edge_length")
        if not median:
            print(f"{name}: no edges; skipped")
            continue
        # the input surface: its triangles and both diagonal splits of every quad (a warped quad
        # has no single flat surface; orphan-remesh splits each on its better diagonal, the
        # tools' triangulation always on the first)
        q = ref.quads
        both = np.vstack([ref.tris, q[:, [0, 1, 2]], q[:, [0, 2, 3]], q[:, [0, 1, 3]], q[:, [1, 2, 3]]]) \
            if len(q) else ref.tris
        surf = mq.TriSurface(ref.points, both.astype(np.int64))
        diag = ref.bbox_diag()
        bxyz, bed = mq.ref_boundary(ref)
        ref_topo, _ = mq.topology_checks(ref, 1e-9 * diag)
        ext = os.path.splitext(name)[1]
        for fac in factors:
            h = fac * median
            peer = None
            if a.peer:
                pj = os.path.join(a.out, f"{name}.h{fac:g}.peer.json")
                code, dt, _, err = run([sys.executable, os.path.join(a.tools, "peer_gmsh.py"), f, "--size", f"{h:.6g}",
                                        "--modes", "tri", "--timeout", str(a.peer_timeout), "--samples",
                                        str(a.samples), "--outdir", os.path.join(a.out, "peer"),
                                        "--formats", "obj", "--json-out", pj], a.peer_timeout + 600)
                try:
                    m = json.load(open(pj))["modes"][0]
                    q = m.get("quality", {}).get("triangles", {}).get("scaled_jacobian", {})
                    t = m.get("times_s", {}).get("remesh_total")
                    peer = {"status": m.get("status"), "min": q.get("min"), "mean": q.get("mean"),
                            "elements": m.get("counts", {}).get("elements"),
                            "time": t if m.get("status", "").startswith("ok") else m.get("wall_s_including_process"),
                            "error": m.get("error")}
                except Exception as ex:
                    peer = {"status": "no result", "error": f"{ex}; {err[-200:]}"}
            for mode in ("whole", "by part"):
                tag = f"{name}.h{fac:g}.{'whole' if mode == 'whole' else 'bypart'}"
                out = os.path.join(a.out, tag + ext)
                rep = os.path.join(a.out, tag + ".report.json")
                cmd = [a.bin, "remesh", f, "-o", out, "--size", f"{h:.6g}", "--report", rep]
                if mode == "by part":
                    cmd.append("--by-part")
                code, dt, so, se = run(cmd, a.timeout)
                row = {"file": name, "fac": fac, "h": h, "mode": mode, "time": dt}
                problems = []
                if code not in (0, 3):
                    problems.append(f"remesh exit {code}: {se.strip()[-300:]}")
                    row["result"] = "ERROR"
                else:
                    r = json.load(open(rep))
                    row["result"] = r["result"]
                    row["in"] = r["counts"]["patch_elements"]
                    row["frozen"] = f"{r['frozen_nodes']['kept']}/{r['frozen_nodes']['total']}"
                    row["hard"] = f"{r['hard_nodes']['kept']}/{r['hard_nodes']['total']}"
                    if r["frozen_nodes"]["kept"] != r["frozen_nodes"]["total"]:
                        problems.append("frozen nodes lost")
                    if r["hard_nodes"]["kept"] != r["hard_nodes"]["total"]:
                        problems.append("hard nodes lost")
                    if ext.lower() in (".bdf", ".dat", ".nas", ".blk", ".bulk", ".fem"):
                        n_loads, dangling = dangling_element_loads(out)
                        if dangling:
                            problems.append(f"{len(dangling)} of {n_loads} PLOAD4 name no element (e.g. {dangling[0]})")
                        elif n_loads:
                            print(f"  {tag}: {n_loads} PLOAD4 cards, each on an element of the output")
                    failed = [x for x in r["faces"] if x["status"] != "ok"]
                    if failed:
                        row["failed_faces"] = len(failed)
                        print(f"  {tag}: {len(failed)} faces not remeshed, e.g. face {failed[0]['id']}: "
                              f"{failed[0]['status'][:200]}")
                    try:
                        m = read_mesh(out)
                    except Exception as ex:
                        problems.append(f"the shared tools cannot read the output: {ex}")
                        m = None
                    if m is not None:
                        q = mq.evaluate(m, h=h, ref=None, fidelity_on=False)
                        row["out"] = q["counts"]["elements"]
                        sj = q.get("triangles", {}).get("scaled_jacobian") or {}
                        row["sj_min"], row["sj_mean"] = sj.get("min"), sj.get("mean")
                        ang = q.get("triangles", {}).get("min_angle_deg") or {}
                        row["min_angle"] = ang.get("min")
                        rel = (q.get("edge_length") or {}).get("rel") or {}
                        row["edge_rel"] = rel.get("mean")
                        used = m.points[m.used_mask()]
                        d = surf.distance(used)
                        row["dist"] = float(d.max() / diag) if len(d) else 0.0
                        # STL stores float32 coordinates: 2^-24 of the largest coordinate
                        dist_tol = 1e-9 if ext.lower() != ".stl" else max(1e-9, 2.0 ** -23 * float(np.abs(ref.points).max()) / diag)
                        if row["dist"] > dist_tol:
                            problems.append(f"a node is {row['dist']:.2e} of the diagonal off the input surface")
                        bp = mq.boundary_preservation(m, bxyz, 1e-9 * diag, bed)
                        kept = bp.get("n_exact", bp.get("n_within_tol"))
                        row["bnodes"] = f"{kept}/{bp.get('n_given')}" if bp.get("n_given") else "-"
                        topo = q["topology"]
                        if topo["boundary_loops"] != ref_topo["boundary_loops"]:
                            problems.append(f"boundary loops {ref_topo['boundary_loops']} -> {topo['boundary_loops']}")
                        # folds (dihedral > 150 degrees) are the input's own fold lines and
                        # T-junctions: their edge count scales with the resolution along them
                        # (median / H) and with the edges along non-manifold lines
                        ratio = max(1.0, median / h,
                                    topo.get("non_manifold_edges", 0) / max(1, ref_topo.get("non_manifold_edges", 0)))
                        if topo.get("fold_edges_gt_150deg", 0) > ref_topo.get("fold_edges_gt_150deg", 0) * ratio * 1.1 + 2:
                            problems.append(f"folds {ref_topo.get('fold_edges_gt_150deg')} -> {topo.get('fold_edges_gt_150deg')}")
                        bars = []
                        if row["sj_min"] is not None and row["sj_min"] < 0.5:
                            bars.append("min<0.5")
                        if row["sj_mean"] is not None and row["sj_mean"] < 0.9:
                            bars.append("mean<0.9")
                        if peer and peer.get("min") is not None and row["sj_min"] is not None:
                            if row["sj_min"] < peer["min"] or row["sj_mean"] < peer["mean"]:
                                bars.append("below peer")
                        row["bars"] = ",".join(bars) or "met"
                if problems:
                    fail = True
                    row["bars"] = "FAIL: " + "; ".join(problems)
                row["peer"] = peer
                rows.append(row)
                pe = peer or {}
                peer_sj = (f"{fmt(pe.get('min'))} / {fmt(pe.get('mean'))}" if pe.get("min") is not None
                           else (pe.get("status") or "-") if peer else "-")
                dist = f"{row['dist']:.1e}" if "dist" in row else "-"
                line = (f"| {name} | {fmt(h, 4)} ({fac:g}) | {mode} | {row.get('result')} | "
                        f"{fmt(row.get('in'))} → {fmt(row.get('out'))} | {fmt(row.get('sj_min'))} / "
                        f"{fmt(row.get('sj_mean'))} | {fmt(row.get('min_angle'), 1)} | "
                        f"{fmt(row.get('edge_rel'))} | {dist} | ")
                line += (f"{row.get('bnodes', '-')} | {row.get('frozen', '-')} | {row.get('hard', '-')} | "
                         f"{dt:.2f} s | {row.get('bars', '-')} | {peer_sj} | {fmt(pe.get('elements'))} | "
                         f"{fmt(pe.get('time'), 1) + ' s' if pe.get('time') is not None else '-'} |")
                print(line, flush=True)
    if a.table:
        with open(a.table, "w") as fh:
            json.dump(rows, fh, indent=1)
    if fail:
        print("remesh sweep FAILED")
        sys.exit(1)
    print("remesh sweep passed")


if __name__ == "__main__":
    main()
