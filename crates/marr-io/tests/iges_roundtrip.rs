//! IGES writer/reader: fixed 80-column format, exact round trip of surfaces and trims,
//! robustness of the reader on damaged files, and import into OpenCASCADE (OCP).

use marr_geom::nurbs::{construct, NurbsCurve, NurbsSurface, ParametricSurface};
use marr_geom::Point3;
use marr_io::iges::{read_iges, to_iges_string, IgesFace, IgesTrim, IgesWriteOptions};
use std::path::Path;

/// A bicubic 7 x 6 surface with non-uniform knots over [0, 1]^2.
fn wavy() -> NurbsSurface {
    let (nu, nv) = (7, 6);
    let ku = vec![0.0, 0.0, 0.0, 0.0, 0.2, 0.45, 0.7, 1.0, 1.0, 1.0, 1.0];
    let kv = vec![0.0, 0.0, 0.0, 0.0, 0.3, 0.6, 1.0, 1.0, 1.0, 1.0];
    let control = (0..nu * nv)
        .map(|k| {
            let (i, j) = ((k / nv) as f64, (k % nv) as f64);
            Point3::new(
                0.03 * i,
                0.04 * j,
                0.01 * (i * 0.9).sin() * (j * 1.3).cos() + 0.5,
            )
        })
        .collect();
    NurbsSurface::try_new(3, 3, ku, kv, control, vec![1.0; nu * nv]).expect("surface")
}

fn polygon(pts: &[[f64; 2]]) -> NurbsCurve {
    let mut p: Vec<Point3<f64>> = pts.iter().map(|q| Point3::new(q[0], q[1], 0.0)).collect();
    p.push(p[0]);
    NurbsCurve::polyline(&p).expect("loop")
}

fn faces() -> Vec<IgesFace> {
    let outer = polygon(&[
        [0.05, 0.05],
        [0.95, 0.1],
        [0.9, 0.9],
        [0.5, 0.97],
        [0.08, 0.85],
    ]);
    let hole = polygon(&[[0.4, 0.4], [0.4, 0.6], [0.6, 0.6], [0.6, 0.4]]);
    // A rational surface too: the exact NURBS sphere (weights != 1).
    let sphere = construct::sphere(Point3::new(0.1, -0.2, 0.8), 0.15).expect("sphere");
    vec![
        IgesFace {
            surface: wavy(),
            trim: Some(IgesTrim {
                outer,
                holes: vec![hole],
            }),
        },
        IgesFace {
            surface: sphere,
            trim: None,
        },
    ]
}

#[test]
fn fixed_format_lines_and_sections() {
    let s =
        to_iges_string(&faces(), &IgesWriteOptions::default(), Path::new("t.igs")).expect("write");
    let mut last: Option<(char, usize)> = None;
    let mut counts = std::collections::BTreeMap::new();
    for (n, line) in s.lines().enumerate() {
        assert_eq!(
            line.len(),
            80,
            "line {} has {} columns: {line:?}",
            n + 1,
            line.len()
        );
        let letter = line.as_bytes()[72] as char;
        let seq: usize = line[73..].trim().parse().expect("sequence number");
        *counts.entry(letter).or_insert(0usize) += 1;
        match last {
            Some((l, q)) if l == letter => assert_eq!(seq, q + 1, "line {}: sequence", n + 1),
            _ => assert_eq!(seq, 1, "line {}: a section starts at 1", n + 1),
        }
        last = Some((letter, seq));
        if letter == 'P' {
            let de: usize = line[64..72].trim().parse().expect("PD back pointer");
            assert_eq!(de % 2, 1, "PD back pointer is an odd DE number");
        }
    }
    let order: String = s
        .lines()
        .map(|l| l.as_bytes()[72] as char)
        .collect::<Vec<_>>()
        .windows(2)
        .filter(|w| w[0] != w[1])
        .map(|w| w[1])
        .collect();
    assert_eq!(order, "GDPT", "sections in order S G D P T");
    let t = s.lines().last().expect("T line");
    let want = format!(
        "S{:>7}G{:>7}D{:>7}P{:>7}",
        counts[&'S'], counts[&'G'], counts[&'D'], counts[&'P']
    );
    assert_eq!(&t[..32], want, "Terminate section counts");
    // Entity counts: 2 surfaces, 1 trimmed surface, 2 curves-on-surface, 4 B-spline curves.
    let m = read_iges(s.as_bytes(), Path::new("t.igs")).expect("read");
    assert_eq!(
        m.entity_counts,
        vec![(126, 4), (128, 2), (142, 2), (144, 1)]
    );
    assert_eq!(m.unit_flag, 6, "metres");
    assert_eq!(m.metres_per_unit, 1.0);
}

