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
