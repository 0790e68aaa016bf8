//! Helpers shared by the `motion_*` integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// The shared data folder (see [`trj::learn::data::shared_data_dir`]) when it holds the mocap clips;
/// `None` (with a printed reason) otherwise, so callers can skip.
pub fn shared_data() -> Option<PathBuf> {
    let dir = trj::learn::data::shared_data_dir().filter(|d| d.join("mocap").is_dir());
    if dir.is_none() {
        eprintln!("SKIPPED: shared mocap data not found (set TRJ_SHARED_DATA to run this test)");
    }
    dir
}

/// Every BVH file under `shared/data/mocap`, sorted.
pub fn mocap_files(data: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![data.join("mocap")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("list mocap folder") {
            let p = e.expect("dir entry").path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Known header quirks: the salsa clip's Frame Time says 120 fps but it is 60 fps.
pub fn source_fps_override(file_name: &str) -> Option<f64> {
    (file_name == "cmu_salsa_aclstm10_daz.bvh").then_some(60.0)
}

/// Angle between two vectors, degrees.
pub fn angle_deg(a: glam::DVec3, b: glam::DVec3) -> f64 {
    let c = a.normalize().dot(b.normalize()).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}
