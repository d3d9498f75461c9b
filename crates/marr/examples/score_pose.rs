//! Scores a known pose of an object in a range view exactly as recognition verifies its
//! candidates, then refines it as a coarse pose would be: where recognition fails on a view,
//! this tells whether verification or the search for a pose is to blame.
//!
//! ```text
//! cargo run --release -p marr --example score_pose -- DB VIEW OBJECT 'r00 r01 ... r33'
//! ```
//! The pose is `sensor_from_model` as 16 numbers, row-major (metres).
use marr::geom::Isometry3;
use marr::pipelines::recognize::{open_recognizer, query_view};
use marr::recognize::recognizer::RecognizeParams;
use nalgebra::Matrix4;
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() == 5,
        "usage: score_pose DB VIEW OBJECT 'sixteen numbers'"
    );
    let rec = open_recognizer(Path::new(&a[1]))?;
    let doc = marr::io::read_path(Path::new(&a[2]), &Default::default())?;
    let q = query_view(doc.geometry)?;
    let v: Vec<f64> = a[4]
        .split([' ', ','])
        .filter(|s| !s.is_empty())
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    anyhow::ensure!(v.len() == 16, "the pose needs 16 numbers, got {}", v.len());
    let m = Matrix4::from_row_slice(&v);
    let pose = marr::geom::transform::isometry_from_matrix(&m)
        .ok_or_else(|| anyhow::anyhow!("not a rigid transform"))?;
    let truth: Isometry3<f64> = q.file_from_query.inverse() * pose;
    let params = RecognizeParams::default();
    match rec.score_pose(&q.image, &a[3], &truth, &params)? {
        Some(v) => println!("at the given pose: {v:?}"),
        None => println!("no object {}", a[3]),
    }
    if let Some((p, v)) = rec.refine_from(&q.image, &a[3], &truth, &params)? {
        let d = p.inverse() * truth;
        println!(
            "refined from it: score {:.3}, moved {:.2} mm / {:.2} deg; {v:?}",
            v.score,
            d.translation.vector.norm() * 1e3,
            d.rotation.angle().to_degrees()
        );
    }
    Ok(())
}
