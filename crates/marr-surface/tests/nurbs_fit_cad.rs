//! Fit -> CAD file -> OpenCASCADE: a NURBS fit of a range image with a hole, exported as
//! IGES (144/142/128) and STEP (AP214 B-spline face), re-imported by OCC through `OCP`
//! (`pip install cadquery-ocp`); the re-imported surface must match the fit within 1e-6 m
//! and the IGES trim must keep the hole out. Skips loudly without OCP unless
//! MARR_REQUIRE_DATA=1.

use marr_geom::nurbs::{NurbsCurve, ParametricSurface};
use marr_geom::{Isometry3, PinholeIntrinsics, Point3, SensorModel};
use marr_io::iges::{to_iges_string, IgesFace, IgesTrim, IgesWriteOptions};
use marr_io::step_write::{
    step_shell_to_string, StepBoundOut, StepCurveOut, StepEdgeOut, StepFaceOut, StepOrientedEdge,
    StepShell, StepSurfaceOut, StepWriteOptions,
};
use marr_sim::analytic::{scan_range_image, AnalyticScanParams, AnalyticSurface};
use marr_surface::nurbs_fit::{fit_nurbs, FitInput, NurbsFitParams};
use std::path::Path;

const SCRIPT: &str = r#"
import json, sys
from OCP.IGESControl import IGESControl_Reader, IGESControl_Controller
from OCP.STEPControl import STEPControl_Reader, STEPControl_Controller
from OCP.Interface import Interface_Static
from OCP.IFSelect import IFSelect_RetDone
from OCP.TopExp import TopExp_Explorer
from OCP.TopAbs import TopAbs_FACE, TopAbs_IN, TopAbs_OUT
from OCP.TopoDS import TopoDS
from OCP.BRep import BRep_Tool
from OCP.BRepClass import BRepClass_FaceClassifier
from OCP.gp import gp_Pnt2d
path, spec = sys.argv[1], json.load(open(sys.argv[2]))
if path.endswith(".igs"):
    IGESControl_Controller.Init_s(); r = IGESControl_Reader()
else:
    STEPControl_Controller.Init_s(); r = STEPControl_Reader()
assert Interface_Static.SetCVal_s("xstep.cascade.unit", "M")
if r.ReadFile(path) != IFSelect_RetDone:
    print(json.dumps({"error": "ReadFile failed"})); sys.exit(0)
r.TransferRoots()
faces = []
ex = TopExp_Explorer(r.OneShape(), TopAbs_FACE)
while ex.More():
    faces.append(TopoDS.Face(ex.Current())); ex.Next()
out = {"faces": len(faces)}
if faces:
    f = faces[0]
    s = BRep_Tool.Surface_s(f)
    dev = 0.0
    for (u, v, x, y, z) in spec["samples"]:
        p = s.Value(u, v)
        dev = max(dev, ((p.X()-x)**2 + (p.Y()-y)**2 + (p.Z()-z)**2) ** 0.5)
    out["max_dev"] = dev
    st = []
    for (u, v) in spec["probe"]:
        c = BRepClass_FaceClassifier(f, gp_Pnt2d(u, v), 1e-7).State()
        st.append("in" if c == TopAbs_IN else ("out" if c == TopAbs_OUT else "on"))
    out["states"] = st
print(json.dumps(out))
"#;

/// OpenCASCADE's report on `file` for `spec` (written beside it as JSON); `None` (loud
/// skip, a failure under MARR_REQUIRE_DATA=1) without python3 / OCP.
fn occ(file: &Path, spec: &serde_json::Value) -> Option<serde_json::Value> {
    let sp = file.with_extension("json");
    std::fs::write(&sp, spec.to_string()).expect("spec");
    let text = marr_testkit::run_ocp_script(SCRIPT, &[file, sp.as_path()])?;
    let line = text.lines().last().unwrap_or("").to_string();
    Some(serde_json::from_str(&line).unwrap_or_else(|e| panic!("OCC output {line:?}: {e}")))
}

fn closed_polyline(pts: Vec<Point3<f64>>) -> NurbsCurve {
    let mut p = pts;
    p.push(p[0]);
    NurbsCurve::polyline(&p).expect("loop")
}

