//! Malformed PCD files: every failure is a typed error with a position, never a panic or a
//! blind allocation.

use marr_geom::{Point3, PointCloud, ScalarField, TriangleMesh};
use marr_io::{pcd, Document, Encoding, Geometry, IoError, Location, ReadOptions, WriteOptions};
use std::path::Path;

fn p() -> &'static Path {
    Path::new("t.pcd")
}

fn read(b: &[u8]) -> Result<Document, IoError> {
    pcd::read(b, p(), &ReadOptions::default())
}

fn sample_file(enc: Encoding) -> Vec<u8> {
    let pts: Vec<Point3<f64>> = (0..200)
        .map(|i| Point3::new(i as f64 * 0.25, (i % 7) as f64, -(i as f64) * 0.5))
        .collect();
    let mut c = PointCloud::from_points(pts);
    c.scalars.push(ScalarField::new(
        "intensity",
        (0..200).map(|i| (i * 3 % 17) as f64).collect(),
    ));
    let mut out = Vec::new();
    let opts = WriteOptions {
        encoding: enc,
        ..Default::default()
    };
    pcd::write(&Document::new(Geometry::Cloud(c)), &opts, &mut out, p()).expect("write sample");
    out
}

fn location(e: &IoError) -> Location {
    match e {
        IoError::Parse { location, .. } => *location,
        other => panic!("expected IoError::Parse, got {other:?}"),
    }
}

fn data_start(b: &[u8]) -> usize {
    let i = b.windows(5).position(|w| w == b"DATA ").expect("DATA line");
    i + b[i..].iter().position(|&c| c == b'\n').expect("newline") + 1
}

#[test]
fn truncated_ascii_names_a_line() {
    let f = sample_file(Encoding::Ascii);
    let cut = &f[..f.len() - 600];
    let e = read(cut).unwrap_err();
    let Location::Line(l) = location(&e) else {
        panic!("ascii errors carry a line: {e}")
    };
    assert!(
        l > 11 && l < 212,
        "line {l} inside the body (header has 11 lines): {e}"
    );
}

#[test]
fn truncated_binary_names_a_byte() {
    for enc in [Encoding::BinaryLittleEndian, Encoding::BinaryCompressed] {
        let f = sample_file(enc);
        for cut in [f.len() - 1, data_start(&f) + 5, data_start(&f) + 20] {
            let e = read(&f[..cut]).unwrap_err();
            let Location::Byte(b) = location(&e) else {
                panic!("{enc:?}: binary errors carry a byte offset: {e}")
            };
            assert!(
                b as usize >= data_start(&f) && b as usize <= cut,
                "{enc:?} cut {cut}: offset {b}: {e}"
            );
            assert!(e.to_string().contains("t.pcd"), "error names the file: {e}");
        }
    }
}

const HEAD: &str = "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

#[test]
fn points_must_equal_width_times_height() {
    let f = format!("{HEAD}WIDTH 10\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 21\nDATA ascii\n");
    assert_eq!(
        location(&read(f.as_bytes()).unwrap_err()),
        Location::Line(10),
        "the POINTS line"
    );
}

#[test]
fn huge_point_counts_fail_before_allocating() {
    for data in ["ascii", "binary", "binary_compressed"] {
        let mut f =
            format!("{HEAD}WIDTH 1000000000000\nHEIGHT 1\nPOINTS 1000000000000\nDATA {data}\n")
                .into_bytes();
        f.extend_from_slice(&[0x10, 0, 0, 0, 0xff, 0xff, 0xff, 0xff, 1, 2, 3, 4]);
        let t = std::time::Instant::now();
        let e = read(&f).unwrap_err();
        assert!(matches!(e, IoError::Parse { .. }), "{data}: {e}");
        assert!(
            t.elapsed().as_millis() < 100,
            "{data}: refused at once, took {:?}",
            t.elapsed()
        );
    }
    // WIDTH * HEIGHT overflowing u64
    let f = format!("{HEAD}WIDTH 18446744073709551615\nHEIGHT 3\nDATA binary\n");
    assert!(matches!(read(f.as_bytes()), Err(IoError::Parse { .. })));
}

fn compressed(stream: &[u8], compressed_size: u32, uncompressed: u32, points: usize) -> Vec<u8> {
    let mut f =
        format!("{HEAD}WIDTH {points}\nHEIGHT 1\nPOINTS {points}\nDATA binary_compressed\n")
            .into_bytes();
    f.extend_from_slice(&compressed_size.to_le_bytes());
    f.extend_from_slice(&uncompressed.to_le_bytes());
    f.extend_from_slice(stream);
    f
}

