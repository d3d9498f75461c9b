//! Point-to-plane ICP on a bunny pair (bun000 onto bun045 from 5 deg / 5 mm off bun.conf),
//! marr against Open3D's `registration_icp` in the same run (same start, 5 mm gate, 30
//! iterations), then a criterion measurement of marr alone.
#[path = "../tests/icp_common/mod.rs"]
mod icp_common;

use criterion::{criterion_group, criterion_main, Criterion};
use marr_register::icp::bench::compare_with_open3d;
use marr_register::icp::{register_icp, IcpParams, IcpTarget, Multiscale};

fn params() -> IcpParams {
    IcpParams {
        max_correspondence_distance_m: 0.005,
        max_iterations: 30,
        multiscale: Multiscale::Off,
        ..Default::default()
    }
}

fn bench(c: &mut Criterion) {
    let Some(dir) = icp_common::bunny_dir() else {
        eprintln!("stanford-bunny data missing: ICP benchmark skipped");
        return;
    };
    let (s, t) = ("bun000.ply", "bun045.ply");
    let src = icp_common::load_scan(&dir, s);
    let tgt = icp_common::load_scan(&dir, t);
    let truth = icp_common::truth(&dir, s, t);
    let init = icp_common::perturb(&truth, &src, 5f64.to_radians(), 0.005, 7);
    let p = params();
    match compare_with_open3d(
        &src,
        &tgt,
        &dir.join(s),
        &dir.join(t),
        &init,
        &truth,
        &p,
        5,
        "python3",
    ) {
        Ok(r) => println!("{}", r.table()),
        Err(e) => eprintln!("comparison failed: {e}"),
    }
    c.bench_function(
        "icp point-to-plane bun000->bun045 (5 mm gate, 30 it)",
        |b| {
            b.iter(|| {
                let target = IcpTarget::from_cloud(&tgt).expect("target");
                register_icp(&src, &target, &init, &p).expect("icp")
            })
        },
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