#[test]
fn fitted_surface_survives_iges_and_step_into_opencascade() {
    // Skip (loudly) before the fit when OpenCASCADE is not there.
    if marr_testkit::run_ocp_script("import OCP", &[] as &[&str]).is_none() {
        return;
    }
    let (w, h) = (90, 70);
    let par = AnalyticSurface::Paraboloid {
        center: Point3::new(0.0, 0.0, 0.9),
        k1: 1.2,
        k2: 0.6,
    };
    let mut img = scan_range_image(
        &par,
        &AnalyticScanParams {
            width: w,
            height: h,
            sensor: SensorModel::Pinhole(PinholeIntrinsics {
                fx: 110.0,
                fy: 110.0,
                cx: 44.5,
                cy: 34.5,
            }),
            world_from_sensor: Isometry3::identity(),
            noise_sigma_m: 0.0,
            seed: 1,
        },
    )
    .expect("scan")
    .image;
    // A hole of radius 6 px around pixel (35, 45).
    for r in 0..h {
        for c in 0..w {
            if (r as f64 - 35.0).powi(2) + (c as f64 - 45.0).powi(2) < 36.0 {
                let i = r * w + c;
                img.valid[i] = false;
                img.points[i] = Point3::new(f64::NAN, f64::NAN, f64::NAN);
            }
        }
    }
    let tol = 2e-4;
    let fit = fit_nurbs(
        &FitInput::RangeImage {
            image: &img,
            mask: None,
        },
        &NurbsFitParams {
            tolerance_m: tol,
            ..Default::default()
        },
    )
    .expect("fit");
    assert!(fit.converged, "max {:.3e}", fit.max_error_m);
    let trim = fit.trim.clone().expect("trim");
    assert_eq!(trim.holes.len(), 1);
    let to_curve = |lp: &[[f64; 2]]| {
        closed_polyline(lp.iter().map(|q| Point3::new(q[0], q[1], 0.0)).collect())
    };
    let face = IgesFace {
        surface: fit.surface.clone(),
        trim: Some(IgesTrim {
            outer: to_curve(&trim.outer),
            holes: trim.holes.iter().map(|h| to_curve(h)).collect(),
        }),
    };
    let mut samples = Vec::new();
    for i in 0..=12 {
        for j in 0..=12 {
            let (u, v) = (i as f64 / 12.0, j as f64 / 12.0);
            let p = fit.surface.eval(u, v);
            samples.push(serde_json::json!([u, v, p.x, p.y, p.z]));
        }
    }
    // Hole centre in (u, v): pixel (35, 45) in the valid bounding box (all columns and rows).
    let hole = [45.0 / (w - 1) as f64, 35.0 / (h - 1) as f64];
    let inside = [0.2, 0.2];
    assert!(trim.contains(inside[0], inside[1]) && !trim.contains(hole[0], hole[1]));
    let spec = serde_json::json!({"samples": samples, "probe": [inside, hole]});
    let dir = std::env::temp_dir().join(format!("marr_nurbs_cad_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");

    let igs = dir.join("fit.igs");
    std::fs::write(
        &igs,
        to_iges_string(&[face], &IgesWriteOptions::default(), &igs).expect("iges"),
    )
    .expect("write");
    let Some(rep) = occ(&igs, &spec) else {
        return;
    };
    eprintln!("IGES in OCC: {rep}");
    assert_eq!(rep["faces"], 1, "IGES: one face");
    let dev = rep["max_dev"].as_f64().expect("dev");
    assert!(
        dev <= 1e-6,
        "IGES surface in OCC deviates {dev:.3e} m from the fit (limit 1e-6 m)"
    );
    assert_eq!(
        rep["states"],
        serde_json::json!(["in", "out"]),
        "IGES trim: hole is out"
    );

    // STEP: the same surface as a B-spline face bounded by polylines on it.
    let s = &fit.surface;
    let mut shell = StepShell {
        name: "fit".into(),
        ..Default::default()
    };
    let mut bounds = Vec::new();
    for (k, lp) in std::iter::once(&trim.outer).chain(&trim.holes).enumerate() {
        let mut pts: Vec<Point3<f64>> = Vec::new();
        for i in 0..lp.len() {
            let (a, b) = (lp[i], lp[(i + 1) % lp.len()]);
            for t in 0..8 {
                let t = t as f64 / 8.0;
                pts.push(s.eval(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t));
            }
        }
        pts.dedup_by(|a, b| (*a - *b).norm() <= 0.0);
        pts.push(pts[0]);
        shell.vertices.push(pts[0]);
        shell.edges.push(StepEdgeOut {
            start: k,
            end: k,
            curve: StepCurveOut::Polyline(pts),
        });
        bounds.push(StepBoundOut {
            outer: k == 0,
            edges: vec![StepOrientedEdge {
                edge: k,
                forward: true,
            }],
        });
    }
    shell.faces.push(StepFaceOut {
        surface: StepSurfaceOut::BSpline(s.clone()),
        bounds,
        same_sense: true,
    });
    let step = dir.join("fit.step");
    std::fs::write(
        &step,
        step_shell_to_string(&shell, &StepWriteOptions::default(), &step).expect("step"),
    )
    .expect("write");
    let Some(rep) = occ(
        &step,
        &serde_json::json!({"samples": spec["samples"], "probe": []}),
    ) else {
        return;
    };
    eprintln!("STEP in OCC: {rep}");
    assert_eq!(rep["faces"], 1, "STEP: one face");
    let dev = rep["max_dev"].as_f64().expect("dev");
    assert!(
        dev <= 1e-6,
        "STEP surface in OCC deviates {dev:.3e} m from the fit (limit 1e-6 m)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
