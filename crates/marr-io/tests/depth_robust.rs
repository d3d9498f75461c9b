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
    // A PNG header patched to 10^5 x 10^5 without fixing its CRC: a decode error (the
    // lying header with a valid CRC is `lying_png_dimensions_are_refused_before_allocating`).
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

/// CRC-32 (ISO-HDLC, as PNG chunks use it), bitwise.
fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn png_chunk(out: &mut Vec<u8>, ty: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend_from_slice(ty);
    out.extend_from_slice(data);
    let crc = crc32(&out[start..]);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// A zlib stream of `n` zero bytes: one fixed-Huffman deflate block of a literal 0 and
/// back-references (length 258, distance 1), 13 bits per 258 bytes (159-fold expansion).
fn zlib_zeros(n: u64) -> Vec<u8> {
    struct Bits {
        out: Vec<u8>,
        acc: u64,
        used: u32,
    }
    impl Bits {
        fn put(&mut self, v: u32, n: u32) {
            self.acc |= u64::from(v) << self.used;
            self.used += n;
            while self.used >= 8 {
                self.out.push(self.acc as u8);
                self.acc >>= 8;
                self.used -= 8;
            }
        }
        /// Huffman codes go most significant bit first.
        fn code(&mut self, code: u32, n: u32) {
            self.put(code.reverse_bits() >> (32 - n), n);
        }
    }
    let mut b = Bits {
        out: vec![0x78, 0x01],
        acc: 0,
        used: 0,
    };
    b.put(1, 1); // BFINAL
    b.put(1, 2); // BTYPE = fixed Huffman
    let mut left = n;
    if left > 0 {
        b.code(0x30, 8); // literal 0
        left -= 1;
    }
    while left >= 258 {
        b.code(0xC5, 8); // length code 285 = 258 bytes
        b.code(0, 5); // distance code 0 = 1 byte back
        left -= 258;
    }
    for _ in 0..left {
        b.code(0x30, 8);
    }
    b.code(0, 7); // end of block
    if b.used > 0 {
        b.out.push(b.acc as u8);
    }
    let adler = (((n % 65521) as u32) << 16) | 1;
    b.out.extend_from_slice(&adler.to_be_bytes());
    b.out
}

/// A 16-bit grey PNG that claims `w x h` pixels and holds `zlib` as its image data.
fn png16(w: u32, h: u32, zlib: &[u8]) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[16, 0, 0, 0, 0]);
    png_chunk(&mut out, b"IHDR", &ihdr);
    png_chunk(&mut out, b"IDAT", zlib);
    png_chunk(&mut out, b"IEND", &[]);
    out
}

/// Raw (filtered) bytes of a non-interlaced 16-bit grey image: a filter byte per row.
fn raw_len(w: u64, h: u64) -> u64 {
    h * (1 + 2 * w)
}

#[test]
fn zero_png_generator_makes_valid_files() {
    let b = png16(30, 20, &zlib_zeros(raw_len(30, 20)));
    let r = decode(&b, 1000.0);
    assert_eq!((r.width, r.height), (30, 20));
    assert_eq!(r.valid_count(), 0, "all-zero depth is no return");
}

#[test]
fn lying_png_dimensions_are_refused_before_allocating() {
    // 68 bytes whose (CRC-correct) IHDR claims 10^6 x 10^6 16-bit pixels: 2 TB of samples.
    // Before the fix the reader allocated them and the process aborted.
    let b = png16(1_000_000, 1_000_000, &zlib_zeros(3));
    assert!(b.len() < 100, "{} bytes", b.len());
    let e = depth::read(&b, Path::new("lying.png"), &ReadOptions::default()).unwrap_err();
    let msg = e.to_string();
    match &e {
        IoError::TooLarge {
            needed_bytes,
            reason,
            ..
        } => {
            assert_eq!(*needed_bytes, 33 * 1_000_000_000_000, "{msg}");
            assert!(reason.contains("header lies"), "{msg}");
        }
        other => panic!("expected TooLarge, got {other:?}"),
    }
    assert!(
        msg.contains("lying.png") && msg.contains("1000000 x 1000000"),
        "names the file and the claimed size: {msg}"
    );
    // decode_depth_pixels refuses it the same way.
    assert!(matches!(
        depth::decode_depth_pixels(&b, Path::new("lying.png")),
        Err(IoError::TooLarge { .. })
    ));
}