#[test]
fn round_trip_is_exact() {
    let f = faces();
    let s = to_iges_string(&f, &IgesWriteOptions::default(), Path::new("t.igs")).expect("write");
    let m = read_iges(s.as_bytes(), Path::new("t.igs")).expect("read");
    assert_eq!(m.faces.len(), 2);
    assert_eq!(
        m.faces, f,
        "surfaces, weights, knots and trims are identical bit for bit"
    );
    let p = m.faces[1].surface.eval(0.3, 0.7);
    let q = f[1].surface.eval(0.3, 0.7);
    assert_eq!(p, q);
}

#[test]
fn damaged_files_are_errors_not_panics() {
    let s =
        to_iges_string(&faces(), &IgesWriteOptions::default(), Path::new("t.igs")).expect("write");
    let lines: Vec<&str> = s.lines().collect();
    // Truncated at every 7th line.
    for cut in (1..lines.len()).step_by(7) {
        let t = lines[..cut].join("\n");
        let _ = read_iges(t.as_bytes(), Path::new("t.igs"));
    }
    // A short line.
    let bad = s.replacen(lines[3], &lines[3][..40], 1);
    let e = read_iges(bad.as_bytes(), Path::new("t.igs")).expect_err("short line");
    assert!(e.to_string().contains("line 4"), "{e}");
    // A DE claiming a huge K1 must not allocate: the counts are checked against the tokens.
    let pd_first = lines
        .iter()
        .position(|l| l.as_bytes()[72] == b'P')
        .expect("P");
    let l = lines[pd_first];
    let huge = l.replacen("128,6,", "128,999999999,", 1);
    let bad = s.replacen(
        l,
        &format!("{:<64}{}", &huge[..huge.len().min(64)].trim_end(), &l[64..]),
        1,
    );
    assert!(
        read_iges(bad.as_bytes(), Path::new("t.igs")).is_err(),
        "huge K1"
    );
    // Every byte position flipped to a digit in the PD section: never a panic.
    let p0 = s.find("     1P      1").unwrap_or(0);
    for k in (p0.saturating_sub(2000)..p0).step_by(37) {
        let mut b = s.clone().into_bytes();
        b[k] = b'9';
        let _ = read_iges(&b, Path::new("t.igs"));
    }
}

const OCC_SCRIPT: &str = r#"
import json, sys
from OCP.IGESControl import IGESControl_Reader
from OCP.Interface import Interface_Static
from OCP.IFSelect import IFSelect_RetDone
from OCP.TopExp import TopExp_Explorer
from OCP.TopAbs import TopAbs_FACE, TopAbs_IN, TopAbs_OUT
from OCP.TopoDS import TopoDS
from OCP.BRep import BRep_Tool
from OCP.BRepClass import BRepClass_FaceClassifier
from OCP.gp import gp_Pnt2d
path, spec = sys.argv[1], json.load(open(sys.argv[2]))
from OCP.IGESControl import IGESControl_Controller
# Work in metres (OCCT's session default is millimetres); the parameter exists once the
# IGES controller is initialised.
IGESControl_Controller.Init_s()
assert Interface_Static.SetCVal_s("xstep.cascade.unit", "M")
r = IGESControl_Reader()
if r.ReadFile(path) != IFSelect_RetDone:
    print(json.dumps({"error": "ReadFile failed"})); sys.exit(0)
