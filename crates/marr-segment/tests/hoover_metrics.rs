//! Hoover et al. (1996) metrics on hand-built label images with known answers, and
//! invariances (relabelling, swapping ground truth and machine segmentation).
#![allow(clippy::unwrap_used)]

use marr_segment::hoover::{
    hoover_scores, sweep_tolerances, GtClass, HooverParams, OverlapTable, PlaneNormals, SegClass,
};
use nalgebra::Vector3;
use proptest::prelude::*;

/// Builds a label image from rows of characters: '.' = 0, 'a'.. = 1.., 'A'.. = 101...
fn img(rows: &[&str]) -> (Vec<u32>, usize, usize) {
    let h = rows.len();
    let w = rows[0].len();
    let mut v = Vec::with_capacity(w * h);
    for r in rows {
        assert_eq!(r.len(), w);
        for ch in r.bytes() {
            v.push(match ch {
                b'.' => 0,
                b'a'..=b'z' => (ch - b'a') as u32 + 1,
                b'A'..=b'Z' => (ch - b'A') as u32 + 101,
                _ => panic!("bad char"),
            });
        }
    }
    (v, w, h)
}

fn score(gt: &[&str], seg: &[&str], t: f64) -> marr_segment::hoover::HooverScores {
    let (g, w, h) = img(gt);
    let (s, w2, h2) = img(seg);
    assert_eq!((w, h), (w2, h2));
    hoover_scores(
        &g,
        &s,
        w,
        h,
        &HooverParams {
            tolerance: t,
            min_gt_region_px: 1,
        },
        None,
    )
    .unwrap()
}

fn five(s: &marr_segment::hoover::HooverScores) -> [usize; 5] {
    [s.correct, s.over, s.under, s.missed, s.noise]
}

const GT3: [&str; 4] = ["aaaabbbb", "aaaabbbb", "ccccbbbb", "ccccbbbb"];

#[test]
fn identical_images_are_all_correct() {
    let s = score(
        &GT3,
        &["AAAABBBB", "AAAABBBB", "CCCCBBBB", "CCCCBBBB"],
        0.95,
    );
    assert_eq!(five(&s), [3, 0, 0, 0, 0], "{s:?}");
    assert_eq!((s.gt_regions, s.seg_regions), (3, 3));
    assert_eq!(s.gt[0].class, GtClass::Correct { seg: 101 });
    assert_eq!(s.seg[2].class, SegClass::Correct { gt: 3 });
    assert!((s.correct_fraction() - 1.0).abs() < 1e-15);
    // At T = 1 identical images still score all correct (>= is inclusive).
    let s = score(&GT3, &GT3, 1.0);
    assert_eq!(five(&s), [3, 0, 0, 0, 0]);
}

#[test]
fn split_region_is_one_over_segmentation() {
    // b (16 px) split into B (8) and D (8).
    let s = score(&GT3, &["AAAABBBB", "AAAABBBB", "CCCCDDDD", "CCCCDDDD"], 0.8);
    assert_eq!(five(&s), [2, 1, 0, 0, 0], "{s:?}");
    let b = s.gt.iter().find(|r| r.label == 2).unwrap();
    assert_eq!(
        b.class,
        GtClass::Over {
            segs: vec![102, 104]
        }
    );
    assert_eq!(s.seg[3].class, SegClass::Over { gt: 2 });
}

#[test]
fn merged_regions_are_one_under_segmentation() {
    // a and c (8 px each) merged into A.
    let s = score(&GT3, &["AAAABBBB", "AAAABBBB", "AAAABBBB", "AAAABBBB"], 0.8);
    assert_eq!(five(&s), [1, 0, 1, 0, 0], "{s:?}");
    assert_eq!(s.seg[0].class, SegClass::Under { gts: vec![1, 3] });
    assert_eq!(s.gt[2].class, GtClass::Under { seg: 101 });
}

#[test]
fn tiny_spurious_region_is_noise_and_correct_detection_wins() {
    // A 10 x 10 ground-truth region; the machine labels 96 px as A and 4 px as B.
    // A is a correct detection (96 >= 0.8 * 100); B alone would satisfy the over-
    // segmentation inequalities with A, but A is taken, so B is noise.
    let gt = vec![1u32; 100];
    let mut seg = vec![1u32; 100];
    for i in [0, 1, 10, 11] {
        seg[i] = 2;
    }
    let s = hoover_scores(&gt, &seg, 10, 10, &HooverParams::default(), None).unwrap();
    assert_eq!(five(&s), [1, 0, 0, 0, 1], "{s:?}");
    assert_eq!(s.seg[1].class, SegClass::Noise);
}

