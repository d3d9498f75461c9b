//! Scenes of several triangle-mesh parts for the range-sensor simulator, and the
//! simulated scan with its per-pixel ground truth.
//!
//! A [`Scene`] holds one [`Bvh`] per part, built in the part's own frame, and the part's
//! pose `world_from_part`. A world ray is moved into each part's frame (a rigid motion keeps
//! the ray parameter), parts whose world bounding box the ray misses are skipped, and the
//! closest hit over all parts wins, so parts occlude each other naturally. Building one tree
//! per part lets a database re-pose the same parts for many views without rebuilding.
//!
//! # Labels
//! Every part has an id `>= 1` (0 means "no return"). The **surface label** of a face is
//! `TriangleMesh::face_labels[face]` when the mesh has labels, else the face index. The
//! combined label written to `RangeImage::labels` is
//! `part_id * label_stride + surface_label`, where `label_stride` is 1000 when every surface
//! label of the scene is below 1000 (so part 3, surface 7 reads `3007`) and otherwise the
//! smallest power of ten above the largest surface label; [`SimScan::label_stride`] records
//! it. The separate per-pixel `part`, `face` and `surface` arrays of [`SimScan`] hold the
//! same truth unencoded.
//!
//! # Cluttered scenes
//! [`random_cluttered_scene`] drops parts on a table (the world plane `z = 0`, world `+z`
//! up): each copy gets a uniformly random rotation, is lowered until its lowest vertex
//! touches the table, and is placed at a random `(x, y)` whose bounding disc (the
//! half-diagonal of its rotated box in `x, y`) overlaps no earlier part; the table is a
//! rectangle part of its own. Everything is drawn from one `ChaCha8Rng` seeded with `seed`.

pub mod primitives;

use crate::analytic::{look_at, SimError};
use crate::raycast::Bvh;
use crate::sensor::PixelStatus;
use marr_geom::{
    Aabb, Isometry3, Point3, RangeImage, Translation3, TriangleMesh, UnitQuaternion, Vector3,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// One rigid part of a scene.
#[derive(Debug, Clone)]
pub struct ScenePart {
    /// Part id (`>= 1`, unique in the scene).
    pub part_id: u32,
    /// Pose of the part in the world.
    pub world_from_part: Isometry3<f64>,
    /// Hierarchy over the part's mesh, in the part frame.
    pub bvh: Bvh,
    /// Surface label of each mesh face (`face_labels`, else the face index).
    pub surface_of_face: Vec<u32>,
    /// Bounding box of the posed part in the world frame.
    pub world_box: Aabb,
}

/// The closest hit of a world ray in a [`Scene`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneHit {
    /// Ray parameter (metres for a unit direction).
    pub t: f64,
    /// Index of the part in [`Scene::parts`].
    pub part_index: usize,
    /// The part's id.
    pub part_id: u32,
    /// Face index in the part's mesh.
    pub face: u32,
    /// Surface label of that face.
    pub surface: u32,
    /// Barycentric coordinates on the face (see [`crate::raycast::Hit::u`]).
    pub u: f64,
    /// See [`SceneHit::u`].
    pub v: f64,
    /// Hit point (world frame, metres).
    pub point: Point3<f64>,
    /// Unit geometric face normal (world frame; outward for a closed part).
    pub normal: Vector3<f64>,
}

/// Parts with poses (module docs).
#[derive(Debug, Clone, Default)]
pub struct Scene {
    parts: Vec<ScenePart>,
}

/// The pose of one part in a scan's scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartPose {
    /// Part id.
    pub part_id: u32,
    /// Pose of the part in the world.
    pub world_from_part: Isometry3<f64>,
}

impl Scene {
    /// An empty scene.
    pub fn new() -> Self {
        Self::default()
    }

    /// A scene of one mesh at the world origin with part id 1.
    ///
    /// # Errors
    /// As [`Scene::add_part`].
    pub fn single(mesh: &TriangleMesh) -> Result<Self, SimError> {
        let mut s = Self::new();
        s.add_part(mesh, Isometry3::identity(), 1)?;
        Ok(s)
    }

