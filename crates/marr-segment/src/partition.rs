//! The segmentation result type: a labelled pixel grid and its regions with fitted surfaces.
//!
//! ARCHITECTURE.md places `Partition` in `marr-geom`; it lives in `marr-segment` for now
//! (it refers to [`SurfaceModel`]) and can move down once the B-rep types land there.

use crate::fit::SurfaceModel;
use serde::{Deserialize, Serialize};

/// One segmented region: a connected set of pixels explained by one surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Label in [`Partition::labels`] (1-based; 0 is "no surface").
    pub label: u32,
    /// The fitted surface (sensor frame, metres).
    pub surface: SurfaceModel,
    /// Row-major pixel indices (`row * width + col`), ascending.
    pub pixels: Vec<u32>,
    /// RMS of the exact perpendicular residuals of the region's points (metres).
    pub rms_residual_m: f64,
    /// Largest perpendicular residual (metres).
    pub max_residual_m: f64,
    /// Centroid of the region's points (sensor frame, metres).
    pub centroid: [f64; 3],
}

/// A labelling of an image's pixels into regions.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Partition {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major labels (0 = no surface); every non-zero label is some `regions[k].label`.
    pub labels: Vec<u32>,
    /// The regions, sorted by label (labels are `1..=regions.len()`).
    pub regions: Vec<Region>,
}

impl Partition {
    /// The region with `label`.
    pub fn region(&self, label: u32) -> Option<&Region> {
        let r = self.regions.get((label as usize).checked_sub(1)?)?;
        (r.label == label).then_some(r)
    }

    /// Label of pixel `(row, col)` (0 outside the grid).
    pub fn label_at(&self, row: usize, col: usize) -> u32 {
        if row < self.height && col < self.width {
            self.labels
                .get(row * self.width + col)
                .copied()
                .unwrap_or(0)
        } else {
            0
        }
    }

    /// Number of labelled pixels.
    pub fn labelled_count(&self) -> usize {
        self.labels.iter().filter(|&&l| l != 0).count()
    }

    /// The region with the most pixels.
    pub fn largest_region(&self) -> Option<&Region> {
        self.regions.iter().max_by_key(|r| r.pixels.len())
    }

    /// Sorted, de-duplicated pairs `(a, b)`, `a < b`, of 4-adjacent labels with the number of
    /// adjacent pixel pairs between them (the 2-D adjacency map).
    pub fn adjacency(&self) -> Vec<((u32, u32), usize)> {
        let mut map = std::collections::BTreeMap::new();
        let (w, h) = (self.width, self.height);
        for r in 0..h {
            for c in 0..w {
                let a = self.labels[r * w + c];
                if a == 0 {
                    continue;
                }
                let mut look = |b: u32| {
                    if b != 0 && b != a {
                        *map.entry((a.min(b), a.max(b))).or_insert(0usize) += 1;
                    }
                };
                if c + 1 < w {
                    look(self.labels[r * w + c + 1]);
                }
                if r + 1 < h {
                    look(self.labels[(r + 1) * w + c]);
                }
            }
        }
        map.into_iter().collect()
    }
}
