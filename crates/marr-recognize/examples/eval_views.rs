//! Recognises every view of a query folder against a model database in one process and
//! scores the answers against the folder's ground truth: top-1 object, ADD-S under 2 % of
//! the model's diameter, the fraction of the database examined and the seconds per stage.
//!
//! ```text
//! cargo run --release -p marr-recognize --example eval_views -- DB QUERY_DIR [key=value ...]
//! ```
//!
//! `QUERY_DIR/truth.json` lists the views: `[{"file", "object", "sensor_from_model"}]`
//! (a view whose `object` is not in the database must be rejected; `sensor_from_model` a 4 x 4 row-major matrix in metres). The views are
//! organised PCD/PLY grids; a grid without a sensor model gets the pinhole its points fit.
//! Keys override [`RecognizeParams`] fields: `clusters`, `clusters_per_object`, `views`,
//! `views_per_object`, `signature_views`, `leaf_views`, `sweep_objects`.

use marr_geom::{Isometry3, SensorModel};
use marr_io::format::{read_path, Geometry, ReadOptions};
use marr_recognize::db::ModelDb;
use marr_recognize::metrics::{add_s, stride_subset};
use marr_recognize::{IndexParams, RecognizeParams, Recognizer};
use marr_represent::sampling::{sample_surface, SamplingParams};
use nalgebra::Matrix4;
use std::path::Path;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [db, dir, overrides @ ..] = args.as_slice() else {
        return Err("usage: eval_views DB QUERY_DIR [key=value ...]".into());
    };
    let mut params = RecognizeParams::default();
    let mut index = IndexParams::default();
    for kv in overrides {
        let (k, v) = kv.split_once('=').ok_or("overrides are key=value")?;
        let v: usize = v.parse()?;
        match k {
            "clusters" => params.clusters = v,
            "clusters_per_object" => params.clusters_per_object = v,
            "views" => params.views = v,
            "views_per_object" => params.views_per_object = v,
            "signature_views" => params.signature_views = v,
            "leaf_views" => index.leaf_views = v,
            "sweep_objects" => params.sweep_objects = v,
            _ => return Err(format!("unknown key {k}").into()),
        }
    }
    let t = Instant::now();
    let store = ModelDb::open_existing(db)?;
    let rec = Recognizer::from_store_with(&store, &index)?;
    println!(
        "database: {} views, {} clusters, {} index leaves, loaded in {:.2} s",
        rec.views.len(),
        rec.clusters.len(),
        rec.leaves().len(),
        t.elapsed().as_secs_f64()
    );
    let truth: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(Path::new(dir).join("truth.json"))?)?;
    let (mut n, mut correct, mut adds_ok, mut examined) = (0usize, 0usize, 0usize, 0.0);
    let mut seconds = [0.0f64; 3];
    for t in &truth {
        let file = t["file"].as_str().ok_or("truth entry without file")?;
        let doc = read_path(&Path::new(dir).join(file), &ReadOptions::default())?;
        let Geometry::Range(mut img) = doc.geometry else {
            return Err(format!("{file}: not an organised grid").into());
        };
        if matches!(img.sensor, SensorModel::Scanner { .. }) {
            if let Some(k) = img.fit_pinhole(0.5) {
                img.sensor = SensorModel::Pinhole(k);
            }
        }
        let r = match rec.recognize(&img, &params) {
            Ok(r) => r,
            Err(e) => {
                println!("{file:30} error: {e}");
                n += 1;
                continue;
            }
        };
        n += 1;
        examined += r.examined_views as f64 / r.database_views as f64;
        seconds[0] += r.seconds.features;
        seconds[1] += r.seconds.retrieval;
        seconds[2] += r.seconds.verification;
        let want = t["object"]
            .as_str()
            .filter(|w| rec.objects.iter().any(|o| o.name == *w));
        let ok = r.object.as_deref() == want;
        correct += usize::from(ok);
        let mut line = format!(
            "{file:30} got {:20} score {:.3} examined {:4} ({:.1} s)",
            r.object.as_deref().unwrap_or("-"),
            r.score,
            r.examined_views,
            r.seconds.total
        );
        if let (true, Some(name), Some(found)) = (ok, want, r.sensor_from_model) {
            let m: Vec<f64> = t["sensor_from_model"]
                .as_array()
                .ok_or("truth without sensor_from_model")?
                .iter()
                .flat_map(|row| row.as_array().into_iter().flatten())
                .filter_map(serde_json::Value::as_f64)
                .collect();
            let truth_pose: Isometry3<f64> =
                nalgebra::try_convert(Matrix4::from_row_slice(&m)).ok_or("truth not rigid")?;
            let obj = rec
                .objects
                .iter()
                .find(|o| o.name == name)
                .ok_or("object")?;
            // About 3,000 points spread evenly over the surface (mesh vertices crowd where
            // the tessellation is fine and would weight those parts).
            let area = obj.mesh.area();
            let samples = sample_surface(
                &obj.mesh,
                &SamplingParams {
                    resolution_m: (area / 3000.0).sqrt(),
                    ..Default::default()
                },
            )?;
            let pts = stride_subset(&samples.cloud.points, 3000);
            let diam = obj.mesh.bounding_box().map(|b| b.diagonal()).unwrap_or(1.0);
            let a = add_s(&pts, &found, &truth_pose) / diam;
            adds_ok += usize::from(a < 0.02);
            line += &format!(" ADD-S {:.2} %", 100.0 * a);
        } else if !ok {
            line += "  <-- WRONG";
        }
        println!("{line}");
    }
    let k = n.max(1) as f64;
    println!(
        "correct {correct}/{n}; ADD-S < 2 % {adds_ok}/{correct}; examined {:.1} % of the database; \
         seconds per query: features {:.3}, retrieval {:.4}, verification {:.3}",
        100.0 * examined / k,
        seconds[0] / k,
        seconds[1] / k,
        seconds[2] / k
    );
    Ok(())
}
