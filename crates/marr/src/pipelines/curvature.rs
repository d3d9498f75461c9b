//! `marr curvature`: principal curvatures, H, K, shape index and curvedness for whatever a
//! file holds, plus the pictures a person would rather look at.

use crate::render::{
    add_color_bar, add_legend, palette_image, scalar_image, scalar_image_with_bar, ColorBar,
    ColorMap, LegendEntry,
};
use marr_features::curvature::cloud::{curvature_cloud, CloudCurvatureParams, CloudNeighborhood};
use marr_features::curvature::mesh::curvature_mesh;
use marr_features::curvature::smooth::SmoothingParams;
use marr_features::curvature::{
    curvature_range_image, CurvatureField, GridCurvatureParams, GridMethod,
};
use marr_features::hk::{classify_hk, HkClass, HkMap, HkParams};
use marr_features::normals::{estimate_normals, NormalParams};
use marr_features::shape::{curvedness, ShapeIndex};
use marr_features::FeatureError;
use marr_geom::{PointCloud, ScalarField};
use marr_io::Geometry;
use serde::Serialize;

/// Which curvature estimator to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Estimator {
    /// Range images: least-squares bicubic on 5 x 5 windows (seed 001 §4.1.2).
    Bicubic,
    /// Range images: least-squares quadric on 5 x 5 windows.
    Quadric,
    /// Range images: central finite differences (seed 000).
    FiniteDifference,
    /// Clouds: local quadric in each point's tangent frame.
    CloudQuadric,
    /// Meshes: Meyer et al. discrete operators.
    Mesh,
}

impl Estimator {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::Bicubic => "bicubic",
            Estimator::Quadric => "quadric",
            Estimator::FiniteDifference => "finite-difference",
            Estimator::CloudQuadric => "cloud-quadric",
            Estimator::Mesh => "mesh",
        }
    }
}

/// Parameters of [`curvature_for`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvatureRequest {
    /// Estimator (`None`: bicubic for range images, cloud quadric for clouds, mesh for meshes).
    pub estimator: Option<Estimator>,
    /// Curvature-consistency smoothing iterations (range images; 0 = off; default 15, seed
    /// 001's). Measured on a 240 x 240 view of an 80 mm sphere, 1.5 mm pixels, 0.08 mm range
    /// noise: median k1/k2 error 30 % without smoothing, about 1 % with it.
    pub smooth_iterations: usize,
    /// Neighbours of the cloud estimator.
    pub k: usize,
    /// Planarity threshold of the shape index (1/m): both |k| below it = planar.
    pub planar_threshold: f64,
    /// HK thresholds (range images).
    pub hk: HkParams,
}

impl Default for CurvatureRequest {
    fn default() -> Self {
        Self {
            estimator: None,
            smooth_iterations: 15,
            k: 20,
            planar_threshold: marr_features::shape::ShapeClassParams::default().planar_threshold,
            hk: HkParams::default(),
        }
    }
}

/// Pictures of a range image's curvature: the image grid (row-major, one pixel per range
/// pixel) at the top left, and on its right a colour bar (scalars) or a legend (classes),
/// which only add columns (and rows for an image shorter than the bar; `marr_viz`'s layout).
#[derive(Debug, Clone)]
pub struct CurvaturePictures {
    /// Mean curvature H, diverging colours, with a colour bar in 1/m.
    pub mean: image::RgbImage,
    /// Gaussian curvature K, diverging colours, with a colour bar in 1/m^2.
    pub gaussian: image::RgbImage,
    /// Koenderink shape index on [-1, 1] (turbo); planar pixels grey; with a colour bar and a
    /// `planar` swatch.
    pub shape_index: image::RgbImage,
    /// HK class map, with a legend of the classes present ([`hk_legend`]).
    pub hk: image::RgbImage,
}