r.TransferRoots()
shape = r.OneShape()
faces = []
ex = TopExp_Explorer(shape, TopAbs_FACE)
while ex.More():
    faces.append(TopoDS.Face(ex.Current())); ex.Next()
out = {"faces": len(faces), "per_face": []}
for want in spec:
    best = None
    for f in faces:
        s = BRep_Tool.Surface_s(f)
        dev = 0.0
        for (u, v, x, y, z) in want["samples"]:
            p = s.Value(u, v)
            dev = max(dev, ((p.X()-x)**2 + (p.Y()-y)**2 + (p.Z()-z)**2) ** 0.5)
        if best is None or dev < best[0]:
            best = (dev, f)
    states = []
    for (u, v) in want["probe"]:
        st = BRepClass_FaceClassifier(best[1], gp_Pnt2d(u, v), 1e-9).State()
        states.append("in" if st == TopAbs_IN else ("out" if st == TopAbs_OUT else "on"))
    out["per_face"].append({"max_dev": best[0], "states": states})
print(json.dumps(out))
"#;

/// Loads `igs` into OpenCASCADE; returns the JSON report, or `None` (loud skip) without OCP.
pub fn occ_check(igs: &Path, spec: &serde_json::Value) -> Option<serde_json::Value> {
    let spec_path = igs.with_extension("json");
    std::fs::write(&spec_path, spec.to_string()).expect("spec");
    let text = marr_testkit::run_ocp_script(OCC_SCRIPT, &[igs, spec_path.as_path()])?;
    let line = text.lines().last().unwrap_or("");
    Some(serde_json::from_str(line).unwrap_or_else(|e| panic!("OCC output {line:?}: {e}")))
}

#[test]
fn opencascade_reads_faces_and_trims() {
    let f = faces();
    let dir = std::env::temp_dir().join(format!("marr_iges_occ_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let igs = dir.join("faces.igs");
    let s = to_iges_string(&f, &IgesWriteOptions::default(), &igs).expect("write");
    std::fs::write(&igs, s).expect("write file");
    let spec: Vec<serde_json::Value> = f
        .iter()
        .map(|face| {
            let ((u0, u1), (v0, v1)) = {
                let (a, b) = face.surface.domain();
                ((a[0], a[1]), (b[0], b[1]))
            };
            let mut samples = Vec::new();
            for i in 0..=10 {
                for j in 0..=10 {
                    let u = u0 + (u1 - u0) * i as f64 / 10.0;
                    let v = v0 + (v1 - v0) * j as f64 / 10.0;
                    let p = face.surface.eval(u, v);
                    samples.push(serde_json::json!([u, v, p.x, p.y, p.z]));
                }
            }
            // Probes: inside the outer loop, inside the hole, outside the outer loop.
            let probe = if face.trim.is_some() {
                serde_json::json!([[0.3, 0.3], [0.5, 0.5], [0.02, 0.5]])
            } else {
                serde_json::json!([])
            };
            serde_json::json!({"samples": samples, "probe": probe})
        })
        .collect();
    let Some(rep) = occ_check(&igs, &serde_json::Value::Array(spec)) else {
        return;
    };
    eprintln!("OCC report: {rep}");
    assert!(rep.get("error").is_none(), "OCC: {rep}");
    assert_eq!(rep["faces"], 2, "OCC sees two faces");
    for (k, pf) in rep["per_face"]
        .as_array()
        .expect("per_face")
        .iter()
        .enumerate()
    {
        let dev = pf["max_dev"].as_f64().expect("dev");
        assert!(
            dev <= 1e-9,
            "face {k}: OCC surface deviates {dev:.3e} m from the written one (limit 1e-9 m)"
        );
    }
    assert_eq!(
        rep["per_face"][0]["states"],
        serde_json::json!(["in", "out", "out"]),
        "OCC honours the outer loop and the hole"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
