//! Every PCD of PCL's test folder and Open3D's Feature fragments, through `read_path`
//! (detection + dispatch): counts, organisation, invalid-pixel fractions, plausible values.

use marr_geom::{PointCloud, RangeImage};
use marr_io::{read_path, Encoding, Geometry, ReadOptions};
use marr_testkit::{assert_near, data_path};

fn load(rel: &str) -> Option<marr_io::Document> {
    let p = data_path(rel)?;
    Some(read_path(&p, &ReadOptions::default()).unwrap_or_else(|e| panic!("{rel}: {e}")))
}

fn cloud(rel: &str, n: usize, enc: Encoding) -> Option<PointCloud> {
    let doc = load(rel)?;
    assert_eq!(doc.meta.encoding, Some(enc), "{rel}: encoding");
    let Geometry::Cloud(c) = doc.geometry else {
        panic!(
            "{rel}: expected an unorganised cloud, got {}",
            doc.geometry.kind()
        )
    };
    assert_eq!(c.len(), n, "{rel}: point count from PROVENANCE.md");
    assert_eq!(c.finite_indices().len(), n, "{rel}: every point finite");
    assert_eq!(
        c.viewpoint, None,
        "{rel}: identity VIEWPOINT gives no viewpoint"
    );
    Some(c)
}

fn organised(rel: &str, nan_percent: f64, min_colours: usize) -> Option<RangeImage> {
    let doc = load(rel)?;
    assert_eq!(doc.meta.encoding, Some(Encoding::BinaryCompressed), "{rel}");
    let Geometry::Range(r) = doc.geometry else {
        panic!("{rel}: expected a range image, got {}", doc.geometry.kind())
    };
    assert_eq!((r.width, r.height), (640, 480), "{rel}: grid");
    let invalid = 100.0 * (r.len() - r.valid_count()) as f64 / r.len() as f64;
    assert_near!(
        invalid,
        nan_percent,
        0.5,
        "{rel}: NaN pixel percentage vs PROVENANCE.md (±0.5 pp)"
    );
    // VIEWPOINT 0 0 0 0 1 0 0: 180 degrees about x.
    assert_near!(
        r.world_from_sensor.rotation.angle(),
        std::f64::consts::PI,
        1e-12,
        "{rel}: VIEWPOINT angle"
    );
    assert_near!(
        r.world_from_sensor
            .rotation
            .axis()
            .map_or(0.0, |a| a.x.abs()),
        1.0,
        1e-12,
        "{rel}: VIEWPOINT axis x"
    );
    let zs: Vec<f64> = r
        .depth_map()
        .into_iter()
        .filter(|z| z.is_finite())
        .collect();
    let zmin = zs.iter().copied().fold(f64::INFINITY, f64::min);
    let zmax = zs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(
        zmin > 0.2 && zmax < 12.0,
        "{rel}: Kinect/stereo depths in metres, got z in [{zmin}, {zmax}]"
    );
    let colors = r
        .colors
        .as_ref()
        .unwrap_or_else(|| panic!("{rel}: colours expected"));
    let distinct: std::collections::HashSet<[u8; 4]> = (0..r.len())
        .filter(|&i| r.valid[i])
        .map(|i| colors[i])
        .collect();
    assert!(
        distinct.len() >= min_colours,
        "{rel}: distinct colours of valid pixels, got {}, need >= {min_colours}",
        distinct.len()
    );
    Some(r)
}

#[test]
fn bun0_exact() {
    let Some(c) = cloud("pcl-test/bun0.pcd", 397, Encoding::Ascii) else {
        return;
    };
    // first data line of bun0.pcd, parsed through f32 as PCL holds it
    let first = std::fs::read_to_string(data_path("pcl-test/bun0.pcd").unwrap()).unwrap();
    let line = first
        .lines()
        .skip_while(|l| !l.starts_with("DATA"))
        .nth(1)
        .unwrap();
    let v: Vec<f64> = line
        .split_whitespace()
        .map(|t| f64::from(t.parse::<f32>().unwrap()))
        .collect();
    assert_eq!(
        [c.points[0].x, c.points[0].y, c.points[0].z],
        [v[0], v[1], v[2]],
        "bun0 point 0 exact"
    );
    let n = c.normals.as_ref().expect("bun0 normals");
    assert_eq!(
        [n[0].x, n[0].y, n[0].z],
        [v[3], v[4], v[5]],
        "bun0 normal 0 exact"
    );
    for (i, nv) in n.iter().enumerate() {
        assert_near!(nv.norm(), 1.0, 1e-3, "bun0 normal {i} unit length");
    }
    let k = c.scalar("curvature").expect("bun0 curvature");
    assert_eq!(k.values[0], v[6], "bun0 curvature 0 exact");
    assert!(
        k.values
            .iter()
            .all(|&x| (0.0..=1.0 / 3.0 + 1e-6).contains(&x)),
        "surface variation in [0, 1/3]"
    );
    assert_eq!(
        c.scalars.len(),
        1,
        "only curvature besides positions and normals"
    );
}

