//! The hexagonal sampling grid of 2D texlets (§4.1.1: "to ensure uniform sampling a
//! hexagonal grid is used to determine the sampling points").
//!
//! Rows are `spacing * sqrt(3) / 2` pixels apart; odd rows are shifted by half a spacing,
//! so every interior cell has six neighbours at exactly `spacing` pixels. Cells are numbered
//! row-major (`row * cols + col`). The first cell sits half a spacing from the image's
//! top-left corner.

use serde::Serialize;

/// A hexagonal grid over a `width x height` image (pixels).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HexGrid {
    /// Distance between neighbouring sampling points (pixels).
    pub spacing_px: f64,
    /// Image columns.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// Grid rows.
    pub rows: usize,
    /// Grid columns (cells per row).
    pub cols: usize,
}

impl HexGrid {
    /// The grid of spacing `spacing_px` (> 0) over an image. An image smaller than one
    /// spacing has no cell.
    pub fn new(width: usize, height: usize, spacing_px: f64) -> Self {
        let dy = spacing_px * 3f64.sqrt() / 2.0;
        let margin = spacing_px / 2.0;
        let fit = |extent: f64, step: f64| {
            if extent < 2.0 * margin {
                0
            } else {
                ((extent - 2.0 * margin) / step).floor() as usize + 1
            }
        };
        // Odd rows are shifted by half a spacing: keep every row the same length.
        let cols = fit(width as f64 - margin, spacing_px);
        let rows = fit(height as f64, dy);
        Self {
            spacing_px,
            width,
            height,
            rows: if cols == 0 { 0 } else { rows },
            cols: if rows == 0 { 0 } else { cols },
        }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    /// Whether the grid has no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The sampling point of cell `(row, col)` as image coordinates `(x, y)` (pixels; `x`
    /// along columns, `y` along rows).
    pub fn center(&self, row: usize, col: usize) -> [f64; 2] {
        let dy = self.spacing_px * 3f64.sqrt() / 2.0;
        let shift = if row % 2 == 1 {
            self.spacing_px / 2.0
        } else {
            0.0
        };
        [
            self.spacing_px / 2.0 + col as f64 * self.spacing_px + shift,
            self.spacing_px / 2.0 + row as f64 * dy,
        ]
    }

    /// Row and column of cell number `cell`.
    pub fn row_col(&self, cell: usize) -> (usize, usize) {
        (cell / self.cols, cell % self.cols)
    }

    /// The (up to six) neighbouring cells of `cell`, in a fixed order.
    pub fn neighbors(&self, cell: usize) -> impl Iterator<Item = usize> + '_ {
        let (r, c) = self.row_col(cell);
        let (r, c) = (r as isize, c as isize);
        // Even rows see the rows above and below at columns c-1 and c; odd rows at c and c+1.
        let o = if r % 2 == 0 { -1 } else { 0 };
        let cand = [
            (r, c - 1),
            (r, c + 1),
            (r - 1, c + o),
            (r - 1, c + o + 1),
            (r + 1, c + o),
            (r + 1, c + o + 1),
        ];
        cand.into_iter()
            .filter(move |&(rr, cc)| {
                rr >= 0 && cc >= 0 && (rr as usize) < self.rows && (cc as usize) < self.cols
            })
            .map(move |(rr, cc)| rr as usize * self.cols + cc as usize)
    }

    /// Whether `cell` lies on the grid's border (fewer than six neighbours).
    pub fn on_border(&self, cell: usize) -> bool {
        self.neighbors(cell).count() < 6
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_are_one_spacing_away_and_symmetric() {
        let g = HexGrid::new(640, 480, 10.0);
        assert!(
            g.len() > 3000,
            "about 3,500 cells on 640 x 480 at 10 px, got {}",
            g.len()
        );
        for cell in 0..g.len() {
            let (r, c) = g.row_col(cell);
            let p = g.center(r, c);
            assert!(
                p[0] < 640.0 && p[1] < 480.0,
                "cell {cell} at {p:?} outside the image"
            );
            for n in g.neighbors(cell) {
                let (nr, nc) = g.row_col(n);
                let q = g.center(nr, nc);
                let d = (p[0] - q[0]).hypot(p[1] - q[1]);
                assert!((d - 10.0).abs() < 1e-9, "neighbour distance {d}");
                assert!(g.neighbors(n).any(|m| m == cell), "asymmetric {cell} {n}");
            }
        }
        let interior = g.cols * 5 + 5;
        assert_eq!(g.neighbors(interior).count(), 6);
        assert!(g.on_border(0));
    }

    #[test]
    fn tiny_image_has_no_cell() {
        assert!(HexGrid::new(4, 4, 10.0).is_empty());
    }
}
