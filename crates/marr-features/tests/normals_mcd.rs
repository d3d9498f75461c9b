//! Robust MCD tangent planes (Koivunen and Vezien §3.3, eq. 3) against PCA on a planar patch
//! contaminated by 30 % one-sided gross outliers.
//!
//! The patch is the plane z = 0 sampled on a 41 x 41 grid of 2.5 cm spacing over
//! [0, 1] m^2 with 0.5 mm Gaussian noise. A second surface meets it at a crease: 720 points
//! (30 % of all points) at random on the 45-degree half-plane z = x - 0.5, x in
//! [0.5, 0.82] m, i.e. all on the +z side. Normals are evaluated at the inliers
//! (0.1 <= y <= 0.9 m) whose k = 30 neighbourhood (brute force) holds 20 % to 45 % points of
//! the second surface: contaminated, but under MCD's 50 % breakdown point.

use marr_features::normals::{
    estimate_normals, McdParams, Neighborhood, NormalParams, Orientation, TangentEstimator,
};
use marr_geom::{Point3, PointCloud, Vector3};

fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn gauss(r: &mut impl FnMut() -> f64) -> f64 {
    let (u1, u2) = (r().max(1e-300), r());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn contaminated_plane() -> (PointCloud, Vec<usize>) {
    let mut r = lcg(2024);
    let mut pts = Vec::new();
    let mut eval = Vec::new();
    for i in 0..41 {
        for j in 0..41 {
            let (x, y) = (i as f64 * 0.025, j as f64 * 0.025);
            if (0.1..=0.9).contains(&y) {
                eval.push(pts.len());
            }
            pts.push(Point3::new(x, y, 0.0005 * gauss(&mut r)));
        }
    }
    let inliers = pts.len();
    let outliers = (inliers as f64 * 0.3 / 0.7).round() as usize; // 30 % of all points
    for _ in 0..outliers {
        let x = 0.5 + 0.32 * r();
        pts.push(Point3::new(x, r(), x - 0.5 + 0.0005 * gauss(&mut r)));
    }
    // Keep the points whose 30 nearest neighbours hold 20-45 % outliers.
    let eval: Vec<usize> = eval
        .into_iter()
        .filter(|&i| {
            let mut d: Vec<(f64, usize)> = pts
                .iter()
                .enumerate()
                .map(|(j, p)| ((p - pts[i]).norm_squared(), j))
                .collect();
            d.select_nth_unstable_by(29, |a, b| a.0.total_cmp(&b.0));
            let out = d[..30].iter().filter(|(_, j)| *j >= inliers).count();
            (6..=13).contains(&out)
        })
        .collect();
    assert!(
        eval.len() > 50,
        "enough contaminated neighbourhoods: {}",
        eval.len()
    );
    (PointCloud::from_points(pts), eval)
}

fn errors_deg(cloud: &PointCloud, eval: &[usize], estimator: TangentEstimator) -> Vec<f64> {
    let params = NormalParams {
        neighborhood: Neighborhood::Knn(30),
        estimator,
        orientation: Orientation::Viewpoint(Point3::new(0.5, 0.5, 10.0)),
    };
    let r = estimate_normals(cloud, &params).expect("normals");
    let mut e: Vec<f64> = eval
        .iter()
        .map(|&i| {
            r.normals[i]
                .dot(&Vector3::z())
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        })
        .collect();
    e.sort_by(f64::total_cmp);
    e
}

#[test]
fn mcd_rejects_one_sided_outliers_where_pca_fails() {
    let (cloud, eval) = contaminated_plane();
    let pca = errors_deg(&cloud, &eval, TangentEstimator::Pca);
    let mcd = errors_deg(&cloud, &eval, TangentEstimator::Mcd(McdParams::default()));
    let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f) as usize];
    eprintln!(
        "{} points; PCA: median {:.2} deg, 90% {:.2}; MCD: median {:.3} deg, 90% {:.3}, max {:.3}",
        eval.len(),
        q(&pca, 0.5),
        q(&pca, 0.9),
        q(&mcd, 0.5),
        q(&mcd, 0.9),
        q(&mcd, 1.0)
    );
    assert!(
        q(&pca, 0.5) > 5.0,
        "PCA near a 45-degree crease (30% of points on the second plane): median error {} deg should exceed 5 deg",
        q(&pca, 0.5)
    );
    assert!(
        q(&mcd, 0.5) < 1.0,
        "MCD (h = N/2 + 1): median error {} deg should be under 1 deg",
        q(&mcd, 0.5)
    );
    assert!(
        q(&mcd, 0.9) < 1.0,
        "MCD: 90th percentile error {} deg should be under 1 deg",
        q(&mcd, 0.9)
    );
}

#[test]
fn mcd_is_deterministic_and_thread_independent() {
    let (cloud, _) = contaminated_plane();
    let params = NormalParams {
        neighborhood: Neighborhood::Knn(20),
        estimator: TangentEstimator::Mcd(McdParams {
            seed: 9,
            ..Default::default()
        }),
        orientation: Orientation::Viewpoint(Point3::new(0.5, 0.5, 10.0)),
    };
    let a = estimate_normals(&cloud, &params).expect("normals");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let b = pool.install(|| estimate_normals(&cloud, &params).expect("normals"));
    assert_eq!(
        a.normals, b.normals,
        "MCD normals do not depend on the thread count"
    );
    assert_eq!(a.surface_variation, b.surface_variation);
    assert!(
        a.neighbor_counts.iter().all(|&c| c == 11),
        "h = floor(20/2) + 1 = 11 of 20 neighbours"
    );
}
