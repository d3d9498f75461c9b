//! `marr classify`: read the view(s), call the classification pipeline (training the
//! database's forest on first use), print the answer. Exit codes: 0 classified, 1 a
//! low-confidence answer (possibly an object not in the database), 2 errors.

use crate::args::ClassifyArgs;
use crate::commands::Exit;
use crate::progress::{Progress, Stage};
use anyhow::{anyhow, bail, Context, Result};
use marr::geom::Isometry3;
use marr::pipelines::classify::{classify_views, ClassifyReport};
use marr::pipelines::recognize::query_view;

/// Runs `marr classify`.
pub fn classify(a: &ClassifyArgs) -> Result<()> {
    run(a).map_err(crate::commands::exit2)
}

fn run(a: &ClassifyArgs) -> Result<()> {
    if a.queries.len() > 1 && a.poses.is_none() {
        bail!(
            "{} views given without --poses: several views are combined in one frame, so each needs its world_from_view pose (a .conf, a trajectory .log or JSON, as `marr merge --poses`)",
            a.queries.len()
        );
    }
    let poses: Vec<Isometry3<f64>> = match &a.poses {
        None => vec![Isometry3::identity()],
        Some(p) => {
            let names: Vec<String> = a
                .queries
                .iter()
                .map(|v| marr::pipelines::merge::view_name(v))
                .collect();
            let given = marr::pipelines::merge::read_view_poses(p, &names)
                .with_context(|| format!("reading {}", p.display()))?;
            let mut out = Vec::new();
            for (name, g) in names.iter().zip(given) {
                out.push(g.ok_or_else(|| anyhow!("{} gives no pose for {name}", p.display()))?);
            }
            out
        }
    };
    let mut queries = Vec::new();
    for (path, pose) in a.queries.iter().zip(poses) {
        let doc = marr::io::read_path(path, &crate::commands::read_options(&a.input)?)
            .with_context(|| format!("reading {}", path.display()))?;
        crate::commands::warn_dropped(path, &doc);
        let q =
            query_view(doc.geometry).with_context(|| format!("{}: as a query", path.display()))?;
        queries.push((q, pose));
    }
    let stage = Stage::start("loading the classifier (trained on first use)", a.json);
    // Training reports cumulative views; the bar appears only when training happens.
    let bar = std::sync::Mutex::new((None::<Progress>, 0usize));
    let quiet = a.json;
    let progress = |done: usize, total: usize| {
        if let Ok(mut b) = bar.lock() {
            let last = b.1;
            let p = b.0.get_or_insert_with(|| {
                Progress::start(
                    "histograms of the stored views (first use)",
                    total as u64,
                    quiet,
                )
            });
            p.inc(done.saturating_sub(last) as u64);
            b.1 = done;
        }
    };
    let report: ClassifyReport = classify_views(&a.db, &queries, &Default::default(), &progress)
        .with_context(|| format!("classifying against {}", a.db.display()))?;
    if let Ok(mut b) = bar.lock() {
        if let Some(p) = b.0.take() {
            p.finish();
        }
    }
    stage.finish();
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let names: Vec<String> = a.queries.iter().map(|q| q.display().to_string()).collect();
        match &report.object {
            Some(o) => outln!(
                "{}: {o} (probability {:.2}){}",
                names.join(" + "),
                report.probabilities.first().map_or(0.0, |p| p.probability),
                if report.low_confidence {
                    ", LOW CONFIDENCE"
                } else {
                    ""
                }
            ),
            None => outln!("{}: no answer", names.join(" + ")),
        }
        if let Some(r) = &report.reason {
            outln!("  {r}");
        }
        let top: Vec<String> = report
            .probabilities
            .iter()
            .take(5)
            .map(|p| format!("{} {:.2}", p.object, p.probability))
            .collect();
        outln!("  probabilities: {}", top.join(", "));
        let rel: Vec<String> = report
            .relations
            .iter()
            .map(|r| format!("{} {:.2}", r.relation, r.importance))
            .collect();
        outln!("  relations that mattered most: {}", rel.join(", "));
        let f = &report.forest;
        outln!(
            "  forest: {} trees over {} objects, {} views, out-of-bag accuracy {:.3} ({}; {:.1} s)",
            f.trees,
            f.classes.len(),
            f.training.views_per_class.iter().sum::<usize>(),
            f.training.oob_accuracy,
            if f.origin.trained_now {
                "trained now and stored in the database"
            } else {
                "loaded from the database"
            },
            report.seconds.forest
        );
    }
    if report.low_confidence {
        return Err(anyhow!(Exit {
            code: 1,
            message: String::new(),
        }));
    }
    Ok(())
}
