//! PLY reader on the shared real datasets, through `read_path` (detection + dispatch).

use marr_geom::{ScalarKind, SensorModel};
use marr_io::{read_path, Encoding, Geometry, ReadOptions};
use marr_testkit::data_path;

fn read(rel: &str) -> Option<marr_io::Document> {
    let p = data_path(rel)?;
    Some(read_path(&p, &ReadOptions::default()).unwrap_or_else(|e| panic!("{rel}: {e}")))
}

#[test]
fn stanford_raw_scans_are_512x400_range_images() {
    // vertex counts from stanford-bunny/PROVENANCE.md
    let scans = [
        ("bun000", 40_256),
        ("bun045", 40_097),
        ("bun090", 30_379),
        ("bun180", 40_251),
        ("bun315", 35_336),
        ("chin", 37_738),
        ("ear_back", 32_193),
        ("top2", 38_298),
    ];
    for (name, n) in scans {
        let Some(doc) = read(&format!("stanford-bunny/data/{name}.ply")) else {
            return;
        };
        let Geometry::Range(img) = &doc.geometry else {
            panic!("{name}: expected a range image")
        };
        assert_eq!(
            (img.width, img.height),
            (512, 400),
            "{name}: grid size from obj_info"
        );
        assert_eq!(
            img.valid_count(),
            n,
            "{name}: valid pixels = vertex count (PROVENANCE)"
        );
        assert!(
            matches!(&img.sensor, SensorModel::Scanner { description } if description.contains("num_cols 512"))
        );
        assert_eq!(doc.meta.encoding, Some(Encoding::Ascii));
        assert_eq!(doc.meta.obj_info.len(), 15, "{name}: obj_info lines kept");
        // upright: the mean y of the top valid rows exceeds that of the bottom valid rows
        let row_mean_y = |r: usize| {
            let ys: Vec<f64> = (0..img.width)
                .filter_map(|c| img.get(r, c))
                .map(|p| p.y)
                .collect();
            (!ys.is_empty()).then(|| ys.iter().sum::<f64>() / ys.len() as f64)
        };
        let rows: Vec<(usize, f64)> = (0..img.height)
            .filter_map(|r| row_mean_y(r).map(|y| (r, y)))
            .collect();
        let (top, bottom) = (rows[rows.len() / 10].1, rows[rows.len() * 9 / 10].1);
        assert!(
            top > bottom,
            "{name}: row index must grow towards smaller y (top {top}, bottom {bottom})"
        );
    }
}

#[test]
fn bun000_first_vertex_sits_in_the_first_file_row_flipped() {
    let Some(doc) = read("stanford-bunny/data/bun000.ply") else {
        return;
    };
    let Geometry::Range(img) = &doc.geometry else {
        panic!("range image expected")
    };
    // grid file row 27 (the lowest populated one) is image row 400 - 1 - 27 = 372
    let valid_in_372 = (0..512).filter(|&c| img.get(372, c).is_some()).count();
    assert_eq!(
        valid_in_372, 2,
        "file row 27 holds 2 samples (columns 128, 129)"
    );
    let p = img.get(372, 128).expect("pixel (372,128) valid");
    assert!(
        (p.x - -0.06325).abs() < 1e-6 && (p.y - 0.0360068).abs() < 2e-3,
        "{p:?}"
    );
}

#[test]
fn bun_zipper_meshes_with_confidence_and_intensity() {
    let cases = [
        ("bun_zipper", 35_947, 69_451),
        ("bun_zipper_res2", 8_171, 16_301),
        ("bun_zipper_res3", 1_889, 3_851),
        ("bun_zipper_res4", 453, 948),
    ];
    for (name, nv, nf) in cases {
        let Some(doc) = read(&format!("stanford-bunny/reconstruction/{name}.ply")) else {
            return;
        };
        let Geometry::Mesh(m) = &doc.geometry else {
            panic!("{name}: mesh expected")
        };
        assert_eq!(m.vertices.len(), nv, "{name} vertices");
        assert_eq!(m.faces.len(), nf, "{name} faces");
        let names: Vec<(&str, ScalarKind)> = m
            .vertex_scalars
            .iter()
            .map(|s| (s.name.as_str(), s.kind))
            .collect();
        assert_eq!(
            names,
            [
                ("confidence", ScalarKind::F32),
                ("intensity", ScalarKind::F32)
            ],
            "{name}"
        );
        assert_eq!(doc.meta.comments, ["zipper output"]);
        let bb = m.bounding_box().expect("finite");
        let ext = bb.max - bb.min;
        assert!(
            ext.max() > 0.14 && ext.max() < 0.17,
            "{name}: bunny is ~0.15 m across, got {ext:?}"
        );
    }
}

#[test]
fn pcl_cube_binary() {
    let Some(doc) = read("pcl-test/cube.ply") else {
        return;
    };
    let Geometry::Mesh(m) = &doc.geometry else {
        panic!("mesh expected")
    };
    assert_eq!((m.vertices.len(), m.faces.len()), (24, 12));
    assert_eq!(doc.meta.encoding, Some(Encoding::BinaryLittleEndian));
    assert_eq!(doc.meta.comments, ["VCGLIB generated"]);
}

#[test]
fn cycloidal_with_vertex_and_face_rgba() {
    let Some(doc) = read("trimesh-cad-parts/cycloidal.ply") else {
        return;
    };
    let Geometry::Mesh(m) = &doc.geometry else {
        panic!("mesh expected")
    };
    assert_eq!(m.faces.len(), 43_368, "faces (PROVENANCE)");
    assert_eq!(m.vertices.len(), 21_384, "vertices (header)");
    assert_eq!(m.vertex_colors.as_ref().map(Vec::len), Some(21_384));
    assert!(m.vertex_scalars.is_empty());
}

#[test]
fn bathtub_faces() {
    let Some(doc) = read("open3d-testdata/bathtub_0154.ply") else {
        return;
    };
    let Geometry::Mesh(m) = &doc.geometry else {
        panic!("mesh expected")
    };
    assert_eq!(m.vertices.len(), 1_494);
    // all 1,194 faces are triangles in this file (no fan-triangulation needed)
    assert_eq!(m.faces.len(), 1_194);
}

#[test]
fn uwa_normals_are_unit_after_read() {
    for (name, nv, nf) in [
        ("parasaurolophus_6700", 6_700, 9_140),
        ("parasaurolophus_low_normals2", 28_291, 54_839),
    ] {
        let Some(doc) = read(&format!("uwa-opencv-surface-matching/{name}.ply")) else {
            return;
        };
        let Geometry::Mesh(m) = &doc.geometry else {
            panic!("mesh expected")
        };
        assert_eq!((m.vertices.len(), m.faces.len()), (nv, nf), "{name}");
        let n = m.vertex_normals.as_ref().expect("normals");
        let worst = n
            .iter()
            .filter(|v| v.x.is_finite())
            .map(|v| (v.norm() - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-12,
            "{name}: |n| - 1 = {worst} after normalisation"
        );
        assert_eq!(
            n.iter().filter(|v| !v.x.is_finite()).count(),
            0,
            "{name}: no zero normals expected"
        );
    }
}