#[test]
fn small_ascii_clouds() {
    for (f, n) in [
        ("bun4", 361),
        ("bunny", 397),
        ("bun01", 200),
        ("bun02", 217),
        ("bun03", 197),
    ] {
        let Some(c) = cloud(&format!("pcl-test/{f}.pcd"), n, Encoding::Ascii) else {
            return;
        };
        let b = c.bounding_box().unwrap();
        let d = (b.max - b.min).norm();
        assert!(
            d > 0.05 && d < 0.5,
            "{f}: bunny diagonal in metres, got {d}"
        );
    }
    let Some(c) = cloud("pcl-test/sac_plane_test.pcd", 3283, Encoding::Ascii) else {
        return;
    };
    assert!(
        c.normals.is_some() && c.scalar("curvature").is_some(),
        "sac_plane_test normals + curvature"
    );
}

#[test]
fn compressed_clouds() {
    let Some(m) = cloud("pcl-test/milk.pcd", 13_704, Encoding::BinaryCompressed) else {
        return;
    };
    let Some(mc) = cloud(
        "pcl-test/milk_color.pcd",
        13_704,
        Encoding::BinaryCompressed,
    ) else {
        return;
    };
    assert_eq!(
        m.points, mc.points,
        "milk and milk_color share the geometry"
    );
    let colors = mc.colors.as_ref().expect("milk_color colours");
    assert!(
        colors.iter().any(|c| c[0] != 0 || c[1] != 0 || c[2] != 0),
        "milk colours not all black"
    );
    let Some(_) = cloud(
        "pcl-test/noisy_slice_displaced.pcd",
        3782,
        Encoding::BinaryCompressed,
    ) else {
        return;
    };
    let Some(car) = cloud("pcl-test/car6.pcd", 10_031, Encoding::BinaryCompressed) else {
        return;
    };
    let b = car.bounding_box().unwrap();
    assert!(
        b.min.x > -41.0 && b.max.x < -33.0,
        "car6 x in about [-40, -34] m, got [{}, {}]",
        b.min.x,
        b.max.x
    );
    let Some(t) = cloud("pcl-test/cturtle.pcd", 167_198, Encoding::BinaryCompressed) else {
        return;
    };
    let it = t.scalar("intensity").expect("cturtle intensity");
    let (lo, hi) = it
        .values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    assert!(
        hi > lo && lo.is_finite(),
        "cturtle intensity varies: [{lo}, {hi}]"
    );
}

#[test]
fn colored_cloud_is_a_list() {
    let Some(c) = cloud(
        "pcl-test/colored_cloud.pcd",
        1000,
        Encoding::BinaryLittleEndian,
    ) else {
        return;
    };
    assert!(
        c.normals.is_some() && c.scalar("curvature").is_some(),
        "colored_cloud normals + curvature"
    );
    let colors = c.colors.as_ref().expect("colored_cloud rgb");
    let distinct: std::collections::HashSet<_> = colors.iter().collect();
    assert!(
        distinct.len() > 1,
        "colours vary: {} distinct",
        distinct.len()
    );
    assert!(colors.iter().all(|c| c[3] == 255), "rgb gets opaque alpha");
}

#[test]
fn open3d_fragments() {
    for (f, n) in [("cloud_bin_0", 3903), ("cloud_bin_1", 3458)] {
        let Some(c) = cloud(
            &format!("open3d-testdata/Feature/{f}.pcd"),
            n,
            Encoding::BinaryLittleEndian,
        ) else {
            return;
        };
        let nr = c.normals.as_ref().expect("normals");
        let unit = nr.iter().filter(|v| (v.norm() - 1.0).abs() < 1e-3).count();
        assert_eq!(unit, n, "{f}: unit normals");
        let colors = c.colors.as_ref().expect("rgb as float");
        let mean: f64 = colors
            .iter()
            .map(|c| f64::from(c[0]) + f64::from(c[1]) + f64::from(c[2]))
            .sum::<f64>()
            / (3.0 * n as f64);
        // The fragments are dark: mean level 26.6 and 15.4 (checked with a Python decoder
        // of the raw bytes); ~70 % / 60 % of points are not black.
        let lit = colors
            .iter()
            .filter(|c| c[0] > 0 || c[1] > 0 || c[2] > 0)
            .count() as f64
            / n as f64;
        assert!(
            mean > 10.0 && mean < 40.0,
            "{f}: mean colour level {mean}, expected 15-27"
        );
        assert!(
            lit > 0.5,
            "{f}: fraction of non-black points {lit}, expected > 0.5"
        );
    }
}

#[test]
fn organised_frames() {
    let Some(_) = organised(
        "pcl-test/table_scene_mug_stereo_textured.pcd",
        32.0,
        // measured 241: the stereo rig's colours are quantised
        200,
    ) else {
        return;
    };
    let Some(o) = organised("pcl-test/office1.pcd", 17.0, 10_000) else {
        return;
    };
    assert!(
        o.scalars.is_empty(),
        "office1 rgb (F) decoded as colour, not a scalar"
    );
    let Some(_) = organised(
        "pcl-test/grabber_sequences/pcd/frame_20121214T142255.814212.pcd",
        11.6,
        10_000,
    ) else {
        return;
    };
}