/// An LZF stream of `len` zero bytes: a literal 0, then back-references of distance 1 and
/// the longest length, 264 bytes per 3 (the format's 88-fold maximum).
fn lzf_zeros(len: u64) -> Vec<u8> {
    let mut s = vec![0u8, 0];
    let mut left = len - 1;
    while left > 0 {
        let take = left.min(264);
        match take {
            9..=264 => s.extend_from_slice(&[0xE0, (take - 9) as u8, 0]),
            3..=8 => s.extend_from_slice(&[((take - 2) << 5) as u8, 0]),
            _ => {
                s.push((take - 1) as u8);
                s.extend(std::iter::repeat_n(0u8, take as usize));
            }
        }
        left -= take;
    }
    s
}

#[test]
fn lzf_zero_generator_makes_valid_files() {
    let n = 1000;
    let s = lzf_zeros(12 * n as u64);
    let doc = read(&compressed(&s, s.len() as u32, 12 * n as u32, n)).unwrap();
    let Geometry::Cloud(c) = doc.geometry else {
        panic!()
    };
    assert_eq!(c.points, vec![Point3::origin(); n]);
}

#[test]
fn lzf_bomb_is_refused_before_decompressing() {
    // 15 MB of back-references declared as 110 M x y z points (1.3 GB decompressed). Before
    // the fix it read, peaking at 5.17 GB resident (24.6 s).
    let n = 110_000_000usize;
    let s = lzf_zeros(12 * n as u64);
    let f = compressed(&s, s.len() as u32, 12 * n as u32, n);
    let e = read(&f).unwrap_err();
    let msg = e.to_string();
    let IoError::TooLarge {
        needed_bytes,
        location,
        reason,
        ..
    } = &e
    else {
        panic!("expected TooLarge, got {e:?}")
    };
    // max(1.32 GB block + 2.64 GB columns, 2.64 GB columns + 2.64 GB points)
    assert_eq!(*needed_bytes, 5_280_000_000, "{msg}");
    assert_eq!(
        *location,
        Location::Byte(data_start(&f) as u64 + 4),
        "{msg}"
    );
    assert!(reason.contains("4.0 GiB limit"), "{msg}");
    assert!(
        msg.contains("t.pcd") && msg.contains("110000000 points") && msg.contains("4.9 GiB"),
        "names the file, the claim and the memory: {msg}"
    );
    // The limit is the caller's.
    let small = lzf_zeros(12 * 1000);
    let f = compressed(&small, small.len() as u32, 12 * 1000, 1000);
    let tight = ReadOptions {
        max_memory_bytes: 1000 * 48 - 1,
        ..Default::default()
    };
    let e = pcd::read(&f, p(), &tight).unwrap_err();
    assert!(matches!(e, IoError::TooLarge { .. }), "{e}");
    let enough = ReadOptions {
        max_memory_bytes: 1000 * 48,
        ..Default::default()
    };
    assert!(pcd::read(&f, p(), &enough).is_ok());
}

#[test]
fn lzf_size_beyond_the_format_expansion_is_a_lying_header() {
    // 12 literal bytes cannot expand to 12 * 89 bytes.
    let lit: Vec<u8> = std::iter::once(11u8).chain([0u8; 12]).collect();
    let e = read(&compressed(&lit, 13, 12 * 96, 96)).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(&e, IoError::TooLarge { reason, .. } if reason.contains("at most 1144 (88-fold)")),
        "{msg}"
    );
}

/// An ascii PCD with one point whose `FIELDS` line lists `names` (all `F 4`, value 0).
fn many_fields(names: &[String]) -> Vec<u8> {
    let rep = |v: &str| vec![v; names.len()].join(" ");
    format!(
        "VERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n{}\n",
        names.join(" "),
        rep("4"),
        rep("F"),
        rep("1"),
        rep("0")
    )
    .into_bytes()
}