#[test]
fn png_deflate_bomb_is_refused_by_the_memory_limit() {
    // 5 MB of deflate that really expands to 20,000 x 20,000 zero pixels (800 MB of
    // samples, 13 GB as a range image). Before the fix: 4 GB resident, then an abort
    // allocating 9.6 GB.
    let b = png16(20_000, 20_000, &zlib_zeros(raw_len(20_000, 20_000)));
    let e = depth::read(&b, Path::new("bomb.png"), &ReadOptions::default()).unwrap_err();
    let msg = e.to_string();
    let IoError::TooLarge {
        needed_bytes,
        reason,
        ..
    } = &e
    else {
        panic!("expected TooLarge, got {e:?}")
    };
    assert_eq!(*needed_bytes, 33 * 400_000_000, "{msg}");
    assert!(
        reason.contains("4.0 GiB limit") && msg.contains("bomb.png") && msg.contains("12.3 GiB"),
        "{msg}"
    );
    // The limit is the caller's: a small one refuses a small image, a large one admits it.
    let small = png16(300, 200, &zlib_zeros(raw_len(300, 200)));
    let tight = ReadOptions {
        max_memory_bytes: 33 * 300 * 200 - 1,
        ..Default::default()
    };
    assert!(matches!(
        depth::read(&small, Path::new("s.png"), &tight),
        Err(IoError::TooLarge { .. })
    ));
    let enough = ReadOptions {
        max_memory_bytes: 33 * 300 * 200,
        ..Default::default()
    };
    assert!(depth::read(&small, Path::new("s.png"), &enough).is_ok());
}

#[test]
fn lying_tiff_dimensions_are_a_typed_error() {
    let r = image(3, 2, &[1.0; 6]);
    let mut b = encode(&r, Format::DepthTiff, None);
    assert_eq!(&b[..4], b"II*\0", "little-endian TIFF");
    let ifd = u32::from_le_bytes(b[4..8].try_into().unwrap()) as usize;
    let n = u16::from_le_bytes(b[ifd..ifd + 2].try_into().unwrap()) as usize;
    let mut patched = 0;
    for k in 0..n {
        let e = ifd + 2 + 12 * k;
        let tag = u16::from_le_bytes(b[e..e + 2].try_into().unwrap());
        let ty = u16::from_le_bytes(b[e + 2..e + 4].try_into().unwrap());
        if tag == 256 || tag == 257 {
            // ImageWidth / ImageLength, SHORT (3) or LONG (4)
            match ty {
                3 => b[e + 8..e + 10].copy_from_slice(&60_000u16.to_le_bytes()),
                4 => b[e + 8..e + 12].copy_from_slice(&60_000u32.to_le_bytes()),
                _ => panic!("type {ty}"),
            }
            patched += 1;
        }
    }
    assert_eq!(patched, 2);
    let e = depth::read(&b, Path::new("lying.tif"), &ReadOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, IoError::TooLarge { .. }) && msg.contains("60000 x 60000"),
        "{msg}"
    );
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

/// Intrinsics calibrated for another image size are an error, not silently applied
/// (issue 19); the matching size reads as before.
#[test]
fn intrinsics_for_another_image_size_are_refused() {
    let r = image(4, 2, &[1.0; 8]);
    let png = encode(&r, Format::DepthPng, None);
    let opts = |size| ReadOptions {
        intrinsics: Some(K),
        intrinsics_size: Some(size),
        ..Default::default()
    };
    let e = depth::read(&png, Path::new("d.png"), &opts((640, 480))).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, IoError::Parse { .. }) && msg.contains("4 x 2") && msg.contains("640 x 480"),
        "{msg}"
    );
    assert!(depth::read(&png, Path::new("d.png"), &opts((4, 2))).is_ok());
}
