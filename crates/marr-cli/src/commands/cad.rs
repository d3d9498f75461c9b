//! `marr represent` and `marr db`: CAD models, their representations and the model database.

use crate::args::{DbAction, UnitArg};
use crate::progress::Stage;
use anyhow::{bail, Context, Result};
use marr::pipelines::db::{add_part_or_file, list, remove, show, DbAddParams};
use marr::pipelines::model::load_model;
use marr::pipelines::represent::{represent as build, RepresentRequest};
use std::path::Path;

/// `marr represent`.
pub fn represent(
    model: &std::ffi::OsStr,
    egi: Option<usize>,
    egi_per_part: bool,
    gc: bool,
    edges: bool,
    decompose: bool,
    out: &Path,
    force: bool,
    json: bool,
    unit: Option<UnitArg>,
) -> Result<()> {
    let any = egi.is_some() || gc || edges || decompose;
    let req = if any {
        RepresentRequest {
            egi_level: egi,
            egi_per_part,
            gc,
            edges,
            decompose,
            ..Default::default()
        }
    } else {
        RepresentRequest {
            egi_per_part,
            decompose: true,
            ..Default::default()
        }
    };
    // Every file this may write, checked before the work and put in place together.
    let names: Vec<String> = [
        "summary.json",
        "egi.json",
        "egi_parts.json",
        "edges.json",
        "gc.json",
        "parts.json",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain(
        marr::pipelines::represent::PICTURE_FILES
            .iter()
            .map(|s| s.to_string()),
    )
    .collect();
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let set = marr::io::output::OutputDir::begin(out, &name_refs, force)?;
    let loaded = load_model(model, unit.map(|u| u.unit()))?;
    let stage = Stage::start(&format!("representing {}", loaded.name), json);
    let r = build(&loaded.name, &loaded.mesh, &req);
    stage.finish();
    let mut files: Vec<(String, String)> = vec![(
        "summary.json".into(),
        serde_json::to_string_pretty(&r.summary)?,
    )];
    if let Some(e) = &r.egi {
        files.push(("egi.json".into(), serde_json::to_string(e)?));
    }
    if !r.part_egis.is_empty() {
        files.push((
            "egi_parts.json".into(),
            serde_json::to_string(&r.part_egis)?,
        ));
    }
    if let Some(e) = &r.edges {
        files.push(("edges.json".into(), serde_json::to_string(e)?));
    }
    if let Some(g) = &r.gc {
        files.push(("gc.json".into(), serde_json::to_string(g)?));
    }
    if let Some(p) = &r.parts {
        files.push(("parts.json".into(), serde_json::to_string(p)?));
    }
    for (f, text) in &files {
        std::fs::write(set.path(f), text).with_context(|| format!("writing {f}"))?;
    }
    for p in &r.pictures {
        marr::render::save_png(&p.image, &set.path(&p.file), false).map_err(anyhow::Error::msg)?;
    }
    set.commit()?;
    let s = &r.summary;
    if json {
        outln!("{}", serde_json::to_string_pretty(s)?);
        return Ok(());
    }
    outln!(
        "{}: {} vertices, {} faces, area {:.6} m^2, {}",
        s.model,
        s.vertices,
        s.faces,
        s.area_m2,
        if s.watertight {
            "watertight"
        } else {
            "not watertight"
        }
    );
    if let Some(e) = &s.egi {
        outln!(
            "  EGI level {} ({} cells): mass {:.6} m^2, |centroid|/mass {:.2e}, 90% of the area in {} cells{}",
            e.level,
            e.cells,
            e.total_mass_m2,
            e.centroid_rel,
            e.cells_for_90_percent,
            if e.per_part > 0 { format!(", {} part EGIs", e.per_part) } else { String::new() }
        );
    }
    if let Some(e) = &s.edges {
        outln!(
            "  edges: {} ({} convex, {} concave), {:.4} m in {} chains",
            e.edges,
            e.convex,
            e.concave,
            e.length_m,
            e.chains
        );
    }
    if let Some(g) = &s.gc {
        let segs: Vec<String> = g
            .lengths_m
            .iter()
            .zip(&g.mean_radius_m)
            .map(|(l, r)| format!("{:.4} m long, r {:.4} m", l, r))
            .collect();
        outln!(
            "  generalized cylinders: {} segments ({}), {} splits",
            g.segments,
            segs.join("; "),
            g.splits
        );
    }
    if let Some(p) = &s.parts {
        outln!("  parts: {} with {} adjacencies", p.parts, p.adjacencies);
    }
    for (what, why) in &s.failures {
        outln!("  {what}: not built ({why})");
    }
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
    outln!(
        "wrote {} files and {} pictures to {}",
        files.len(),
        r.pictures.len(),
        out.display()
    );
    Ok(())
}

/// `marr db ...`.
pub fn db(action: DbAction, db: &Path, json: bool) -> Result<()> {
    match action {
        DbAction::Add {
            model,
            name,
            unit,
            views,
        } => {
            let params = DbAddParams {
                name,
                unit: unit.map(|u| u.unit()),
                views,
                ..Default::default()
            };
            let stage = Stage::start(&format!("adding {}", model.to_string_lossy()), json);
            let r = add_part_or_file(db, &model, &params)?;
            stage.finish();
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                let kinds: Vec<&str> = r.representations.iter().map(|s| s.kind.as_str()).collect();
                outln!(
                    "added {} ({}, {} vertices, {} triangles, {} views) to {} in {:.2} s: {}",
                    r.name,
                    r.kind,
                    r.vertex_count,
                    r.triangle_count,
                    r.views,
                    db.display(),
                    r.seconds,
                    kinds.join(", ")
                );
                for s in &r.skipped {
                    outln!("  skipped {}: {}", s.kind, s.reason);
                }
            }
            for w in &r.warnings {
                eprintln!("warning: {w}");
            }
        }
        DbAction::List => {
            let objects = list(db)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&objects)?);
            } else if objects.is_empty() {
                outln!("{}: no objects", db.display());
            } else {
                outln!(
                    "{:<24} {:<9} {:>9} {:>10} {:>6} {:>6}  created",
                    "name",
                    "kind",
                    "vertices",
                    "triangles",
                    "reprs",
                    "views"
                );
                for o in &objects {
                    outln!(
                        "{:<24} {:<9} {:>9} {:>10} {:>6} {:>6}  {}",
                        o.name,
                        o.kind.as_str(),
                        o.vertex_count,
                        o.triangle_count,
                        o.representation_count,
                        o.view_count,
                        o.created
                    );
                }
            }
        }
        DbAction::Show { name } => {
            let rec = show(db, &name)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&rec)?);
            } else {
                outln!(
                    "{} ({}), created {}: {} vertices, {} triangles, area {:.6} m^2, mesh {} \
                     bytes, unit of the source {}, {} views",
                    rec.name,
                    rec.kind.as_str(),
                    rec.created,
                    rec.vertex_count,
                    rec.triangle_count,
                    rec.surface_area_m2,
                    rec.mesh_bytes,
                    rec.source_unit,
                    rec.view_count
                );
                outln!("source: {}", serde_json::to_string(&rec.source)?);
                if let Some(b) = &rec.bounding_box {
                    outln!(
                        "bounding box (m): [{:.4}, {:.4}, {:.4}] .. [{:.4}, {:.4}, {:.4}]",
                        b.min.x,
                        b.min.y,
                        b.min.z,
                        b.max.x,
                        b.max.y,
                        b.max.z
                    );
                }
                for r in &rec.representations {
                    outln!(
                        "  representation {:<18} {:>10} bytes ({}) params {}",
                        r.kind,
                        r.data_bytes,
                        r.encoding,
                        r.params
                    );
                }
            }
        }
        DbAction::Remove { name } => {
            let r = remove(db, &name)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!(
                    "removed {} with {} representations and {} views",
                    r.name,
                    r.representations,
                    r.views
                );
            }
        }
        DbAction::Parts => {
            let names = marr::sim::parts::names();
            if json {
                outln!("{}", serde_json::to_string(&names)?);
            } else {
                outln!("{}", names.join("\n"));
            }
        }
    }
    Ok(())
}

