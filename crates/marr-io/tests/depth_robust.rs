//! Depth images: 16-bit PNG / TIFF round trips, quantisation, errors, camera JSON.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use marr_geom::{PinholeIntrinsics, Point3, RangeImage, SensorModel};
use marr_io::depth::{self, CameraIntrinsics};
use marr_io::{Document, Format, Geometry, IoError, ReadOptions, WriteOptions};
use proptest::prelude::*;
use std::path::Path;

const K: PinholeIntrinsics = PinholeIntrinsics {
    fx: 300.0,
    fy: 310.0,
    cx: 7.5,
    cy: 4.5,
};

fn image(w: usize, h: usize, z: &[f64]) -> RangeImage {
    RangeImage::from_depth(w, h, z, SensorModel::Pinhole(K)).unwrap()
}

fn encode(r: &RangeImage, f: Format, units: Option<f64>) -> Vec<u8> {
    let mut out = Vec::new();
    let opts = WriteOptions {
        depth_units_per_m: units,
        ..Default::default()
    };
    depth::write(
        &Document::new(Geometry::Range(r.clone())),
        f,
        &opts,
        &mut out,
        Path::new("d"),
    )
    .unwrap();
    out
}

fn decode(b: &[u8], units: f64) -> RangeImage {
    let opts = ReadOptions {
        depth_units_per_m: units,
        intrinsics: Some(K),
        ..Default::default()
    };
    match depth::read(b, Path::new("d"), &opts).unwrap().geometry {
        Geometry::Range(r) => r,
        g => panic!("{}", g.kind()),
    }
}

#[test]
fn png_and_tiff_quantise_to_half_a_unit_and_saturate() {
    let z = [1.0, 0.0, 2.0004, f64::NAN, 0.0001, 70.0, 0.9996, 3.25];
    let r = image(4, 2, &z);
    for f in [Format::DepthPng, Format::DepthTiff] {
        let back = decode(&encode(&r, f, None), 1000.0);
        let d = back.depth_map();
        assert_eq!(d[0], 1.0);
        assert!(d[1].is_nan() && d[3].is_nan(), "invalid stays invalid");
        assert_eq!(d[2], 2.0, "2.0004 m -> 2000 mm");
        assert!(d[4].is_nan(), "0.1 mm rounds to 0 = no return");
        assert_eq!(d[5], 65.535, "70 m saturates at 65535 mm");
        assert_eq!(d[6], 1.0, "0.9996 m -> 1000 mm");
        assert_eq!(d[7], 3.25);
        let p = back.get(1, 3).unwrap();
        let want = Point3::new((3.0 - K.cx) * 3.25 / K.fx, (1.0 - K.cy) * 3.25 / K.fy, 3.25);
        assert!(
            (p - want).norm() < 1e-12,
            "back-projection through the intrinsics"
        );
    }
}

#[test]
fn tum_scale_and_max_depth() {
    let r = image(2, 1, &[1.0, 5.0]);
    let b = encode(&r, Format::DepthPng, Some(5000.0));
    assert_eq!(decode(&b, 5000.0).depth_map(), vec![1.0, 5.0]);
    let opts = ReadOptions {
        depth_units_per_m: 5000.0,
        max_depth_m: 4.0,
        ..Default::default()
    };
    let Geometry::Range(cut) = depth::read(&b, Path::new("d"), &opts).unwrap().geometry else {
        panic!()
    };
    assert_eq!(
        cut.valid,
        vec![true, false],
        "depth >= max_depth_m is no return"
    );
    assert_eq!(
        cut.sensor,
        SensorModel::Pinhole(PinholeIntrinsics::PRIMESENSE),
        "default intrinsics"
    );
}

#[test]
fn eight_bit_and_colour_pngs_are_refused_clearly() {
    for (color, bits) in [
        (png::ColorType::Grayscale, png::BitDepth::Eight),
        (png::ColorType::Rgb, png::BitDepth::Eight),
        (png::ColorType::Rgb, png::BitDepth::Sixteen),
    ] {
        let mut buf = Vec::new();
        let mut e = png::Encoder::new(&mut buf, 2, 2);
        e.set_color(color);
        e.set_depth(bits);
        let samples = color.samples() * (bits as usize / 8) * 4;
        e.write_header()
            .unwrap()
            .write_image_data(&vec![7u8; samples])
            .unwrap();
        let err = depth::read(&buf, Path::new("x.png"), &ReadOptions::default()).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, IoError::Unsupported { .. }) && msg.contains("must be 16-bit grey, got"),
            "{msg}"
        );
    }
}

