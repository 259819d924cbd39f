#!/usr/bin/env python3
"""Real-data remesh sweep: every mesh, coarser and finer, whole and by part, judged by the shared
tools (not by our own report), optionally beside the peer (Gmsh's discrete remesh, tri mode); then
the same in quad-dominant mode (`--element quad`) beside Gmsh's Blossom recombination, and all-quad
(`--element quad-only`) beside Gmsh's all-quad subdivision.

usage: remesh_sweep.py BIN TOOLS_DIR OUT_DIR FILE... [--factors 2,0.5] [--quad-factors 1,0.5]
                       [--quad-only-factors 1,0.5] [--peer] [--peer-timeout S] [--samples N]
                       [--table OUT.json]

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

Quad section (second table; `--quad-factors ""` skips it): for each quad factor (default 1 and 0.5,
the issue's table) and each mode, `orphan-remesh remesh ... --element quad`; a plain-mesh input
(STL, OFF, OBJ) is written as OBJ (STL cannot hold quads), a deck in its own format. The same
invariants fail the sweep; the quad-dominant bars (>= 98 % quads, quad scaled Jacobian min >= 0.4
and mean >= 0.9) and the comparison with the peer (`peer_gmsh.py --modes quad_blossom`) are
reported in `bars`, not failed.

All-quad section (third table; `--quad-only-factors ""` skips it): the same with `--element
quad-only`, beside Gmsh's all-quad subdivision (`quad_subdiv`: Blossom at 2H, then every element
split into quads); bars 100 % quads, quad scaled Jacobian min >= 0.3 and mean >= 0.85.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

NASTRAN_EXTS = (".bdf", ".dat", ".nas", ".blk", ".bulk", ".fem")
PLAIN_EXTS = (".stl", ".off", ".obj")   # plain meshes: written in the output extension's format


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


def prepare(f, np, mq, read_mesh):
    """The input as the shared tools see it: its surface (to measure node distances against),
    median edge length, boundary nodes and edges, topology; None (and a note) if not judgeable."""
    name = os.path.basename(f)
    try:
        ref = read_mesh(f)
    except Exception as ex:  # the tools cannot read it: not ours to judge
        print(f"{name}: the shared tools cannot read it ({ex}); skipped")
        return None
    hint = mq.input_size_hint(ref) or {}
    median = hint.get("median_edge_length")
    if not median:
        print(f"{name}: no edges; skipped")
        return None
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
    return {"ref": ref, "median": median, "surf": surf, "diag": diag, "bxyz": bxyz, "bed": bed,
            "ref_topo": ref_topo}


def run_peer(a, f, name, h, fac, gmsh_mode):
    """peer_gmsh.py in one mode at size h: status, SJ min / mean of the mode's elements
    (triangles for tri, quads for quad_blossom), counts, time (None when the peer is off)."""
    if not a.peer:
        return None
    suffix = "peer" if gmsh_mode == "tri" else f"peer.{gmsh_mode}"
    pj = os.path.join(a.out, f"{name}.h{fac:g}.{suffix}.json")
    code, dt, _, err = run([sys.executable, os.path.join(a.tools, "peer_gmsh.py"), f, "--size", f"{h:.6g}",
                            "--modes", gmsh_mode, "--timeout", str(a.peer_timeout), "--samples",
                            str(a.samples), "--outdir", os.path.join(a.out, "peer"),
                            "--formats", "obj", "--json-out", pj], a.peer_timeout + 600)
    kind = "triangles" if gmsh_mode == "tri" else "quads"
    try:
        m = json.load(open(pj))["modes"][0]
        q = (m.get("quality") or {}).get(kind, {}).get("scaled_jacobian", {})
        t = (m.get("times_s") or {}).get("remesh_total")
        counts = m.get("counts") or {}
        peer = {"status": m.get("status"), "min": q.get("min"), "mean": q.get("mean"),
                "elements": counts.get("elements"),
                "time": t if (m.get("status") or "").startswith("ok") else m.get("wall_s_including_process"),
                "error": m.get("error")}
        if gmsh_mode != "tri":
            peer.update({"quads": counts.get("quads"), "triangles": counts.get("triangles"),
                         "quad_fraction": counts.get("quad_fraction")})
    except Exception as ex:
        peer = {"status": "no result", "error": f"{ex}; {err[-200:]}"}
    return peer


def judge(a, f, prep, h, cmd, out, rep, tag, np, mq, read_mesh):
    """Run one remesh command and check the invariants on its output with the shared tools.
    Returns (row fields, problems, the tools' quality of the output or None)."""
    ext_out = os.path.splitext(out)[1].lower()
    median, surf, diag, ref, ref_topo = prep["median"], prep["surf"], prep["diag"], prep["ref"], prep["ref_topo"]
    code, dt, so, se = run(cmd, a.timeout)
    row = {"time": dt}
    problems = []
    q = None
    if code not in (0, 3):
        problems.append(f"remesh exit {code}: {se.strip()[-300:]}")
        row["result"] = "ERROR"
        return row, problems, q
    r = json.load(open(rep))
    row["result"] = r["result"]
    row["in"] = r["counts"]["patch_elements"]
    row["frozen"] = f"{r['frozen_nodes']['kept']}/{r['frozen_nodes']['total']}"
    row["hard"] = f"{r['hard_nodes']['kept']}/{r['hard_nodes']['total']}"
    if r["frozen_nodes"]["kept"] != r["frozen_nodes"]["total"]:
        problems.append("frozen nodes lost")
    if r["hard_nodes"]["kept"] != r["hard_nodes"]["total"]:
        problems.append("hard nodes lost")
    if ext_out in NASTRAN_EXTS:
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
        return row, problems, q
    q = mq.evaluate(m, h=h, ref=None, fidelity_on=False)
    row["out"] = q["counts"]["elements"]
    rel = (q.get("edge_length") or {}).get("rel") or {}
    row["edge_rel"] = rel.get("mean")
    used = m.points[m.used_mask()]
    d = surf.distance(used)
    row["dist"] = float(d.max() / diag) if len(d) else 0.0
    # STL stores float32 coordinates: 2^-24 of the largest coordinate
    dist_tol = 1e-9 if ext_out != ".stl" else max(1e-9, 2.0 ** -23 * float(np.abs(ref.points).max()) / diag)
    if row["dist"] > dist_tol:
        problems.append(f"a node is {row['dist']:.2e} of the diagonal off the input surface")
    bp = mq.boundary_preservation(m, prep["bxyz"], 1e-9 * diag, prep["bed"])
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
    return row, problems, q


def peer_time(pe):
    return f"{fmt(pe.get('time'), 1)} s" if pe.get("time") is not None else "-"


def tri_sweep(a, files, preps, factors, np, mq, read_mesh):
    rows, fail = [], False
    header = ("| file | H (×median) | mode | result | elements in → out | tri SJ min / mean | min angle | "
              "edge/H mean | node dist / diag | boundary nodes kept | frozen kept | hard kept | "
              "time | bars | peer tri SJ min / mean | peer elements | peer time |")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for f in files:
        name = os.path.basename(f)
        prep = preps.get(f)
        if prep is None:
            continue
        ext = os.path.splitext(name)[1]
        for fac in factors:
            h = fac * prep["median"]
            peer = run_peer(a, f, name, h, fac, "tri")
            for mode in ("whole", "by part"):
                tag = f"{name}.h{fac:g}.{'whole' if mode == 'whole' else 'bypart'}"
                out = os.path.join(a.out, tag + ext)
                rep = os.path.join(a.out, tag + ".report.json")
                cmd = [a.bin, "remesh", f, "-o", out, "--size", f"{h:.6g}", "--report", rep]
                if mode == "by part":
                    cmd.append("--by-part")
                row = {"file": name, "fac": fac, "h": h, "mode": mode}
                got, problems, q = judge(a, f, prep, h, cmd, out, rep, tag, np, mq, read_mesh)
                row.update(got)
                dt = row["time"]
                if q is not None:
                    sj = q.get("triangles", {}).get("scaled_jacobian") or {}
                    row["sj_min"], row["sj_mean"] = sj.get("min"), sj.get("mean")
                    ang = q.get("triangles", {}).get("min_angle_deg") or {}
                    row["min_angle"] = ang.get("min")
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
                         f"{peer_time(pe)} |")
                print(line, flush=True)
    return rows, fail