    /// Adds `mesh` (given in its part frame) at `world_from_part` with `part_id`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for part id 0, a repeated id or a non-finite pose;
    /// [`SimError::EmptyMesh`] and the other errors of [`Bvh::build`].
    pub fn add_part(
        &mut self,
        mesh: &TriangleMesh,
        world_from_part: Isometry3<f64>,
        part_id: u32,
    ) -> Result<(), SimError> {
        if part_id == 0 || self.parts.iter().any(|p| p.part_id == part_id) {
            return Err(SimError::InvalidParameter {
                name: "part_id",
                reason: format!("{part_id} is 0 (reserved for no return) or already used"),
            });
        }
        let h = world_from_part.to_homogeneous();
        if !h.iter().all(|v| v.is_finite()) {
            return Err(SimError::InvalidParameter {
                name: "world_from_part",
                reason: "non-finite pose".into(),
            });
        }
        if let Some(l) = &mesh.face_labels {
            if l.len() != mesh.faces.len() {
                return Err(SimError::InvalidParameter {
                    name: "mesh.face_labels",
                    reason: format!("{} labels for {} faces", l.len(), mesh.faces.len()),
                });
            }
        }
        let bvh = Bvh::build(mesh)?;
        let surface_of_face = match &mesh.face_labels {
            Some(l) => l.clone(),
            None => (0..mesh.faces.len() as u32).collect(),
        };
        let b = bvh.bounding_box();
        let corners = (0..8).map(|i| {
            world_from_part
                * Point3::new(
                    if i & 1 == 0 { b.min.x } else { b.max.x },
                    if i & 2 == 0 { b.min.y } else { b.max.y },
                    if i & 4 == 0 { b.min.z } else { b.max.z },
                )
        });
        let corners: Vec<Point3<f64>> = corners.collect();
        let world_box = Aabb::from_points(&corners).unwrap_or(b);
        self.parts.push(ScenePart {
            part_id,
            world_from_part,
            bvh,
            surface_of_face,
            world_box,
        });
        Ok(())
    }

    /// The parts, in insertion order.
    pub fn parts(&self) -> &[ScenePart] {
        &self.parts
    }

    /// The poses of every part.
    pub fn part_poses(&self) -> Vec<PartPose> {
        self.parts
            .iter()
            .map(|p| PartPose {
                part_id: p.part_id,
                world_from_part: p.world_from_part,
            })
            .collect()
    }

    /// The label stride of the combined label encoding (module docs).
    pub fn label_stride(&self) -> u32 {
        let max = self
            .parts
            .iter()
            .flat_map(|p| p.surface_of_face.iter().copied())
            .max()
            .unwrap_or(0);
        let mut stride: u64 = 1000;
        while stride <= max as u64 {
            stride *= 10;
        }
        stride.min(u32::MAX as u64) as u32
    }

    /// Bounding box of every posed part (world frame), `None` for an empty scene.
    pub fn bounding_box(&self) -> Option<Aabb> {
        self.parts
            .iter()
            .map(|p| p.world_box)
            .reduce(|a, b| a.union(&b))
    }

    /// The closest hit of the world ray `origin + t dir`, `t` in `(0, t_max)`, over all parts.
    pub fn intersect(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        t_max: f64,
    ) -> Option<SceneHit> {
        let mut best: Option<SceneHit> = None;
        let mut t_best = t_max;
        for (pi, part) in self.parts.iter().enumerate() {
            if !box_hit(&part.world_box, origin, dir, t_best) {
                continue;
            }
            let part_from_world = part.world_from_part.inverse();
            let o = part_from_world * origin;
            let d = part_from_world.rotation * dir;
            if let Some(h) = part.bvh.intersect(&o, &d, t_best) {
                t_best = h.t;
                best = Some(SceneHit {
                    t: h.t,
                    part_index: pi,
                    part_id: part.part_id,
                    face: h.face,
                    surface: part
                        .surface_of_face
                        .get(h.face as usize)
                        .copied()
                        .unwrap_or(h.face),
                    u: h.u,
                    v: h.v,
                    point: origin + dir * h.t,
                    normal: part.world_from_part.rotation * h.normal,
                });
            }
        }
        best
    }

    /// Whether any part is hit with `t` in `(0, t_max)`.
    pub fn occluded(&self, origin: &Point3<f64>, dir: &Vector3<f64>, t_max: f64) -> bool {
        self.parts.iter().any(|part| {
            box_hit(&part.world_box, origin, dir, t_max) && {
                let part_from_world = part.world_from_part.inverse();
                part.bvh.occluded(
                    &(part_from_world * origin),
                    &(part_from_world.rotation * dir),
                    t_max,
                )
            }
        })
    }
}

