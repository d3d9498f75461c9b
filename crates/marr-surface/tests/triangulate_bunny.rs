//! Tolerance triangulation of a real Cyberware range scan (Stanford bunny `bun000.ply`,
//! 512 x 400 grid, a `Scanner` sensor model: triangulated over the pixel grid).
#![allow(clippy::unwrap_used)]

use marr_io::{read_path, Geometry, ReadOptions};
use marr_surface::triangulate::{
    point_triangle_distance, triangulate_range_image, TriangulateParams,
};

#[test]
fn bunny_scan_to_half_a_millimetre() {
    let Some(path) = marr_testkit::data_path("stanford-bunny/data/bun000.ply") else {
        eprintln!("SKIP: stanford-bunny/data/bun000.ply missing");
        return;
    };
    let doc = read_path(&path, &ReadOptions::default()).unwrap();
    let Geometry::Range(img) = doc.geometry else {
        panic!("bun000.ply must load as a range image");
    };
    assert_eq!((img.width, img.height), (512, 400));
    let tol = 0.0005;
    let t = triangulate_range_image(
        &img,
        &TriangulateParams {
            tolerance: tol,
            ..Default::default()
        },
    )
    .unwrap();
    let s = t.stats;
    let grid_valid_cells = {
        let mut c = 0usize;
        for r in 0..img.height - 1 {
            for col in 0..img.width - 1 {
                let i = r * img.width + col;
                let n = [i, i + 1, i + img.width, i + img.width + 1]
                    .iter()
                    .filter(|&&j| img.valid[j])
                    .count();
                c += usize::from(n == 4) * 2 + usize::from(n == 3);
            }
        }
        c
    };
    eprintln!(
        "bun000 tol {tol}: {} valid pixels, {} vertices, {} triangles vs {} grid triangles over \
         valid pixels ({:.2} %) and {} full grid; max error {:.3e} m, mean {:.3e} m, {} cut, \
         {} uncovered, {} insertions, {} removals, {:.2} s",
        s.input_points,
        s.vertices,
        s.triangles,
        grid_valid_cells,
        100.0 * s.triangles as f64 / grid_valid_cells as f64,
        s.grid_triangles,
        s.max_error_m,
        s.mean_error_m,
        s.cut_triangles,
        s.uncovered_points,
        s.insertions,
        s.removals,
        s.seconds
    );
    assert_eq!(
        s.input_points, 40_256,
        "PROVENANCE: bun000 has 40,256 samples"
    );
    assert!(
        s.max_error_m <= tol,
        "max error {} <= tol {tol}",
        s.max_error_m
    );
    // Independent re-check of the reported error on every 7th covered pixel: the distance to
    // the triangle containing it in the pixel domain is an upper bound of the mesh distance,
    // so scan all triangles whose domain box holds the pixel.
    let mut worst = 0.0f64;
    let mut outside = 0usize;
    for (k, i) in (0..img.len()).filter(|&i| img.valid[i]).enumerate() {
        if k % 7 != 0 {
            continue;
        }
        let (u, v) = ((i % img.width) as f64, (i / img.width) as f64);
        let mut best = f64::INFINITY;
        for f in &t.mesh.faces {
            let q = f.map(|x| t.domain[x as usize]);
            let (umin, umax) = (
                q[0].x.min(q[1].x).min(q[2].x),
                q[0].x.max(q[1].x).max(q[2].x),
            );
            let (vmin, vmax) = (
                q[0].y.min(q[1].y).min(q[2].y),
                q[0].y.max(q[1].y).max(q[2].y),
            );
            if u < umin || u > umax || v < vmin || v > vmax {
                continue;
            }
            let o = |a: &nalgebra::Point2<f64>, b: &nalgebra::Point2<f64>| {
                (b.x - a.x) * (v - a.y) - (b.y - a.y) * (u - a.x)
            };
            let s = [o(&q[0], &q[1]), o(&q[1], &q[2]), o(&q[2], &q[0])];
            if !(s.iter().all(|&x| x >= 0.0) || s.iter().all(|&x| x <= 0.0)) {
                continue;
            }
            let p = f.map(|x| t.mesh.vertices[x as usize]);
            best = best.min(point_triangle_distance(&img.points[i], &p[0], &p[1], &p[2]));
        }
        if best.is_finite() {
            worst = worst.max(best);
        } else {
            outside += 1;
        }
    }
    assert!(
        outside <= s.uncovered_points,
        "{outside} sampled pixels outside every triangle, {} uncovered in total",
        s.uncovered_points
    );
    assert!(
        worst <= tol * (1.0 + 1e-9),
        "independent check: worst sampled distance {worst}"
    );
    // Far fewer triangles than the grid; measured 4.1 % (3255 of 79312) of the valid-pixel grid at 0.5 mm
    // (the scan is noisy at the 0.1-0.3 mm level and its borders are ragged).
    assert!(
        s.triangles * 10 < grid_valid_cells,
        "{} triangles must be < 10 % of the {} grid triangles over valid pixels",
        s.triangles,
        grid_valid_cells
    );
    assert!(
        s.uncovered_points * 100 < s.input_points,
        "uncovered {} < 1 %",
        s.uncovered_points
    );
}