/// The flags of `marr scan`.
pub struct ScanArgs {
    pub model: std::ffi::OsString,
    pub sensor: crate::args::SensorArg,
    pub pose: Option<String>,
    pub size: Option<String>,
    pub spacing: Option<f64>,
    pub noise: crate::args::NoiseArg,
    pub sigma: Option<f64>,
    pub seed: u64,
    pub out: std::path::PathBuf,
    pub force: bool,
    pub json: bool,
    pub unit: Option<UnitArg>,
    pub labels_from: Option<std::path::PathBuf>,
}

fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .context("--size must look like 640x480")?;
    let (w, h): (usize, usize) = (w.trim().parse()?, h.trim().parse()?);
    if w == 0 || h == 0 || w * h > 64_000_000 {
        bail!("--size {w}x{h}: each side must be positive and the image at most 64 Mpixel");
    }
    Ok((w, h))
}

fn parse_pose(s: &str, bounds: &marr::geom::Aabb) -> Result<marr::geom::Isometry3<f64>> {
    let p = Path::new(s);
    if p.exists() {
        // The one pose reader (`register --init` uses it too): a scale or a shear is an
        // error, not silently replaced by the nearest rotation.
        return Ok(marr::pipelines::register::read_pose(p)?);
    }
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--pose {s:?}: neither a file nor AZIMUTH,ELEVATION,DISTANCE"))?;
    let [az, el, d] = v[..] else {
        bail!("--pose needs three numbers AZIMUTH,ELEVATION,DISTANCE")
    };
    Ok(marr::pipelines::scan::orbit_pose(az, el, d, bounds)?)
}