/// Conservative slab test of a world box (widened by a relative 1e-9 of its size).
fn box_hit(b: &Aabb, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> bool {
    let pad = 1e-9 * b.diagonal() + 1e-12;
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    for k in 0..3 {
        let inv = 1.0 / d[k];
        let ta = (b.min[k] - pad - o[k]) * inv;
        let tb = (b.max[k] + pad - o[k]) * inv;
        if ta.is_nan() || tb.is_nan() {
            continue;
        }
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    t0 <= t1
}

/// A simulated range scan with per-pixel ground truth (row-major, like the image).
#[derive(Debug, Clone, PartialEq)]
pub struct SimScan {
    /// The range image (sensor frame; NaN / invalid = no return). `labels` holds the
    /// combined label `part_id * label_stride + surface` of each valid pixel, 0 elsewhere.
    pub image: RangeImage,
    /// Part id the pixel's noise-free ray hits (0 = the ray hits nothing). Kept also where
    /// the noise model dropped the return (see `status`).
    pub part: Vec<u32>,
    /// Face index hit in that part's mesh (`u32::MAX` = nothing).
    pub face: Vec<u32>,
    /// Surface label of that face (`u32::MAX` = nothing).
    pub surface: Vec<u32>,
    /// Unit surface normal at the noise-free hit, in the sensor frame, turned toward the
    /// sensor (NaN where nothing is hit).
    pub normal: Vec<Vector3<f64>>,
    /// Noise-free range along the pixel's ray to the surface it hits (metres; NaN where
    /// nothing is hit; kept where the return was dropped or shadowed).
    pub true_range: Vec<f64>,
    /// What happened at each pixel.
    pub status: Vec<PixelStatus>,
    /// Pose of the sensor in the world (also in `image.world_from_sensor`).
    pub world_from_sensor: Isometry3<f64>,
    /// Poses of the scene's parts.
    pub part_poses: Vec<PartPose>,
    /// Stride of the combined label encoding (module docs).
    pub label_stride: u32,
}

impl SimScan {
    /// Number of pixels with each status, in the order of [`PixelStatus::ALL`].
    pub fn status_counts(&self) -> [usize; 6] {
        let mut c = [0usize; 6];
        for s in &self.status {
            c[*s as usize] += 1;
        }
        c
    }
}

/// Parameters of [`random_cluttered_scene_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClutterParams {
    /// Half-width of the square region part centres are first drawn from (metres); it grows
    /// by 10% after every 50 rejected placements.
    pub region_half_extent_m: f64,
    /// Gap kept between the bounding discs of two parts (metres).
    pub gap_m: f64,
    /// Extra table beyond the parts on each side (metres); `None` = no table.
    pub table_margin_m: Option<f64>,
}

impl Default for ClutterParams {
    /// A 0.3 m region, 5 mm gaps, and a table reaching 0.1 m beyond the parts.
    fn default() -> Self {
        Self {
            region_half_extent_m: 0.3,
            gap_m: 0.005,
            table_margin_m: Some(0.1),
        }
    }
}

/// One part copy placed by [`random_cluttered_scene`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedPart {
    /// Index into the `parts` slice.
    pub model_index: usize,
    /// Part id in the scene (`1..=n`, in placement order).
    pub part_id: u32,
    /// Pose of the copy in the world.
    pub world_from_part: Isometry3<f64>,
}

/// A cluttered scene with what was placed where.
#[derive(Debug, Clone)]
pub struct ClutteredScene {
    /// The scene (parts first, then the table).
    pub scene: Scene,
    /// The placed copies.
    pub placed: Vec<PlacedPart>,
    /// Part id of the table (`n + 1`), if there is one.
    pub table_part_id: Option<u32>,
}

impl ClutteredScene {
    /// A sensor pose looking at the table centre from `elevation_rad` above the table
    /// (pi/2 = straight down), from far enough (2.5 times the parts' half-extent, plus
    /// 0.3 m) that a 60-degree field of view holds every part.
    pub fn view_from_elevation(&self, elevation_rad: f64) -> Isometry3<f64> {
        let (center, r) = match self.parts_box() {
            Some(b) => (b.center(), 0.5 * b.diagonal()),
            None => (Point3::origin(), 0.3),
        };
        let d = 2.5 * r + 0.3;
        let el = elevation_rad.clamp(0.05, std::f64::consts::FRAC_PI_2 - 1e-3);
        let eye = center + Vector3::new(0.0, -d * el.cos(), d * el.sin());
        look_at(&eye, &center, &Vector3::z())
    }

    fn parts_box(&self) -> Option<Aabb> {
        self.scene
            .parts()
            .iter()
            .filter(|p| Some(p.part_id) != self.table_part_id)
            .map(|p| p.world_box)
            .reduce(|a, b| a.union(&b))
    }
}