#[test]
fn two_hundred_thousand_fields_parse_and_duplicates_are_still_found() {
    // The duplicate-name check scanned every earlier field: 80,000 fields took 18.4 s,
    // 200,000 would take about two minutes. Speed is the bench's to check; this checks
    // that such a header reads, and that a duplicate among them is still refused.
    let mut names: Vec<String> = ["x", "y", "z", "_", "_"].map(String::from).to_vec();
    names.extend((5..200_000).map(|i| format!("f{i}")));
    let doc = read(&many_fields(&names)).unwrap();
    let Geometry::Cloud(c) = doc.geometry else {
        panic!()
    };
    assert_eq!(c.len(), 1);
    assert_eq!(
        c.scalars.len(),
        200_000 - 5,
        "every field but x y z and padding"
    );
    assert_eq!(c.scalars[0].name, "f5");
    assert_eq!(c.scalars.last().unwrap().name, "f199999");
    names.push("f7".into());
    let e = read(&many_fields(&names)).unwrap_err();
    assert_eq!(location(&e), Location::Line(2), "the FIELDS line: {e}");
    assert!(e.to_string().contains("\"f7\" appears twice"), "{e}");
}

#[test]
fn compressed_size_larger_than_file() {
    let f = compressed(&[11, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], 5000, 12, 1);
    let e = read(&f).unwrap_err();
    assert!(e.to_string().contains("larger than"), "{e}");
}

#[test]
fn lzf_wrong_size_and_bad_back_reference() {
    // 12 literal bytes = one point, but the header claims two points (24 bytes)
    let lit: Vec<u8> = std::iter::once(11u8).chain([0u8; 12]).collect();
    let e = read(&compressed(&lit, 13, 24, 2)).unwrap_err();
    assert!(e.to_string().contains("decodes to 12 bytes"), "{e}");
    // uncompressed size that disagrees with POINTS x record size
    let e = read(&compressed(&lit, 13, 12, 2)).unwrap_err();
    assert!(e.to_string().contains("uncompressed size"), "{e}");
    // literal of 4 bytes, then a back-reference 9 bytes back
    let bad = [3u8, 1, 2, 3, 4, 0xe0, 1, 8];
    let f = compressed(&bad, bad.len() as u32, 12, 1);
    let e = read(&f).unwrap_err();
    let start = data_start(&f) + 8;
    assert_eq!(
        location(&e),
        Location::Byte(start as u64 + 5),
        "offset of the bad token: {e}"
    );
    assert!(e.to_string().contains("back-reference"), "{e}");
}

#[test]
fn unknown_type_size() {
    let f = "VERSION 0.7\nFIELDS x y z\nSIZE 4 2 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
    let e = read(f.as_bytes()).unwrap_err();
    assert_eq!(location(&e), Location::Line(4), "TYPE line: {e}");
    let f = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
    assert!(read(f.as_bytes())
        .unwrap_err()
        .to_string()
        .contains("unknown TYPE"));
    let f =
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
    assert_eq!(
        location(&read(f.as_bytes()).unwrap_err()),
        Location::Line(3),
        "SIZE length mismatch"
    );
}

#[test]
fn missing_data_line_and_empty_file() {
    let f = format!("{HEAD}WIDTH 1\nHEIGHT 1\nPOINTS 1\n");
    let e = read(f.as_bytes()).unwrap_err();
    assert!(e.to_string().contains("no DATA line"), "{e}");
    let e = read(b"").unwrap_err();
    assert!(matches!(e, IoError::Parse { .. }), "{e}");
    assert!(marr_io::read_bytes(b"", p(), &ReadOptions::default()).is_err());
    let e = read(b"FIELDS x y z\nDATA ascii\n").unwrap_err();
    assert!(e.to_string().contains("neither WIDTH nor POINTS"), "{e}");
    let e = read(format!("{HEAD}WIDTH 1\nPOINTS 1\nDATA zip\n").as_bytes()).unwrap_err();
    assert!(e.to_string().contains("unknown encoding"), "{e}");
}

#[test]
fn ascii_value_errors() {
    let f = format!("{HEAD}WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 five 6\n");
    let e = read(f.as_bytes()).unwrap_err();
    assert_eq!(
        location(&e),
        Location::Line(12),
        "second data line (DATA is line 10): {e}"
    );
    // wrong token count on line 12 (padded so the size pre-check passes)
    let f = format!("{HEAD}WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4      6\n");
    let e = read(f.as_bytes()).unwrap_err();
    assert_eq!(location(&e), Location::Line(12), "{e}");
    assert!(e.to_string().contains("2 values"), "{e}");
}