#[test]
fn misplaced_region_is_missed_and_noise() {
    // The machine region straddles a and b half-half: neither covered enough.
    let gt = ["aaaabbbb", "aaaabbbb"];
    let s = score(&gt, &["CCAAAACC", "CCAAAACC"], 0.8);
    // C covers 4 of a and 4 of b: under needs O >= T P for each GT region: 4 < 6.4 -> no.
    assert_eq!(five(&s), [0, 0, 0, 2, 2], "{s:?}");
    // Unlabelled machine output: every GT region missed, no machine region.
    let s = score(&gt, &["........", "........"], 0.8);
    assert_eq!(five(&s), [0, 0, 0, 2, 0]);
    assert_eq!(s.seg_regions, 0);
}

#[test]
fn over_segmentation_with_unlabelled_remainder() {
    // 20 px region: 9 + 9 labelled, 2 unlabelled. Sum 18 >= 0.8 * 20 and >= 0.9 * 20; not
    // at T = 0.95 (18 < 19) -> missed, and both pieces noise.
    let gt = ["aaaaaaaaaa", "aaaaaaaaaa"];
    let seg = ["AAAAA.BBBB", "AAAA.BBBBB"];
    assert_eq!(five(&score(&gt, &seg, 0.8)), [0, 1, 0, 0, 0]);
    assert_eq!(five(&score(&gt, &seg, 0.9)), [0, 1, 0, 0, 0]);
    assert_eq!(five(&score(&gt, &seg, 0.95)), [0, 0, 0, 1, 2]);
}

#[test]
fn tolerance_edges_are_inclusive_and_validated() {
    // GT 10 px, machine 8 px inside it: O = 8 = 0.8 * 10 exactly.
    let gt = ["aaaaaaaaaa"];
    let seg = ["AAAAAAAA.."];
    assert_eq!(five(&score(&gt, &seg, 0.8)), [1, 0, 0, 0, 0]);
    assert_eq!(five(&score(&gt, &seg, 0.81)), [0, 0, 0, 1, 1]);
    let (g, w, h) = img(&gt);
    let (s, _, _) = img(&seg);
    let table = OverlapTable::new(&g, &s, w, h, 1).unwrap();
    for bad in [0.5, 0.2, 1.0001, f64::NAN, f64::INFINITY] {
        assert!(
            table.classify(bad, None).is_err(),
            "T = {bad} must be rejected"
        );
    }
    assert!(table.classify(0.5000001, None).is_ok());
    assert!(
        OverlapTable::new(&g, &s[..5], w, h, 1).is_err(),
        "length mismatch"
    );
    // The sweep: correct up to T = 0.80, missed + noise above.
    let ts = sweep_tolerances();
    assert_eq!(ts.len(), 45);
    assert!((ts[0] - 0.51).abs() < 1e-12 && (ts[44] - 0.95).abs() < 1e-12);
    let curve = table.sweep(&ts).unwrap();
    for c in &curve {
        let want = if c.tolerance <= 0.8 + 1e-12 { 1 } else { 0 };
        assert_eq!(c.correct, want, "T = {}", c.tolerance);
        assert_eq!(c.missed, 1 - want);
    }
}

#[test]
fn small_ground_truth_regions_are_excluded_with_their_pixels() {
    // c has 2 px (< 3): excluded; the machine region C covering a plus c's pixels is still a
    // correct detection of a, since c's pixels do not count.
    let gt = ["aaaacc", "aaaabb", "aaaabb"];
    let seg = ["AAAAAA", "AAAABB", "AAAABB"];
    let (g, w, h) = img(&gt);
    let (s, _, _) = img(&seg);
    let p = HooverParams {
        tolerance: 0.95,
        min_gt_region_px: 3,
    };
    let sc = hoover_scores(&g, &s, w, h, &p, None).unwrap();
    assert_eq!(sc.excluded_gt, vec![3]);
    assert_eq!(five(&sc), [2, 0, 0, 0, 0], "{sc:?}");
    assert_eq!(sc.seg[0].pixels, 12, "C counted over a's 12 pixels only");
    assert!(sc.excluded_seg.is_empty());
    // A machine region mostly on the excluded region (2 of 3 pixels) is excluded with it
    // instead of counting as noise.
    let seg2 = ["AAAACC", "AAAACB", "AAAABB"];
    let (s2, _, _) = img(&seg2);
    let sc = hoover_scores(&g, &s2, w, h, &p, None).unwrap();
    assert_eq!(sc.excluded_seg, vec![103]);
    // b (4 px) keeps B on 3 of its pixels: 3 < 0.95 * 4, so b is missed and B is noise.
    assert_eq!(five(&sc), [1, 0, 0, 1, 1], "{sc:?}");
    // Kept (min 1): A covers a (12 of 12) and c (2 of 2), 14 >= 0.95 * 14 but only
    // 12 < 0.95 * 14 of it lies in a -> under-segmentation of a and c.
    let sc = hoover_scores(
        &g,
        &s,
        w,
        h,
        &HooverParams {
            tolerance: 0.95,
            min_gt_region_px: 1,
        },
        None,
    )
    .unwrap();
    assert_eq!(five(&sc), [1, 0, 1, 0, 0], "{sc:?}");
}