/// The order HK classes are listed in (reports and legends).
pub const HK_CLASSES: [HkClass; 9] = [
    HkClass::Peak,
    HkClass::Pit,
    HkClass::Ridge,
    HkClass::Valley,
    HkClass::Flat,
    HkClass::SaddleRidge,
    HkClass::SaddleValley,
    HkClass::Minimal,
    HkClass::Unknown,
];

/// Colour of planar pixels in the shape-index picture.
pub const PLANAR_COLOR: [u8; 3] = [128, 128, 128];

/// The legend of an HK class picture: one entry ([`HkClass::color`], [`hk_name`]) per class
/// that at least one pixel has, in [`HK_CLASSES`] order. `unknown` (black, also where there
/// is no return) is listed when present.
pub fn hk_legend(classes: &[HkClass]) -> Vec<LegendEntry> {
    HK_CLASSES
        .iter()
        .filter(|c| classes.contains(c))
        .map(|c| LegendEntry::new(c.color(), hk_name(*c)))
        .collect()
}

/// The picture of an HK class map over a `width x height` grid, with its legend
/// ([`hk_legend`]).
pub fn hk_picture(classes: &[HkClass], width: usize, height: usize) -> image::RgbImage {
    let colors: Vec<Option<[u8; 3]>> = classes
        .iter()
        .map(|c| (*c != HkClass::Unknown).then(|| c.color()))
        .collect();
    add_legend(&palette_image(&colors, width, height), &hk_legend(classes))
}

/// Summary of a curvature run (the JSON of `marr curvature --json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CurvatureSummary {
    /// Estimator used.
    pub estimator: String,
    /// Samples (points, valid pixels or vertices).
    pub samples: usize,
    /// Samples with a finite curvature.
    pub estimated: usize,
    /// Median |H| (1/m) over estimated samples.
    pub median_abs_mean: f64,
    /// Median |K| (1/m^2).
    pub median_abs_gaussian: f64,
    /// Fraction of estimated samples labelled planar by the shape-index threshold.
    pub planar_fraction: f64,
    /// HK class counts (range images), as (class name, pixels).
    pub hk_counts: Vec<(String, usize)>,
    /// Curvature-consistency smoothing iterations applied (range images; 0 for clouds and
    /// meshes).
    pub smoothing_iterations: usize,
    /// Seconds spent.
    pub seconds: f64,
}

/// The outcome of [`curvature_for`].
#[derive(Debug, Clone)]
pub struct CurvatureOutput {
    /// Points with normals and scalars `k1 k2 H K shape_index shape_index_cosmos curvedness`.
    pub cloud: PointCloud,
    /// The full field (per sample of the input: pixel for range images).
    pub field: CurvatureField,
    /// HK map (range images).
    pub hk: Option<HkMap>,
    /// Pictures (range images).
    pub pictures: Option<CurvaturePictures>,
    /// Summary.
    pub summary: CurvatureSummary,
}

use marr_geom::median::median_finite as median;

/// Per-sample scalar fields of a curvature field, in the order of `indices`.
fn scalars(field: &CurvatureField, indices: &[usize], planar: f64) -> Vec<ScalarField> {
    let pick = |v: &[f64]| indices.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let si: Vec<ShapeIndex> = indices
        .iter()
        .map(|&i| ShapeIndex::koenderink(field.k1[i], field.k2[i], planar))
        .collect();
    let si_k = si
        .iter()
        .map(|s| {
            if let ShapeIndex::Value(v) = s {
                *v
            } else {
                f64::NAN
            }
        })
        .collect();
    let si_c = si
        .iter()
        .map(|s| match s {
            ShapeIndex::Undefined => f64::NAN,
            other => other.cosmos_value(),
        })
        .collect();
    let curv = indices
        .iter()
        .map(|&i| curvedness(field.k1[i], field.k2[i]))
        .collect();
    vec![
        ScalarField::new("k1", pick(&field.k1)),
        ScalarField::new("k2", pick(&field.k2)),
        ScalarField::new("H", pick(&field.mean)),
        ScalarField::new("K", pick(&field.gaussian)),
        ScalarField::new("shape_index", si_k),
        ScalarField::new("shape_index_cosmos", si_c),
        ScalarField::new("curvedness", curv),
    ]
}