#[test]
fn v05_defaults_count_fields_padding_and_colours() {
    // no SIZE / TYPE / COUNT / VIEWPOINT: everything F 4
    let f = "# .PCD v.5\nVERSION .5\nFIELDS x y z\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 nan\n";
    let Geometry::Cloud(c) = read(f.as_bytes()).unwrap().geometry else {
        panic!()
    };
    assert_eq!(c.points[0], Point3::new(1.0, 2.0, 3.0));
    assert!(c.points[1].z.is_nan(), "nan token");
    // COUNT 3 histogram, `_` padding, rgb as integer and as float bits, label
    let bits = f32::from_bits(0x00ff_8001);
    let f = format!(
        "VERSION 0.7\nFIELDS x y z h _ rgb label\nSIZE 4 4 4 2 1 4 4\nTYPE F F F U U F U\nCOUNT 1 1 1 3 2 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n0 0 0 1 2 3 9 9 16744449 7\n1 1 1 4 5 6 9 9 {bits:e} 8\n"
    );
    let Geometry::Cloud(c) = read(f.as_bytes()).unwrap().geometry else {
        panic!()
    };
    let names: Vec<&str> = c.scalars.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        ["h_0", "h_1", "h_2"],
        "COUNT 3 -> three scalars, padding skipped"
    );
    assert_eq!(c.scalars[2].values, vec![3.0, 6.0]);
    assert_eq!(
        c.colors.unwrap(),
        vec![[255, 128, 1, 255], [255, 128, 1, 255]],
        "0xFF8001 both ways"
    );
    assert_eq!(c.labels.unwrap(), vec![7, 8]);
    // same layout in binary: record 3*4 + 3*2 + 2 + 4 + 4 = 28 bytes
    let mut b = b"VERSION 0.7\nFIELDS x y z h _ rgba\nSIZE 4 4 4 2 1 4\nTYPE F F F U U U\nCOUNT 1 1 1 3 2 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n".to_vec();
    for v in [1.5f32, -2.0, 0.25] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for v in [10u16, 20, 30] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&[0xAA, 0xBB]);
    b.extend_from_slice(&0x80102030u32.to_le_bytes());
    let Geometry::Cloud(c) = read(&b).unwrap().geometry else {
        panic!()
    };
    assert_eq!(c.points[0], Point3::new(1.5, -2.0, 0.25));
    assert_eq!(c.scalars[1].values, vec![20.0]);
    assert_eq!(
        c.colors.unwrap()[0],
        [0x10, 0x20, 0x30, 0x80],
        "rgba keeps alpha 0x80"
    );
}

#[test]
fn feature_only_files_and_meshes_are_refused() {
    let f = "VERSION 0.7\nFIELDS fpfh\nSIZE 4\nTYPE F\nCOUNT 33\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n";
    let mut b = f.as_bytes().to_vec();
    b.extend_from_slice(&[0u8; 132]);
    assert!(matches!(read(&b), Err(IoError::Unsupported { .. })));
    let mesh = TriangleMesh::default();
    let mut out = Vec::new();
    let e = pcd::write(
        &Document::new(Geometry::Mesh(mesh)),
        &WriteOptions::default(),
        &mut out,
        p(),
    )
    .unwrap_err();
    assert!(matches!(e, IoError::CannotWrite { .. }), "{e}");
    let mut c = PointCloud::from_points(vec![Point3::origin()]);
    c.scalars.push(ScalarField::new("two words", vec![1.0]));
    let e = pcd::write(
        &Document::new(Geometry::Cloud(c)),
        &WriteOptions::default(),
        &mut out,
        p(),
    )
    .unwrap_err();
    assert!(matches!(e, IoError::CannotWrite { .. }), "{e}");
}

#[test]
fn georeferenced_positions_are_written_as_f64() {
    let c = PointCloud::from_points(vec![Point3::new(500_000.123_456, 4_649_776.654_321, 12.5)]);
    let mut out = Vec::new();
    let opts = WriteOptions {
        encoding: Encoding::BinaryLittleEndian,
        ..Default::default()
    };
    pcd::write(
        &Document::new(Geometry::Cloud(c.clone())),
        &opts,
        &mut out,
        p(),
    )
    .unwrap();
    assert!(
        String::from_utf8_lossy(&out).contains("SIZE 8 8 8"),
        "F 8 positions"
    );
    assert_eq!(
        read(&out).unwrap().geometry,
        Geometry::Cloud(c),
        "exact round trip"
    );
}