/// Drops `n` random copies of `parts` on a table with [`ClutterParams::default`]
/// (module docs).
///
/// # Errors
/// As [`random_cluttered_scene_with`].
pub fn random_cluttered_scene(
    parts: &[TriangleMesh],
    n: usize,
    seed: u64,
) -> Result<ClutteredScene, SimError> {
    random_cluttered_scene_with(parts, n, &ClutterParams::default(), seed)
}

/// Drops `n` random copies of `parts` (chosen uniformly) on the table `z = 0` at random
/// non-overlapping poses (module docs).
///
/// # Errors
/// [`SimError::InvalidParameter`] for no parts with `n > 0`, a non-positive region or a
/// negative gap or margin, or a part that cannot be placed after 1000 tries;
/// [`SimError::EmptyMesh`] for a part without triangles.
pub fn random_cluttered_scene_with(
    parts: &[TriangleMesh],
    n: usize,
    params: &ClutterParams,
    seed: u64,
) -> Result<ClutteredScene, SimError> {
    let bad = |name: &'static str, reason: String| SimError::InvalidParameter { name, reason };
    if parts.is_empty() && n > 0 {
        return Err(bad("parts", "no part to place".into()));
    }
    if !(params.region_half_extent_m.is_finite() && params.region_half_extent_m > 0.0) {
        return Err(bad(
            "region_half_extent_m",
            format!("got {}", params.region_half_extent_m),
        ));
    }
    if !(params.gap_m.is_finite() && params.gap_m >= 0.0) {
        return Err(bad("gap_m", format!("got {}", params.gap_m)));
    }
    if let Some(m) = params.table_margin_m {
        if !(m.is_finite() && m >= 0.0) {
            return Err(bad("table_margin_m", format!("got {m}")));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scene = Scene::new();
    let mut placed = Vec::with_capacity(n);
    let mut discs: Vec<(f64, f64, f64)> = Vec::new();
    let mut region = params.region_half_extent_m;
    for k in 0..n {
        let model_index = rng.random_range(0..parts.len());
        let mesh = &parts[model_index];
        let q = loop {
            let v = nalgebra::Vector4::<f64>::from_fn(|_, _| rng.sample(StandardNormal));
            if v.norm() > 1e-6 {
                break UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(v));
            }
        };
        let rotated: Vec<Point3<f64>> = mesh.vertices.iter().map(|p| q * p).collect();
        let b = Aabb::from_points(&rotated).ok_or(SimError::EmptyMesh {
            faces: mesh.faces.len(),
            degenerate: 0,
        })?;
        let c = b.center();
        let radius = 0.5 * ((b.max.x - b.min.x).hypot(b.max.y - b.min.y));
        let mut tries = 0usize;
        let (x, y) = loop {
            if tries >= 1000 {
                return Err(bad(
                    "parts",
                    format!("could not place part copy {k} without overlap"),
                ));
            }
            if tries > 0 && tries.is_multiple_of(50) {
                region *= 1.1;
            }
            tries += 1;
            let x = rng.random_range(-region..=region);
            let y = rng.random_range(-region..=region);
            if discs
                .iter()
                .all(|&(dx, dy, r)| (dx - x).hypot(dy - y) >= r + radius + params.gap_m)
            {
                break (x, y);
            }
        };
        discs.push((x, y, radius));
        // Move the rotated box's centre to (x, y) and its bottom onto z = 0.
        let t = Translation3::new(x - c.x, y - c.y, -b.min.z);
        let world_from_part = Isometry3::from_parts(t, q);
        let part_id = k as u32 + 1;
        scene.add_part(mesh, world_from_part, part_id)?;
        placed.push(PlacedPart {
            model_index,
            part_id,
            world_from_part,
        });
    }
    let table_part_id = match params.table_margin_m {
        Some(m) => {
            let half = discs
                .iter()
                .map(|&(x, y, r)| x.abs().max(y.abs()) + r)
                .fold(params.region_half_extent_m, f64::max)
                + m;
            let mut table = primitives::rectangle(-half, half, -half, half, 0.0);
            // The table top is one planar surface (label 1), not one surface per triangle.
            table.face_labels = Some(vec![1; table.faces.len()]);
            let id = n as u32 + 1;
            scene.add_part(&table, Isometry3::identity(), id)?;
            Some(id)
        }
        None => None,
    };
    Ok(ClutteredScene {
        scene,
        placed,
        table_part_id,
    })
}