/// Name of an HK class, for reports.
pub fn hk_name(c: HkClass) -> &'static str {
    match c {
        HkClass::Peak => "peak",
        HkClass::Pit => "pit",
        HkClass::Ridge => "ridge",
        HkClass::Valley => "valley",
        HkClass::Flat => "flat",
        HkClass::SaddleRidge => "saddle ridge",
        HkClass::SaddleValley => "saddle valley",
        HkClass::Minimal => "minimal",
        HkClass::Unknown => "unknown",
    }
}

/// Pictures of a curvature field and HK map over a `width x height` grid.
pub fn curvature_pictures(
    field: &CurvatureField,
    hk: &HkMap,
    width: usize,
    height: usize,
    planar: f64,
) -> CurvaturePictures {
    let si: Vec<Option<[u8; 3]>> = (0..field.len())
        .map(
            |i| match ShapeIndex::koenderink(field.k1[i], field.k2[i], planar) {
                ShapeIndex::Value(v) => {
                    let p = scalar_image(&[v], 1, 1, ColorMap::Turbo, Some((-1.0, 1.0)));
                    Some(p.get_pixel(0, 0).0)
                }
                ShapeIndex::Planar => Some(PLANAR_COLOR),
                ShapeIndex::Undefined => None,
            },
        )
        .collect();
    let mut si_bar = ColorBar::new(ColorMap::Turbo, (-1.0, 1.0), "shape index", "");
    si_bar
        .swatches
        .push(LegendEntry::new(PLANAR_COLOR, "planar"));
    CurvaturePictures {
        mean: scalar_image_with_bar(
            &field.mean,
            width,
            height,
            ColorMap::Diverging,
            None,
            "H",
            "1/m",
        ),
        gaussian: scalar_image_with_bar(
            &field.gaussian,
            width,
            height,
            ColorMap::Diverging,
            None,
            "K",
            "1/m^2",
        ),
        shape_index: add_color_bar(&palette_image(&si, width, height), &si_bar),
        hk: hk_picture(&hk.classes, width, height),
    }
}

