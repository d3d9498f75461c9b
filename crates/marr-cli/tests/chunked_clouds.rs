//! `marr info` and `marr downsample` of big binary PLY clouds read in chunks (issue 19:
//! bounded memory on big real inputs): the same answers as the whole-file path, and memory
//! far below the file's size.

#![allow(clippy::unwrap_used)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

fn marr_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_marr"))
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("marr-chunked-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Point `i` of a seeded cloud (f32 coordinates in a 2 x 1 x 0.5 m box), its normal and
/// colour.
fn point(i: u64) -> ([f32; 3], [f32; 3], [u8; 3]) {
    let mut s = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5851_F42D_4C95_7F2D;
    let mut r = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) as f32
    };
    let p = [2.0 * r(), r(), 0.5 * r()];
    let n = [r() - 0.5, r() - 0.5, 1.0];
    let c = [(r() * 255.0) as u8, 40, (r() * 255.0) as u8];
    (p, n, c)
}

const HEADER_PROPS: &str = "property float x\nproperty float y\nproperty float z\n\
    property float nx\nproperty float ny\nproperty float nz\n\
    property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";

fn write_binary(path: &Path, n: u64) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    write!(
        f,
        "ply\nformat binary_little_endian 1.0\ncomment chunked test\nelement vertex {n}\n{HEADER_PROPS}"
    )
    .unwrap();
    for i in 0..n {
        let (p, nn, c) = point(i);
        for v in p.iter().chain(&nn) {
            f.write_all(&v.to_le_bytes()).unwrap();
        }
        f.write_all(&c).unwrap();
    }
}

/// The same cloud as ASCII (each f32 printed as the shortest decimal of its f64 value, so
/// it reads back to the same number): a file the chunked path does not take.
fn write_ascii(path: &Path, n: u64) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    write!(
        f,
        "ply\nformat ascii 1.0\ncomment chunked test\nelement vertex {n}\n{HEADER_PROPS}"
    )
    .unwrap();
    for i in 0..n {
        let (p, nn, c) = point(i);
        let v: Vec<String> = p
            .iter()
            .chain(&nn)
            .map(|v| format!("{}", *v as f64))
            .collect();
        writeln!(f, "{} {} {} {}", v.join(" "), c[0], c[1], c[2]).unwrap();
    }
}

fn run(args: &[&str]) -> std::process::Output {
    let out = Command::new(marr_bin()).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "marr {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn json(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap()
}

/// 2.2 million points: three chunks of 2^20, the last one partial.
#[test]
fn chunked_answers_equal_the_whole_file() {
    let n = 2_200_000;
    let (bin, asc) = (temp("big.ply"), temp("big_ascii.ply"));
    write_binary(&bin, n);
    write_ascii(&asc, n);
    let (a, b) = (
        json(&run(&["info", bin.to_str().unwrap(), "--json"])),
        json(&run(&["info", asc.to_str().unwrap(), "--json"])),
    );
    assert_eq!(a["points"], n);
    for key in [
        "points",
        "fields",
        "bounding_box",
        "non_finite_points",
        "comments",
        "kind",
    ] {
        assert_eq!(a[key], b[key], "info {key}");
    }
    assert_eq!(a["encoding"], "binary_little_endian");
    // Downsampling: identical clouds from both paths (written as ASCII, compared as text).
    let (da, db) = (temp("down_a.ply"), temp("down_b.ply"));
    for (input, out) in [(&bin, &da), (&asc, &db)] {
        let j = json(&run(&[
            "downsample",
            input.to_str().unwrap(),
            out.to_str().unwrap(),
            "--voxel",
            "0.05",
            "--encoding",
            "ascii",
            "--json",
        ]));
        assert_eq!(j["input_points"], n);
        assert_eq!(j["output_points"], 40 * 20 * 10);
    }
    assert!(
        std::fs::read(&da).unwrap() == std::fs::read(&db).unwrap(),
        "the chunked downsampling differs from the whole-file one"
    );
    for p in [bin, asc, da, db] {
        std::fs::remove_file(p).unwrap();
    }
}

/// `marr args...` under `ulimit -v` of `kib` KiB; returns the exit code and stderr.
fn capped(kib: u64, args: &[&str]) -> (Option<i32>, String) {
    let mut cmd = format!("ulimit -v {kib} && exec \"$0\"");
    for k in 0..args.len() {
        cmd.push_str(&format!(" \"${}\"", k + 1));
    }
    let out = Command::new("sh")
        .arg("-c")
        .arg(cmd)
        .arg(marr_bin())
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A 40 M-point cloud (1.08 GB of binary PLY; held whole, with f64 points and normals, it
/// would take 3 GB) is summarised
/// and downsampled within a 1 GiB address space.
#[test]
fn big_cloud_within_a_memory_cap() {
    let n = 40_000_000u64;
    let p = temp("huge.ply");
    write_binary(&p, n);
    assert!(std::fs::metadata(&p).unwrap().len() > 1_000_000_000);
    let (code, err) = capped(1 << 20, &["info", p.to_str().unwrap(), "--json"]);
    assert_eq!(code, Some(0), "info under 1 GiB: {err}");
    let out = temp("huge_down.ply");
    let (code, err) = capped(
        1 << 20,
        &[
            "downsample",
            p.to_str().unwrap(),
            out.to_str().unwrap(),
            "--voxel",
            "0.02",
        ],
    );
    assert_eq!(code, Some(0), "downsample under 1 GiB: {err}");
    std::fs::remove_file(&p).unwrap();
    std::fs::remove_file(&out).unwrap();
}
