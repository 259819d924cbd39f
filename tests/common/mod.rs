//! Shared helpers for the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// The real meshes in `../shared/data` (or `$ORPHAN_SHARED_DATA`), when present. A fresh clone
/// has no `../shared`; CI has it, so tests over it run there.
pub fn shared_data() -> Option<PathBuf> {
    let p = std::env::var_os("ORPHAN_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")));
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!(
            "note: {} not found; shared-data checks skipped",
            p.display()
        );
        None
    }
}

/// A fixture shipped in the repository (`tests/fixtures/...`).
pub fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures")).join(rel)
}

/// insta settings: snapshots in the crate root's `snapshots/`, no module prefix.
pub fn snapshot_settings() -> insta::Settings {
    let mut s = insta::Settings::clone_current();
    s.set_snapshot_path(concat!(env!("CARGO_MANIFEST_DIR"), "/snapshots"));
    s.set_prepend_module_to_snapshot(false);
    s
}

/// A seeded xorshift64* RNG for the corruption tests, so failures reproduce.
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

/// One `#[test]` per real mesh in `../shared/data` (named `shared_<mesh>`), each calling
/// `$run(file_name)`; `$run` skips when [`shared_data`] is None.
#[macro_export]
macro_rules! shared_data_tests {
    ($run:ident) => {
        #[test]
        fn shared_car6_crash() {
            $run("car6_crash.k");
        }
        #[test]
        fn shared_wheel() {
            $run("wheel.k");
        }
        #[test]
        fn shared_w1000bostat() {
            $run("W1000BOstat.dat");
        }
        #[test]
        fn shared_wingbox() {
            $run("wingbox_stitched_together-000.bdf");
        }
        #[test]
        fn shared_hinge() {
            $run("hinge.stl");
        }
        #[test]
        fn shared_lever() {
            $run("lever.stl");
        }
        #[test]
        fn shared_fandisk() {
            $run("fandisk.off");
        }
    };
}

/// Distance from `x` to the triangle `t` (the closest point by Voronoi regions: Ericson,
/// *Real-Time Collision Detection* 5.1.5), written apart from the library's own.
pub fn point_triangle_distance(x: glam::DVec3, t: [glam::DVec3; 3]) -> f64 {
    let [a, b, c] = t;
    let (ab, ac, ap) = (b - a, c - a, x - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return x.distance(a);
    }
    let bp = x - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return x.distance(b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return x.distance(a + ab * (d1 / (d1 - d3)));
    }
    let cp = x - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return x.distance(c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return x.distance(a + ac * (d2 / (d2 - d6)));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return x.distance(b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))));
    }
    let den = 1.0 / (va + vb + vc);
    x.distance(a + ab * (vb * den) + ac * (vc * den))
}

/// A structured grid of `cols × rows` nodes (quads between them, part 1): node (i, j) at
/// `pos(i, j)`, labels from 1 in row order.
pub fn quad_grid(
    cols: usize,
    rows: usize,
    pos: impl Fn(usize, usize) -> glam::DVec3,
) -> orphan_remesh::view::SurfaceView {
    use orphan_remesh::model::ShellKind;
    use orphan_remesh::view::{Face, NodeIdx, SurfaceView};
    let mut v = SurfaceView::default();
    for j in 0..rows {
        for i in 0..cols {
            v.positions.push(pos(i, j));
            v.node_labels.push(v.node_labels.len() as u64 + 1);
        }
    }
    let id = |i: usize, j: usize| NodeIdx((j * cols + i) as u32);
    for j in 0..rows.saturating_sub(1) {
        for i in 0..cols.saturating_sub(1) {
            v.elems.push(Face {
                n: [id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)],
            });
            v.elem_labels.push(v.elems.len() as u64);
            v.parts.push(1);
            v.kinds.push(ShellKind::Quad4);
        }
    }
    v
}