/// `marr scan`.
pub fn scan(a: &ScanArgs) -> Result<()> {
    use crate::args::{NoiseArg, SensorArg};
    use marr::pipelines::scan::{
        noise_model, scan_mesh, sim_sensor, write_scan, NoiseKind, ScanRequest, SensorKind,
    };
    let labels = {
        let stem = a
            .out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scan".into());
        a.out.with_file_name(format!("{stem}_labels.png"))
    };
    let preview = marr::render::preview_path(&labels);
    for p in [&a.out, &labels, &preview] {
        super::check_output(p, a.force)?;
    }
    let mut loaded = load_model(&a.model, a.unit.map(|u| u.unit()))?;
    if let Some(brep) = &a.labels_from {
        let stage = Stage::start(&format!("labelling by {}", brep.display()), a.json);
        let l = marr::pipelines::model::label_by_cad_file(&mut loaded, brep)?;
        stage.finish();
        if !a.json {
            eprintln!(
                "labels: {} of {} surfaces of {} used, {:.1} % of triangles within {} mm",
                l.surfaces_used,
                l.surfaces,
                l.file,
                100.0 * l.fraction_within_tolerance,
                l.tolerance_m * 1e3
            );
        }
    }
    let bounds = loaded
        .mesh
        .bounding_box()
        .context("the model has no finite vertex")?;
    let kind = match a.sensor {
        SensorArg::Pinhole => SensorKind::Pinhole,
        SensorArg::Ortho => SensorKind::Orthographic,
        SensorArg::Triangulation => SensorKind::Triangulation,
    };
    let size = a.size.as_deref().map(parse_size).transpose()?;
    let sensor = sim_sensor(kind, size, a.spacing, &bounds)?;
    let noise = noise_model(
        match a.noise {
            NoiseArg::None => NoiseKind::None,
            NoiseArg::Abw => NoiseKind::Abw,
            NoiseArg::Perceptron => NoiseKind::Perceptron,
        },
        a.seed,
        a.sigma,
    )?;
    let world_from_sensor = a
        .pose
        .as_deref()
        .map(|p| parse_pose(p, &bounds))
        .transpose()?;
    let req = ScanRequest {
        sensor,
        world_from_sensor,
        noise,
    };
    let stage = Stage::start(&format!("scanning {}", loaded.name), a.json);
    let out = scan_mesh(&loaded.mesh, &req)?;
    stage.finish();
    write_scan(&out, &a.out, &labels, a.force)?;
    if out.summary.valid == 0 {
        eprintln!(
            "warning: no pixel of {} sees the model (check --pose and --unit: the model's \
             bounding box is {:.4} x {:.4} x {:.4} m)",
            a.out.display(),
            bounds.extent().x,
            bounds.extent().y,
            bounds.extent().z
        );
    }
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&out.summary)?);
    } else {
        let s = &out.summary;
        outln!(
            "{}: {} x {} {} scan, {} valid pixels ({} dropouts, {} mixed, {} shadowed) in {:.3} s -> {}, {} and {}",
            loaded.name, s.width, s.height, s.sensor, s.valid, s.grazing_dropouts, s.mixed, s.camera_shadows,
            s.build_seconds + s.scan_seconds, a.out.display(), labels.display(), preview.display()
        );
    }
    Ok(())
}