# per quad element type: its title, the peer's mode, and the bars (quad share, quad SJ min, mean)
QUAD_KINDS = {
    "quad": ("Quad-dominant remesh (`--element quad`)", "quad_blossom", (0.98, 0.4, 0.9)),
    "quad-only": ("All-quad remesh (`--element quad-only`)", "quad_subdiv", (1.0, 0.3, 0.85)),
}


def quad_sweep(a, files, preps, factors, np, mq, read_mesh, element="quad"):
    rows, fail = [], False
    title, peer_mode, (bar_qf, bar_min, bar_mean) = QUAD_KINDS[element]
    print()
    print(f"{title} at H = {' and '.join(f'{x:g}×' for x in factors)} the median "
          f"edge length, whole and by part, judged by the shared tools"
          f"{f', beside the peer (Gmsh {peer_mode})' if a.peer else ''}; bars: >= {100 * bar_qf:g} % quads, "
          f"quad SJ min >= {bar_min:g}, mean >= {bar_mean:g} (reported, not failed)")
    print()
    header = ("| file | H (×median) | mode | result | elements in → out | quads / triangles | quad % | "
              "quad SJ min / mean | tri SJ min / mean | quad warpage max | node dist / diag | "
              "boundary nodes kept | frozen kept | hard kept | time | bars | peer quad SJ min / mean | "
              "peer quad % | peer elements | peer time |")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for f in files:
        name = os.path.basename(f)
        prep = preps.get(f)
        if prep is None:
            continue
        ext = os.path.splitext(name)[1]
        ext_out = ".obj" if ext.lower() in PLAIN_EXTS else ext   # STL holds no quads
        for fac in factors:
            h = fac * prep["median"]
            peer = run_peer(a, f, name, h, fac, peer_mode)
            for mode in ("whole", "by part"):
                tag = f"{name}.{element}.h{fac:g}.{'whole' if mode == 'whole' else 'bypart'}"
                out = os.path.join(a.out, tag + ext_out)
                rep = os.path.join(a.out, tag + ".report.json")
                cmd = [a.bin, "remesh", f, "-o", out, "--size", f"{h:.6g}", "--element", element,
                       "--report", rep]
                if mode == "by part":
                    cmd.append("--by-part")
                row = {"element": element, "file": name, "fac": fac, "h": h, "mode": mode}
                got, problems, q = judge(a, f, prep, h, cmd, out, rep, tag, np, mq, read_mesh)
                row.update(got)
                dt = row["time"]
                if q is not None:
                    c = q["counts"]
                    row["quads"], row["tris"] = c.get("quads"), c.get("triangles")
                    row["quad_fraction"] = c.get("quad_fraction")
                    qq = q.get("quads") or {}
                    sj = qq.get("scaled_jacobian") or {}
                    row["q_sj_min"], row["q_sj_mean"] = sj.get("min"), sj.get("mean")
                    row["warp_max"] = (qq.get("warpage_deg") or {}).get("max")
                    tsj = (q.get("triangles") or {}).get("scaled_jacobian") or {}
                    row["t_sj_min"], row["t_sj_mean"] = tsj.get("min"), tsj.get("mean")
                    bars = []
                    qf = row["quad_fraction"]
                    if qf is None or qf < bar_qf:
                        bars.append(f"quads<{100 * bar_qf:g}%")
                    if row["q_sj_min"] is not None and row["q_sj_min"] < bar_min:
                        bars.append(f"min<{bar_min:g}")
                    if row["q_sj_mean"] is not None and row["q_sj_mean"] < bar_mean:
                        bars.append(f"mean<{bar_mean:g}")
                    if peer and peer.get("min") is not None and row["q_sj_min"] is not None:
                        if row["q_sj_min"] < peer["min"] or row["q_sj_mean"] < peer["mean"]:
                            bars.append("below peer")
                        if qf is not None and peer.get("quad_fraction") is not None and qf < peer["quad_fraction"]:
                            bars.append("fewer quads than peer")
                    row["bars"] = ",".join(bars) or "met"
                if problems:
                    fail = True
                    row["bars"] = "FAIL: " + "; ".join(problems)
                row["peer"] = peer
                rows.append(row)
                pe = peer or {}
                peer_sj = (f"{fmt(pe.get('min'))} / {fmt(pe.get('mean'))}" if pe.get("min") is not None
                           else (pe.get("status") or "-") if peer else "-")
                peer_qf = pe.get("quad_fraction")
                dist = f"{row['dist']:.1e}" if "dist" in row else "-"
                qf = row.get("quad_fraction")
                line = (f"| {name} | {fmt(h, 4)} ({fac:g}) | {mode} | {row.get('result')} | "
                        f"{fmt(row.get('in'))} → {fmt(row.get('out'))} | {fmt(row.get('quads'))} / "
                        f"{fmt(row.get('tris'))} | {fmt(100 * qf, 1) if qf is not None else '-'} | "
                        f"{fmt(row.get('q_sj_min'))} / {fmt(row.get('q_sj_mean'))} | "
                        f"{fmt(row.get('t_sj_min'))} / {fmt(row.get('t_sj_mean'))} | "
                        f"{fmt(row.get('warp_max'), 1)} | {dist} | ")
                line += (f"{row.get('bnodes', '-')} | {row.get('frozen', '-')} | {row.get('hard', '-')} | "
                         f"{dt:.2f} s | {row.get('bars', '-')} | {peer_sj} | "
                         f"{fmt(100 * peer_qf, 1) if peer_qf is not None else '-'} | "
                         f"{fmt(pe.get('elements'))} | {peer_time(pe)} |")
                print(line, flush=True)
    return rows, fail


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("tools")
    ap.add_argument("out")
    ap.add_argument("files", nargs="+")
    ap.add_argument("--factors", default="2,0.5")
    ap.add_argument("--quad-factors", default="1,0.5",
                    help="size factors of the quad-dominant section (empty: no quad section)")
    ap.add_argument("--quad-only-factors", default="1,0.5",
                    help="size factors of the all-quad section (empty: no all-quad section)")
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
    factors = [float(x) for x in a.factors.split(",") if x.strip()]
    quad_factors = [float(x) for x in a.quad_factors.split(",") if x.strip()]
    quad_only_factors = [float(x) for x in a.quad_only_factors.split(",") if x.strip()]

    class Preps(dict):
        """The inputs as the shared tools see them, read once for both sections."""
        def get(self, f):
            if f not in self:
                self[f] = prepare(f, np, mq, read_mesh)
            return self[f]

    preps = Preps()
    rows, fail = tri_sweep(a, a.files, preps, factors, np, mq, read_mesh)
    qfail = False
    if quad_factors:
        qrows, qfail = quad_sweep(a, a.files, preps, quad_factors, np, mq, read_mesh)
        rows += qrows
    if quad_only_factors:
        qrows, qofail = quad_sweep(a, a.files, preps, quad_only_factors, np, mq, read_mesh, "quad-only")
        rows += qrows
        qfail = qfail or qofail
    if a.table:
        with open(a.table, "w") as fh:
            json.dump(rows, fh, indent=1)
    if fail or qfail:
        print("remesh sweep FAILED" + (" (tri)" if fail and not qfail else " (quad)" if qfail and not fail
                                       else " (tri and quad)"))
        sys.exit(1)
    print("remesh sweep passed")


if __name__ == "__main__":
    main()
