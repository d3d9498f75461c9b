//! Inputs that are not regular files (devices, pipes): `read_path` must not slurp an endless
//! stream. Before the fix `/dev/zero` was read until memory ran out (1 GB resident after
//! 1.2 s under a 2 GB address-space limit, without one until the machine's 23 GB).

#![cfg(unix)]

use marr_geom::{Point3, TriangleMesh};
use marr_io::{read_path, Document, Encoding, Format, Geometry, IoError, ReadOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A FIFO in a fresh temporary directory, or `None` (with a loud message) without `mkfifo`.
fn fifo(name: &str) -> Option<PathBuf> {
    let p = marr_testkit::temp_dir(name).join("input");
    let _ = std::fs::remove_file(&p);
    let made = std::process::Command::new("mkfifo")
        .arg(&p)
        .status()
        .is_ok_and(|s| s.success());
    if !made {
        eprintln!("SKIP {name}: cannot create a FIFO with mkfifo");
        return None;
    }
    Some(p)
}

/// Writes `data` into the FIFO `p` (`repeat` times, or until the reader goes away).
fn feed(p: &Path, data: Vec<u8>, repeat: usize) -> std::thread::JoinHandle<()> {
    let p = p.to_path_buf();
    std::thread::spawn(move || {
        let Ok(mut f) = std::fs::OpenOptions::new().write(true).open(&p) else {
            return;
        };
        for _ in 0..repeat {
            if f.write_all(&data).is_err() {
                return; // the reader closed its end
            }
        }
    })
}

#[test]
fn dev_zero_and_dev_urandom_are_refused_at_once() {
    for dev in ["/dev/zero", "/dev/urandom"] {
        let p = Path::new(dev);
        if !p.exists() {
            eprintln!("SKIP: no {dev}");
            continue;
        }
        let e = read_path(p, &ReadOptions::default()).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, IoError::UnknownFormat { .. })
                && msg.contains("not a regular file (character device)"),
            "{dev}: {msg}"
        );
        // The readers of text side files stop at the first NUL byte too.
        let e = marr_io::conf::read_conf(p).unwrap_err();
        assert!(matches!(e, IoError::UnknownFormat { .. }), "{dev}: {e}");
        let e = marr_io::depth::read_intrinsics_json(p).unwrap_err();
        assert!(matches!(e, IoError::UnknownFormat { .. }), "{dev}: {e}");
    }
}

#[test]
fn an_endless_stream_stops_at_the_read_limit() {
    let Some(p) = fifo("stream-endless") else {
        return;
    };
    // Valid XYZ text, forever (2^40 lines); the reader must stop at its limit.
    let writer = feed(&p, b"1 2 3\n".repeat(1000), usize::MAX);
    let opts = ReadOptions {
        max_memory_bytes: 1 << 20,
        ..Default::default()
    };
    let e = read_path(&p, &opts).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            IoError::StreamTooLong {
                kind: "FIFO",
                limit_bytes: 1_048_576,
                ..
            }
        ) && msg.contains("1.0 MiB"),
        "{msg}"
    );
    writer.join().unwrap();
}

#[test]
fn finite_streams_read_like_files() {
    // Short text, shorter than the prefix looked at.
    let Some(p) = fifo("stream-xyz") else {
        return;
    };
    let w = feed(&p, b"1 2 3\n4 5 6\n".to_vec(), 1);
    let doc = read_path(&p, &ReadOptions::default()).unwrap();
    w.join().unwrap();
    assert_eq!(doc.geometry.to_cloud().len(), 2);
    // A 100 KB binary STL: judged by its first 64 KiB, which hold no length to check.
    let n = 2000u32;
    let vertices: Vec<Point3<f64>> = (0..3 * n)
        .map(|i| Point3::new(f64::from(i), f64::from(i % 7), 0.5))
        .collect();
    let faces: Vec<[u32; 3]> = (0..n).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
    let mesh = TriangleMesh {
        vertices,
        faces,
        ..Default::default()
    };
    let mut stl = Vec::new();
    marr_io::format::write_to(
        &Document::new(Geometry::Mesh(mesh)),
        Format::Stl,
        &marr_io::WriteOptions {
            encoding: Encoding::BinaryLittleEndian,
            ..Default::default()
        },
        &mut stl,
        Path::new("m.stl"),
    )
    .unwrap();
    assert_eq!(stl.len(), 84 + 50 * n as usize);
    let Some(p) = fifo("stream-stl") else {
        return;
    };
    let w = feed(&p, stl, 1);
    let doc = read_path(&p, &ReadOptions::default()).unwrap();
    w.join().unwrap();
    let Geometry::Mesh(m) = doc.geometry else {
        panic!("{}", doc.geometry.kind())
    };
    assert_eq!(m.faces.len(), n as usize);
}