/// Estimates curvature for a geometry.
///
/// # Errors
/// [`FeatureError`] for an estimator that does not fit the input (a grid estimator on an
/// unorganised cloud), invalid parameters or an input with too few points.
pub fn curvature_for(
    geometry: &Geometry,
    req: &CurvatureRequest,
) -> Result<CurvatureOutput, FeatureError> {
    let t = std::time::Instant::now();
    let default = match geometry {
        Geometry::Range(_) => Estimator::Bicubic,
        Geometry::Cloud(_) => Estimator::CloudQuadric,
        Geometry::Mesh(_) => Estimator::Mesh,
    };
    let est = req.estimator.unwrap_or(default);
    let planar = req.planar_threshold;
    let (cloud, field, hk) = match (geometry, est) {
        (
            Geometry::Range(img),
            Estimator::Bicubic | Estimator::Quadric | Estimator::FiniteDifference,
        ) => {
            let method = match est {
                Estimator::Bicubic => GridMethod::Bicubic5x5,
                Estimator::Quadric => GridMethod::Quadric5x5,
                _ => GridMethod::FiniteDifference,
            };
            let params = GridCurvatureParams {
                method,
                smoothing: (req.smooth_iterations > 0).then(|| SmoothingParams {
                    iterations: req.smooth_iterations,
                    ..Default::default()
                }),
                ..Default::default()
            };
            let field = curvature_range_image(img, &params)?;
            let hk = classify_hk(
                &field.mean,
                &field.gaussian,
                &img.valid,
                img.width,
                img.height,
                &req.hk,
            )?;
            let mut cloud = img.to_cloud();
            let idx: Vec<usize> = cloud
                .pixel_of_point
                .iter()
                .flatten()
                .map(|&i| i as usize)
                .collect();
            cloud.normals = Some(idx.iter().map(|&i| field.normals[i]).collect());
            cloud.scalars.extend(scalars(&field, &idx, planar));
            (cloud, field, Some(hk))
        }
        (Geometry::Range(_), _) | (Geometry::Cloud(_), Estimator::CloudQuadric) => {
            let mut cloud = geometry.to_cloud();
            let normals = match &cloud.normals {
                Some(n) => n.clone(),
                None => estimate_normals(&cloud, &NormalParams::default())?.normals,
            };
            let params = CloudCurvatureParams {
                neighborhood: CloudNeighborhood::Knn(req.k),
            };
            let field = curvature_cloud(&cloud, Some(&normals), &params)?;
            let idx: Vec<usize> = (0..cloud.len()).collect();
            cloud.normals = Some(field.normals.clone());
            cloud.scalars.extend(scalars(&field, &idx, planar));
            (cloud, field, None)
        }
        (Geometry::Mesh(m), Estimator::Mesh) => {
            let mc = curvature_mesh(m);
            let mut cloud = m.to_cloud();
            let idx: Vec<usize> = (0..cloud.len()).collect();
            cloud.normals = Some(mc.field.normals.clone());
            cloud.scalars.extend(scalars(&mc.field, &idx, planar));
            (cloud, mc.field, None)
        }
        (Geometry::Mesh(m), Estimator::CloudQuadric) => {
            let mut cloud = m.to_cloud();
            let normals = m.compute_vertex_normals();
            let params = CloudCurvatureParams {
                neighborhood: CloudNeighborhood::Knn(req.k),
            };
            let field = curvature_cloud(&cloud, Some(&normals), &params)?;
            let idx: Vec<usize> = (0..cloud.len()).collect();
            cloud.normals = Some(field.normals.clone());
            cloud.scalars.extend(scalars(&field, &idx, planar));
            (cloud, field, None)
        }
        (g, e) => {
            return Err(FeatureError::InvalidParameter {
                name: "estimator",
                reason: format!(
                    "{} does not apply to a {}",
                    e.name(),
                    g.kind().replace('_', " ")
                ),
            })
        }
    };
    let est_idx: Vec<usize> = (0..field.len())
        .filter(|&i| field.k1[i].is_finite())
        .collect();
    let planar_n = est_idx
        .iter()
        .filter(|&&i| {
            matches!(
                ShapeIndex::koenderink(field.k1[i], field.k2[i], planar),
                ShapeIndex::Planar
            )
        })
        .count();
    let hk_counts = hk
        .as_ref()
        .map(|m| {
            let mut counts: Vec<(String, usize)> = Vec::new();
            for c in HK_CLASSES {
                counts.push((
                    hk_name(c).into(),
                    m.classes.iter().filter(|&&x| x == c).count(),
                ));
            }
            counts
        })
        .unwrap_or_default();
    let pictures = match (geometry, &hk) {
        (Geometry::Range(img), Some(hk)) => Some(curvature_pictures(
            &field, hk, img.width, img.height, planar,
        )),
        _ => None,
    };
    let summary = CurvatureSummary {
        estimator: est.name().into(),
        samples: cloud.len(),
        estimated: est_idx.len(),
        median_abs_mean: median(est_idx.iter().map(|&i| field.mean[i].abs()).collect()),
        median_abs_gaussian: median(est_idx.iter().map(|&i| field.gaussian[i].abs()).collect()),
        planar_fraction: if est_idx.is_empty() {
            0.0
        } else {
            planar_n as f64 / est_idx.len() as f64
        },
        hk_counts,
        smoothing_iterations: match (geometry, est) {
            (
                Geometry::Range(_),
                Estimator::Bicubic | Estimator::Quadric | Estimator::FiniteDifference,
            ) => req.smooth_iterations,
            _ => 0,
        },
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok(CurvatureOutput {
        cloud,
        field,
        hk,
        pictures,
        summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use marr_geom::{Point3, RangeImage, SensorModel};

    /// The HK legend lists exactly the classes that have pixels, in report order, with
    /// their colours; the picture keeps the class map at the top left.
    #[test]
    fn hk_legend_lists_exactly_the_classes_present() {
        let classes = [
            HkClass::Ridge,
            HkClass::Peak,
            HkClass::Unknown,
            HkClass::Ridge,
            HkClass::SaddleValley,
            HkClass::Peak,
        ];
        let legend = hk_legend(&classes);
        let names: Vec<&str> = legend.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["peak", "ridge", "saddle valley", "unknown"]);
        for e in &legend {
            let c = HK_CLASSES.iter().find(|c| hk_name(**c) == e.name).unwrap();
            assert_eq!(e.color, c.color());
        }
        let img = hk_picture(&classes, 3, 2);
        assert!(img.width() > 3);
        assert_eq!(img.get_pixel(0, 0).0, HkClass::Ridge.color());
        assert_eq!(img.get_pixel(2, 0).0, [0, 0, 0], "unknown stays black");
        assert_eq!(img.get_pixel(2, 1).0, HkClass::Peak.color());
        for c in [
            HkClass::Pit,
            HkClass::Flat,
            HkClass::Minimal,
            HkClass::Valley,
        ] {
            assert!(
                !img.pixels().any(|p| p.0 == c.color()),
                "{} absent, not drawn",
                hk_name(c)
            );
        }
        assert!(hk_legend(&[]).is_empty());
    }

    /// Issue 14 item 4: a 240 x 240 orthographic view of an 80 mm sphere, 1.5 mm pixels,
    /// 0.08 mm Gaussian range noise (fixed seed). At the defaults the median k1 and k2 are
    /// within 5 % of 1/r (measured about 1 %), and the summary says the smoothing used.
    #[test]
    fn default_curvature_of_a_noisy_sphere_view_is_within_5_percent() {
        let (w, px, r) = (240usize, 0.0015, 0.08);
        let mut img = RangeImage::new(
            w,
            w,
            SensorModel::Orthographic {
                x0: -(w as f64 - 1.0) * px / 2.0,
                y0: -(w as f64 - 1.0) * px / 2.0,
                dx: px,
                dy: px,
            },
        );
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut uniform = || {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        for row in 0..w {
            for col in 0..w {
                let x = -(w as f64 - 1.0) * px / 2.0 + col as f64 * px;
                let y = -(w as f64 - 1.0) * px / 2.0 + row as f64 * px;
                let rr = x * x + y * y;
                if rr >= 0.95 * r * r {
                    continue;
                }
                // Box-Muller: a Gaussian sample of 0.08 mm.
                let (u1, u2) = (uniform().max(1e-300), uniform());
                let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * 8e-5;
                let i = row * w + col;
                img.points[i] = Point3::new(x, y, 0.5 - (r * r - rr).sqrt() + n);
                img.valid[i] = true;
            }
        }
        let out =
            curvature_for(&Geometry::Range(img.clone()), &CurvatureRequest::default()).unwrap();
        assert_eq!(out.summary.smoothing_iterations, 15);
        let inner: Vec<usize> = (0..img.len())
            .filter(|&i| {
                let p = img.points[i];
                img.valid[i] && p.x * p.x + p.y * p.y < 0.6 * r * r
            })
            .collect();
        let rel = |v: &[f64]| {
            let mut e: Vec<f64> = inner
                .iter()
                .map(|&i| v[i])
                .filter(|v| v.is_finite())
                .map(|k| (k.abs() * r - 1.0).abs())
                .collect();
            e.sort_by(f64::total_cmp);
            e[e.len() / 2]
        };
        let (e1, e2) = (rel(&out.field.k1), rel(&out.field.k2));
        assert!(
            e1 < 0.05 && e2 < 0.05,
            "median k1 error {e1:.3}, k2 {e2:.3}"
        );
        let raw = curvature_for(
            &Geometry::Range(img),
            &CurvatureRequest {
                smooth_iterations: 0,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(rel(&raw.field.k1) > e1, "smoothing helps");
    }
}
