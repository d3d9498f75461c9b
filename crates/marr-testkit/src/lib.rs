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

/// Runs a Python 3 script that imports OpenCASCADE's binding (`OCP`, from the PyPI package
/// `cadquery-ocp`, which `.ci/run` installs) with `args`, and returns its standard output.
///
/// Returns `None` after a loud `SKIP` line when `python3` or `OCP` is missing; panics
/// instead when `MARR_REQUIRE_DATA=1`, and whenever the script itself fails (with its
/// output and error text).
pub fn run_ocp_script<S: AsRef<std::ffi::OsStr>>(script: &str, args: &[S]) -> Option<String> {
    let have = std::process::Command::new("python3")
        .args(["-c", "import OCP"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var("MARR_REQUIRE_DATA").as_deref() != Ok("1"),
            "python3 with OCP (pip install cadquery-ocp) is required (MARR_REQUIRE_DATA=1)"
        );
        eprintln!(
            "SKIP: python3 -c 'import OCP' failed; pip install cadquery-ocp to run this test"
        );
        return None;
    }
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("run python3");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "OpenCASCADE script failed: {stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(stdout)
}

/// OpenCASCADE's surface type of every face of a STEP file, in file order (`Plane`,
/// `Cylinder`, `BSplineSurface`, ...); `None` as [`run_ocp_script`].
pub fn occ_face_types(step: &std::path::Path) -> Option<Vec<String>> {
    const SCRIPT: &str = "import sys\nfrom OCP.STEPControl import STEPControl_Reader\nfrom OCP.TopExp import TopExp_Explorer\nfrom OCP.TopAbs import TopAbs_FACE\nfrom OCP.TopoDS import TopoDS\nfrom OCP.BRepAdaptor import BRepAdaptor_Surface\nr = STEPControl_Reader()\nassert int(r.ReadFile(sys.argv[1])) == 1, 'cannot read ' + sys.argv[1]\nr.TransferRoots()\nex = TopExp_Explorer(r.OneShape(), TopAbs_FACE)\nout = []\nwhile ex.More():\n    out.append(str(BRepAdaptor_Surface(TopoDS.Face(ex.Current())).GetType()).split('.')[-1])\n    ex.Next()\nprint('TYPES', ' '.join(out))\n";
    let stdout = run_ocp_script(SCRIPT, &[step])?;
    let line = stdout
        .lines()
        .find(|l| l.starts_with("TYPES"))
        .unwrap_or("TYPES");
    Some(line.split_whitespace().skip(1).map(String::from).collect())
}

/// OpenCASCADE's verdict on a STEP file: `(faces, invalid faces, whole shape valid)` by
/// `BRepCheck_Analyzer`, the whole shape checked only with `whole_shape` (it repeats the
/// face checks: about 6 s of the 40 s a 100-face Kinect scene takes); `None` as
/// [`run_ocp_script`].
pub fn occ_face_validity(
    step: &std::path::Path,
    whole_shape: bool,
) -> Option<(usize, usize, bool)> {
    const SCRIPT: &str = "import sys\nfrom OCP.STEPControl import STEPControl_Reader\nfrom OCP.TopExp import TopExp_Explorer\nfrom OCP.TopAbs import TopAbs_FACE\nfrom OCP.BRepCheck import BRepCheck_Analyzer\nr = STEPControl_Reader()\nassert int(r.ReadFile(sys.argv[1])) == 1, 'cannot read ' + sys.argv[1]\nr.TransferRoots()\nsh = r.OneShape()\nex = TopExp_Explorer(sh, TopAbs_FACE)\nn = bad = 0\nwhile ex.More():\n    n += 1\n    bad += 0 if BRepCheck_Analyzer(ex.Current()).IsValid() else 1\n    ex.Next()\nwhole = sys.argv[2] == '1'\nprint('FACES', n, bad, int(BRepCheck_Analyzer(sh).IsValid()) if whole else 0)\n";
    let flag = if whole_shape { "1" } else { "0" };
    let stdout = run_ocp_script(SCRIPT, &[step.as_os_str(), std::ffi::OsStr::new(flag)])?;
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("FACES "))
        .unwrap_or_else(|| panic!("no FACES line from OpenCASCADE: {stdout}"));
    let v: Vec<usize> = line
        .split_whitespace()
        .map(|x| x.parse().expect("integer"))
        .collect();
    Some((v[0], v[1], v[2] == 1))
}
