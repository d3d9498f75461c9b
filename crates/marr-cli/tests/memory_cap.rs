//! The bombs of issue 19 under an address-space cap (`ulimit -v`, 2 GiB): the lying PNG
//! header, the PCD whose compressed block claims 1.3 GB, an endless stream. Each must end
//! in a typed error (exit 1 or 2), not an abort (exit 134) or an out-of-memory kill.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn marr_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_marr"))
}

/// CRC-32 (IEEE) of `data`, bitwise (PNG chunk checksums).
fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= b as u32;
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

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
}

/// A 16-bit grey PNG whose header claims `w x h` and whose data is an empty zlib stream.
fn lying_png(w: u32, h: u32) -> Vec<u8> {
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[16, 0, 0, 0, 0]);
    chunk(&mut png, b"IHDR", &ihdr);
    chunk(
        &mut png,
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    );
    chunk(&mut png, b"IEND", &[]);
    png
}

/// `marr args...` under `ulimit -v` of 2 GiB; returns the exit code and stderr.
fn capped(args: &[&str]) -> (Option<i32>, String) {
    let mut cmd = String::from("ulimit -v 2097152 && exec \"$0\"");
    for k in 0..args.len() {
        cmd.push_str(&format!(" \"${}\"", k + 1));
    }
    let out = Command::new("sh")
        .arg("-c")
        .arg(cmd)
        .arg(marr_bin())
        .args(args)
        .output()
        .expect("sh");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("marr-memcap-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn bombs_end_in_typed_errors_under_a_memory_cap() {
    let png = temp("lying.png");
    std::fs::write(&png, lying_png(1_000_000, 1_000_000)).unwrap();
    let png60k = temp("lying60k.png");
    std::fs::write(&png60k, lying_png(60_000, 60_000)).unwrap();
    let pcd = temp("bomb.pcd");
    let mut body = b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 110000000\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 110000000\nDATA binary_compressed\n".to_vec();
    body.extend_from_slice(&16u32.to_le_bytes());
    body.extend_from_slice(&1_320_000_000u32.to_le_bytes());
    body.extend_from_slice(&[0x1f; 16]);
    std::fs::write(&pcd, body).unwrap();
    for (what, args) in [
        ("PNG claiming 10^6 x 10^6", vec!["info", s(&png)]),
        ("PNG claiming 60,000 x 60,000", vec!["info", s(&png60k)]),
        (
            "PNG as a depth view for normals",
            vec!["normals", s(&png), "--out", s(&temp("n.ply"))],
        ),
        ("PCD block claiming 1.3 GB", vec!["info", s(&pcd)]),
        ("/dev/zero", vec!["info", "/dev/zero"]),
    ] {
        let (code, err) = capped(&args);
        assert!(
            matches!(code, Some(1 | 2)),
            "{what}: exit {code:?} (a typed error exits 1 or 2), stderr: {err}"
        );
        assert!(
            err.contains("error") && !err.contains("ulimit"),
            "{what}: not marr's typed error: {err}"
        );
        assert!(
            !err.contains("memory allocation of"),
            "{what}: aborted: {err}"
        );
    }
}
