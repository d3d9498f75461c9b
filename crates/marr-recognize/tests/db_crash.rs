//! A writer killed with SIGKILL at random moments leaves a database that opens, passes
//! `PRAGMA integrity_check`, holds every object the writer reported as committed, each with
//! all of its representations, and no partial object.

#![allow(clippy::unwrap_used)] // test helpers

use marr_recognize::db::{ModelDb, ModelStore, RepresentationData};
use std::collections::HashSet;
use std::io::Read;
use std::process::{Command, Stdio};
use std::time::Duration;

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// splitmix64, for reproducible kill delays.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Every object must be complete: its manifest's representation count, triangle count and
/// blob checksums all match what is stored. Returns the stored names.
fn check_complete(db: &ModelDb) -> HashSet<String> {
    let mut names = HashSet::new();
    for s in db.list().unwrap() {
        let reps = db.representations(s.id, None).unwrap();
        let manifest = reps
            .iter()
            .find(|r| r.info.kind == "manifest")
            .unwrap_or_else(|| panic!("{}: partial object without its manifest", s.name));
        let RepresentationData::Json(m) = &manifest.data else {
            panic!("{}: manifest is not JSON", s.name)
        };
        assert_eq!(m["name"], s.name.as_str());
        assert_eq!(
            m["reps"].as_u64(),
            Some(reps.len() as u64),
            "{}: representation count (partial object)",
            s.name
        );
        assert_eq!(m["triangles"].as_u64(), Some(s.triangle_count as u64));
        let mesh = db.mesh(s.id).unwrap();
        assert_eq!(mesh.faces.len(), s.triangle_count, "{}: mesh blob", s.name);
        let fnvs: Vec<String> = reps
            .iter()
            .filter(|r| r.info.kind == "blob")
            .map(|r| match &r.data {
                RepresentationData::Bytes(b) => fnv1a(b).to_string(),
                RepresentationData::Json(_) => panic!("blob stored as JSON"),
            })
            .collect();
        let want: Vec<String> = serde_json::from_value(m["blob_fnv"].clone()).unwrap();
        assert_eq!(fnvs, want, "{}: blob checksums", s.name);
        assert_eq!(
            m["views"].as_u64(),
            Some(s.view_count as u64),
            "{}: view count (views are in the object's transaction)",
            s.name
        );
        names.insert(s.name.clone());
    }
    // Every stored view has its COSMOS entry and every object its clusters.
    let rows = db.cosmos_index().unwrap();
    assert!(
        rows.objects_without_views.is_empty(),
        "objects without COSMOS rows: {:?}",
        rows.objects_without_views
    );
    for s in db.list().unwrap() {
        let views = rows.views.iter().filter(|r| r.object == s.id).count();
        assert_eq!(views, s.view_count, "{}: COSMOS rows per view", s.name);
        let clusters = rows.clusters.iter().filter(|c| c.object == s.id).count();
        let reps = db.representations(s.id, Some("manifest")).unwrap();
        let RepresentationData::Json(m) = &reps[0].data else {
            unreachable!()
        };
        assert_eq!(
            m["clusters"].as_u64(),
            Some(clusters as u64),
            "{}: clusters",
            s.name
        );
    }
    names
}

#[test]
fn killed_writer_leaves_every_committed_object_and_no_partial_one() {
    let dir = marr_testkit::temp_dir("db-crash");
    let path = dir.join("models.sqlite");
    let helper = env!("CARGO_BIN_EXE_db_crash_helper");
    let mut rng = 0x5EED_0003u64;
    // At least 8 kills, and more (up to 40) until one lands inside a transaction: whether a
    // kill does depends on the machine's load (CI once saw 8 kills between transactions).
    let (min_trials, max_trials) = (8, 40);
    let mut trials = 0;
    let mut reported_total = 0usize;
    let mut mid_write_kills = 0usize;
    let mut all_reported = HashSet::new();
    for trial in 0..max_trials {
        if trial >= min_trials && mid_write_kills >= 1 {
            break;
        }
        trials += 1;
        // The first trial's kill may land during creation and the v1/v2 migrations.
        let delay_ms = if trial == 0 {
            5 + splitmix(&mut rng) % 40
        } else {
            60 + splitmix(&mut rng) % 400
        };
        let mut child = Command::new(helper)
            .arg(&path)
            .arg(format!("t{trial}"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn helper");
        std::thread::sleep(Duration::from_millis(delay_ms));
        child.kill().expect("SIGKILL");
        let status = child.wait().expect("wait");
        let mut out = String::new();
        child
            .stdout
            .take()
            .expect("stdout")
            .read_to_string(&mut out)
            .expect("read stdout");
        let mut err = String::new();
        child
            .stderr
            .take()
            .expect("stderr")
            .read_to_string(&mut err)
            .expect("read stderr");
        assert!(
            !status.success() && err.is_empty(),
            "trial {trial}: the helper must die by the kill, not stop on its own: {status:?} {err}"
        );
        let committed: Vec<&str> = out
            .lines()
            .filter_map(|l| l.strip_prefix("COMMITTED "))
            .collect();
        let last_begin = out
            .lines()
            .rev()
            .find_map(|l| l.strip_prefix("BEGIN "))
            .map(str::to_owned);

        let db = ModelDb::open(&path).expect("database opens after the kill");
        db.integrity_check()
            .expect("integrity_check ok after the kill");
        let stored = check_complete(&db);
        for name in &committed {
            assert!(
                stored.contains(*name),
                "trial {trial}: committed {name} lost"
            );
        }
        for name in &all_reported {
            assert!(stored.contains(name), "trial {trial}: earlier {name} lost");
        }
        if let Some(b) = last_begin {
            if !committed.contains(&b.as_str()) && !stored.contains(&b) {
                mid_write_kills += 1; // killed inside the transaction; it was rolled back
            }
        }
        reported_total += committed.len();
        all_reported.extend(committed.iter().map(|s| s.to_string()));
        eprintln!(
            "trial {trial}: killed after {delay_ms} ms, {} committed this run, {} objects stored",
            committed.len(),
            stored.len()
        );
    }
    eprintln!(
        "{reported_total} committed objects over {trials} kills, {mid_write_kills} kills inside a transaction"
    );
    assert!(
        reported_total >= trials,
        "helper committed too little to test anything: {reported_total}"
    );
    assert!(
        mid_write_kills >= 1,
        "no kill landed inside a transaction in {trials} trials; the test proved nothing"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
