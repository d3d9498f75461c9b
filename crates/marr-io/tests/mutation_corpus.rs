//! A mutation corpus runner (issue 19: "a fuzz target per parser ... seeded with the shared
//! real files"): every reader gets the shared real files of its format, bit-flipped,
//! truncated, with header numbers blown up and chunks duplicated, from a fixed seed. Each
//! mutant must give a result or a typed error, never a panic, under a 1 GiB read limit.
//!
//! `MARR_FUZZ_MUTANTS` sets the mutants per file (default 64, about a second in CI), for longer
//! campaigns.

use marr_io::ReadOptions;
use std::path::PathBuf;

/// SplitMix64: a fixed-seed stream without a dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// One mutant of `bytes`.
fn mutate(bytes: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = bytes.to_vec();
    match rng.below(5) {
        // Flip a few bits anywhere.
        0 => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        // Truncate.
        1 => b.truncate(rng.below(b.len())),
        // Blow up a number in the header (the first 1 KiB): counts, sizes, dimensions.
        2 => {
            let head = b.len().min(1024);
            let digits: Vec<usize> = (0..head).filter(|&i| b[i].is_ascii_digit()).collect();
            if let Some(&i) = digits.get(rng.below(digits.len())) {
                let big: &[u8] = [&b"4294967295"[..], b"99999999999", b"0", b"-1"][rng.below(4)];
                b.splice(i..i + 1, big.iter().copied());
            } else {
                let i = rng.below(head);
                b[i] = 0xFF;
            }
        }
        // Duplicate a chunk in place.
        3 => {
            let i = rng.below(b.len());
            let n = rng.below(4096).min(b.len() - i);
            let chunk: Vec<u8> = b[i..i + n].to_vec();
            b.splice(i..i, chunk);
        }
        // Overwrite a run with zeros or 0xFF (binary length fields, compressed blocks).
        _ => {
            let i = rng.below(b.len());
            let n = (1 + rng.below(16)).min(b.len() - i);
            let v = if rng.below(2) == 0 { 0 } else { 0xFF };
            b[i..i + n].iter_mut().for_each(|x| *x = v);
        }
    }
    b
}

#[test]
fn mutants_of_the_shared_real_files_give_results_or_typed_errors() {
    let files = [
        "pcl-test/bun0.pcd",
        "pcl-test/milk_color.pcd",
        "pcl-test/cube.ply",
        "open3d-testdata/Feature/cloud_bin_0.pcd",
        "stanford-bunny/reconstruction/bun_zipper_res4.ply",
        "stanford-bunny/data/bun.conf",
        "trimesh-cad-parts/angle_block.STL",
        "trimesh-cad-parts/octagonal_pocket.stl",
        "trimesh-cad-parts/featuretype.STEP",
        "open3d-testdata/RGBD/depth/00000.png",
        "open3d-testdata/RGBD/other_formats/TUM_depth.png",
    ];
    let per_file: usize = std::env::var("MARR_FUZZ_MUTANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    let dir = std::env::temp_dir().join(format!("marr-mutants-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let opts = ReadOptions {
        max_memory_bytes: 1 << 30,
        ..Default::default()
    };
    let mut rng = Rng(0x5EED_0019);
    let (mut ok, mut typed) = (0usize, 0usize);
    for rel in files {
        let Some(path) = marr_testkit::data_path(rel) else {
            return;
        };
        let bytes = std::fs::read(&path).unwrap();
        let name = path.file_name().unwrap().to_owned();
        for k in 0..per_file {
            let m = mutate(&bytes, &mut rng);
            let p: PathBuf = dir.join(&name);
            std::fs::write(&p, &m).unwrap();
            let r = std::panic::catch_unwind(|| {
                if rel.ends_with(".conf") {
                    marr_io::conf::read_conf(&p).map(|_| ())
                } else {
                    marr_io::read_path(&p, &opts).map(|_| ())
                }
            });
            match r {
                Ok(Ok(())) => ok += 1,
                Ok(Err(e)) => {
                    typed += 1;
                    assert!(!e.to_string().is_empty(), "{rel} mutant {k}: empty message");
                }
                Err(_) => {
                    let keep = std::env::temp_dir()
                        .join(format!("marr-panic-{k}-{}", name.to_string_lossy()));
                    let _ = std::fs::write(&keep, &m);
                    panic!("{rel} mutant {k} panicked (kept as {})", keep.display());
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("{} mutants: {ok} read, {typed} typed errors", ok + typed);
    assert!(typed > 0, "some mutants must be refused");
}
