//! # marr-testkit — shared helpers for marr's tests
//!
//! [`data_path`] finds the real datasets in `../shared/data/` (beside the repository), with a
//! loud skip when they are absent — or a failure when `MARR_REQUIRE_DATA=1`, which CI sets.
//! [`assert_near!`] compares floats with a stated tolerance.

use std::path::PathBuf;

/// The directory holding the shared datasets: `$MARR_DATA_DIR`, or `../shared/data`
/// relative to the workspace root.
pub fn data_root() -> PathBuf {
    if let Ok(d) = std::env::var("MARR_DATA_DIR") {
        return PathBuf::from(d);
    }
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    // crates/marr-testkit -> workspace root -> ../shared/data
    here.join("../../../shared/data")
}

/// The path of a shared dataset file, e.g. `data_path("pcl-test/bun0.pcd")`.
///
/// Returns `None` (after printing a loud `SKIP` line) when the file is absent, so the test can
/// return early; panics instead when `MARR_REQUIRE_DATA=1`.
pub fn data_path(rel: &str) -> Option<PathBuf> {
    let p = data_root().join(rel);
    if p.exists() {
        return Some(p);
    }
    if std::env::var("MARR_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!(
            "required test data missing: {} (MARR_REQUIRE_DATA=1)",
            p.display()
        );
    }
    eprintln!(
        "SKIP: test data not found: {} (set MARR_DATA_DIR or check ../shared/data)",
        p.display()
    );
    None
}

/// Asserts `|a - b| <= tol` with a message naming the ground truth and tolerance.
///
/// ```
/// marr_testkit::assert_near!(1.0, 1.0 + 1e-9, 1e-6, "unit value");
/// ```
#[macro_export]
macro_rules! assert_near {
    ($a:expr, $b:expr, $tol:expr, $($msg:tt)+) => {{
        let (a, b, tol): (f64, f64, f64) = ($a as f64, $b as f64, $tol as f64);
        assert!(
            (a - b).abs() <= tol,
            "{}: got {a}, expected {b} within {tol} (diff {})",
            format!($($msg)+),
            (a - b).abs()
        );
    }};
}

/// A temporary directory unique to the calling test, removed and recreated.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("marr-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create temp dir");
    d
}