#[test]
fn garbage_truncation_and_bad_options() {
    let r = image(3, 2, &[1.0; 6]);
    for f in [Format::DepthPng, Format::DepthTiff] {
        let b = encode(&r, f, None);
        for cut in [8, 20, 40, b.len() / 2, b.len() - 1] {
            let _ = depth::read(&b[..cut], Path::new("d"), &ReadOptions::default());
        }
        let bad = ReadOptions {
            depth_units_per_m: 0.0,
            ..Default::default()
        };
        assert!(depth::read(&b, Path::new("d"), &bad).is_err());
    }
    assert!(depth::read(b"", Path::new("d"), &ReadOptions::default()).is_err());
    assert!(depth::read(
        b"\x89PNG\r\n\x1a\nxxxx",
        Path::new("d"),
        &ReadOptions::default()
    )
    .is_err());
    assert!(depth::read(
        b"II*\0\xff\xff\xff\xff",
        Path::new("d"),
        &ReadOptions::default()
    )
    .is_err());
    // A PNG header claiming 10^5 x 10^5 16-bit pixels: the decoder's limit refuses it
    // before allocating 20 GB.
    let mut b = encode(&r, Format::DepthPng, None);
    b[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    b[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    assert!(depth::read(&b, Path::new("d"), &ReadOptions::default()).is_err());
    let cloud = Document::new(Geometry::Cloud(Default::default()));
    let e = depth::write(
        &cloud,
        Format::DepthPng,
        &WriteOptions::default(),
        &mut Vec::new(),
        Path::new("d"),
    )
    .unwrap_err();
    assert!(matches!(e, IoError::CannotWrite { .. }));
    let scan = RangeImage::new(
        2,
        2,
        SensorModel::Scanner {
            description: "cyberware".into(),
        },
    );
    let e = depth::write(
        &Document::new(Geometry::Range(scan)),
        Format::DepthPng,
        &WriteOptions::default(),
        &mut Vec::new(),
        Path::new("d"),
    )
    .unwrap_err();
    assert!(matches!(e, IoError::CannotWrite { .. }));
}

#[test]
fn camera_json_round_trip_and_errors() {
    let cam = CameraIntrinsics {
        intrinsics: K,
        width: 16,
        height: 9,
    };
    let text = depth::intrinsics_json(&cam);
    assert_eq!(
        depth::parse_intrinsics_json(&text, Path::new("c.json")).unwrap(),
        cam
    );
    let dir = marr_testkit::temp_dir("depth-json");
    let p = dir.join("cam.json");
    depth::write_intrinsics_json(&cam, &p, &WriteOptions::default()).unwrap();
    assert!(matches!(
        depth::write_intrinsics_json(&cam, &p, &WriteOptions::default()),
        Err(IoError::WouldOverwrite { .. })
    ));
    assert_eq!(depth::read_intrinsics_json(&p).unwrap(), cam);
    let row_major =
        r#"{"width":640,"height":480,"intrinsic_matrix":[525,0,319.5,0,525,239.5,0,0,1]}"#;
    assert!(
        depth::parse_intrinsics_json(row_major, Path::new("c")).is_err(),
        "row-major is caught"
    );
    assert!(depth::parse_intrinsics_json(
        r#"{"width":1,"height":1,"intrinsic_matrix":[1,0,0]}"#,
        Path::new("c")
    )
    .is_err());
    assert!(depth::parse_intrinsics_json("{", Path::new("c")).is_err());
    assert!(depth::parse_intrinsics_json(
        r#"{"width":-1,"height":1,"intrinsic_matrix":[1,0,0,0,1,0,0,0,1]}"#,
        Path::new("c")
    )
    .is_err());
}

proptest! {
    #[test]
    fn round_trip_within_half_a_unit(w in 1usize..12, h in 1usize..12, seed in proptest::collection::vec(0.0f64..60.0, 144), tiff in any::<bool>()) {
        let z: Vec<f64> = seed[..w * h].iter().map(|&v| if v < 6.0 { 0.0 } else { v }).collect();
        let r = image(w, h, &z);
        let f = if tiff { Format::DepthTiff } else { Format::DepthPng };
        let back = decode(&encode(&r, f, None), 1000.0);
        prop_assert_eq!(back.valid.clone(), r.valid.clone());
        for (a, b) in back.depth_map().iter().zip(r.depth_map()) {
            if b.is_finite() { prop_assert!((a - b).abs() <= 0.0005 + 1e-12, "{a} vs {b}: 0.5 mm"); }
        }
    }

    #[test]
    fn corruption_never_panics(edits in proptest::collection::vec((0usize..400, any::<u8>()), 1..8), tiff in any::<bool>()) {
        let r = image(5, 4, &[1.5; 20]);
        let mut b = encode(&r, if tiff { Format::DepthTiff } else { Format::DepthPng }, None);
        for (i, v) in edits {
            let n = b.len();
            b[i % n] = v;
        }
        let _ = depth::read(&b, Path::new("d"), &ReadOptions::default());
    }
}