#[test]
fn angle_error_between_adjacent_correct_planes() {
    // a | b | c side by side; a-b and b-c adjacent, a-c not.
    let gt = ["aaaabbbbcccc", "aaaabbbbcccc"];
    let seg = ["AAAABBBBCCCC", "AAAABBBBCCCC"];
    let (g, w, h) = img(&gt);
    let (s, _, _) = img(&seg);
    let deg = |d: f64| {
        let r = d.to_radians();
        Vector3::new(r.sin(), 0.0, -r.cos())
    };
    let mut normals = PlaneNormals::default();
    normals.gt.insert(1, deg(0.0));
    normals.gt.insert(2, deg(90.0));
    normals.gt.insert(3, deg(100.0));
    normals.seg.insert(101, deg(0.5));
    normals.seg.insert(102, deg(89.5)); // a-b: 89 vs 90 -> 1 degree
    normals.seg.insert(103, deg(102.5)); // b-c: 13 vs 10 -> 3 degrees
    let sc = OverlapTable::new(&g, &s, w, h, 1)
        .unwrap()
        .classify(0.8, Some(&normals))
        .unwrap();
    assert_eq!(sc.angle_pairs.len(), 2, "{:?}", sc.angle_pairs);
    let e: Vec<f64> = sc.angle_pairs.iter().map(|p| p.error_deg).collect();
    assert!(
        (e[0] - 1.0).abs() < 1e-9 && (e[1] - 3.0).abs() < 1e-9,
        "{e:?}"
    );
    let m = sc.angle_error_mean_deg.unwrap();
    assert!((m - 2.0).abs() < 1e-9, "mean {m}");
    assert!((sc.angle_error_std_deg.unwrap() - 1.0).abs() < 1e-9);
    // A region that is not a plane (no normal) or not correctly detected drops its pairs.
    normals.seg.remove(&103);
    let sc = OverlapTable::new(&g, &s, w, h, 1)
        .unwrap()
        .classify(0.8, Some(&normals))
        .unwrap();
    assert_eq!(sc.angle_pairs.len(), 1);
    let seg2 = ["AAAABBBBBBBB", "AAAABBBBBBBB"];
    let (s2, _, _) = img(&seg2);
    let sc = OverlapTable::new(&g, &s2, w, h, 1)
        .unwrap()
        .classify(0.8, Some(&normals))
        .unwrap();
    assert!(sc.angle_pairs.is_empty() && sc.angle_error_mean_deg.is_none());
}

/// A blocky random label image with labels 1..=k (cells of `cell` pixels), never 0.
fn blocky(w: usize, h: usize, cell: usize, cells: &[u32]) -> Vec<u32> {
    let cw = w.div_ceil(cell);
    (0..w * h)
        .map(|i| {
            let (r, c) = (i / w, i % w);
            cells[((r / cell) * cw + c / cell) % cells.len()]
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn relabelling_and_swapping(
        w in 4usize..14,
        h in 4usize..14,
        cell in 2usize..5,
        cells in prop::collection::vec(1u32..6, 49),
        flips in prop::collection::vec((0usize..196, 1u32..7), 0..30),
        t in 0.51f64..1.0,
        offset in 1u32..1000,
    ) {
        let gt = blocky(w, h, cell, &cells);
        let mut seg = gt.clone();
        for (i, l) in flips {
            let i = i % seg.len();
            seg[i] = l;
        }
        let p = HooverParams { tolerance: t, min_gt_region_px: 1 };
        let a = hoover_scores(&gt, &seg, w, h, &p, None).unwrap();
        // Every region classified once.
        let gt_under = a.gt.iter().filter(|r| matches!(r.class, GtClass::Under { .. })).count();
        prop_assert_eq!(a.correct + a.over + a.missed + gt_under, a.gt_regions);
        // Relabelling the machine regions (an injective map) changes nothing.
        let relabelled: Vec<u32> = seg.iter().map(|&l| 7 * l + offset).collect();
        let b = hoover_scores(&gt, &relabelled, w, h, &p, None).unwrap();
        prop_assert_eq!(five(&a), five(&b));
        // Swapping ground truth and machine swaps over <-> under and missed <-> noise (no
        // pixel is 0 in either image, so both see the same pixels).
        let c = hoover_scores(&seg, &gt, w, h, &p, None).unwrap();
        prop_assert_eq!(
            [a.correct, a.over, a.under, a.missed, a.noise],
            [c.correct, c.under, c.over, c.noise, c.missed],
            "T = {}", t
        );
    }
}
