//! Triangulating the polygons of mesh files (OBJ, OFF, PLY, VTK faces).

/// Appends the triangles of the polygon `corners` (vertex indices in order) to `out` and
/// returns how many were added (`corners.len() - 2`, none below 3 corners).
///
/// The polygon is cut as a **zig-zag strip** between its two sides: `(c0 c1 c2)`,
/// `(c0 c2 c[n-1])`, `(c[n-1] c2 c3)`, `(c[n-1] c3 c[n-2])`, ... Triangles and quads come out
/// as a fan from the first corner would cut them (`[0 1 2] [0 2 3]`), but a big polygon
/// gives triangles of bounded valence: every corner is in at most 4 triangles, where a fan
/// puts all `n - 2` on the first corner as slivers (a 10,000-corner face: 9,998 triangles
/// on one vertex, which made every later per-vertex and rendering step crawl). Linear time,
/// no allocation; orientation follows the corner order. Like a fan it assumes a convex (or
/// nearly convex) polygon, as mesh files' polygons are.
pub(crate) fn triangulate_polygon(corners: &[u32], out: &mut Vec<[u32; 3]>) -> usize {
    let n = corners.len();
    if n < 3 {
        return 0;
    }
    // The remaining polygon is corners[lo..=hi] closed by corners[hi % n] (hi = n is
    // corner 0): cut alternately at the low end and at the high end.
    let at = |i: usize| corners[i % n];
    let (mut lo, mut hi) = (1usize, n);
    let mut low_side = true;
    while hi - lo >= 2 {
        if low_side {
            out.push([at(hi), at(lo), at(lo + 1)]);
            lo += 1;
        } else {
            out.push([at(hi), at(lo), at(hi - 1)]);
            hi -= 1;
        }
        low_side = !low_side;
    }
    n - 2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_polygons_match_a_fan() {
        let mut t = Vec::new();
        assert_eq!(triangulate_polygon(&[7, 8], &mut t), 0);
        triangulate_polygon(&[0, 1, 2], &mut t);
        assert_eq!(t, vec![[0, 1, 2]]);
        t.clear();
        triangulate_polygon(&[0, 1, 2, 3], &mut t);
        assert_eq!(t, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn a_big_polygon_is_covered_once_with_bounded_valence() {
        let n = 10_000u32;
        let corners: Vec<u32> = (0..n).collect();
        let mut t = Vec::new();
        assert_eq!(triangulate_polygon(&corners, &mut t), n as usize - 2);
        let mut valence = vec![0usize; n as usize];
        // Area of a regular polygon, summed over the triangles (all counter-clockwise).
        let p = |i: u32| {
            let a = std::f64::consts::TAU * f64::from(i) / f64::from(n);
            (a.cos(), a.sin())
        };
        let mut area = 0.0;
        for tri in &t {
            for &v in tri {
                valence[v as usize] += 1;
            }
            let (a, b, c) = (p(tri[0]), p(tri[1]), p(tri[2]));
            let cross = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
            assert!(cross > 0.0, "{tri:?} is counter-clockwise");
            area += 0.5 * cross;
        }
        let exact = 0.5 * f64::from(n) * (std::f64::consts::TAU / f64::from(n)).sin();
        assert!((area - exact).abs() < 1e-9, "area {area} vs {exact}");
        let max = valence.iter().max().copied().unwrap_or(0);
        assert!(max <= 4, "max valence {max} (a fan gives {})", n - 2);
    }
}
