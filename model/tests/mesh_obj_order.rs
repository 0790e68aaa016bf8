//! OBJ vertex order. tobj numbers an object's vertices by first use in its faces and drops
//! unused ones; data indexed by the file's vertices (the frames of a mesh sequence) needs the
//! file's own order, which `trj::mesh::load_in_file_order` and `trj sequence` keep.

use std::path::{Path, PathBuf};

use glam::DVec3;
use trj::motion::{Motion, Skeleton};
use trj::synth::Sequence;

/// Faces that do not use the vertices in order: the first face starts at vertex 3, vertex 5
/// is listed early but only used by the last face (in a second object, by a relative
/// index), and vertex 6 is used by none.
const FACES: &str = "o first\nf 3 1 2\nf 2 4 3\no second\nf -2 1 2\n";

fn positions(t: f64) -> Vec<DVec3> {
    [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.25],
        [0.5, 0.5, 1.0],
        [9.0, 9.0, 9.0],
    ]
    .iter()
    .map(|p| DVec3::from_array(*p) + DVec3::new(0.5, 0.125, -0.25) * t)
    .collect()
}

fn obj(positions: &[DVec3]) -> String {
    let mut text: String = positions
        .iter()
        .map(|p| format!("v {} {} {}\n", p.x, p.y, p.z))
        .collect();
    text.push_str(FACES);
    text
}

/// The faces as 0-based indices into the `v` lines.
const TRIANGLES: [[u32; 3]; 3] = [[2, 0, 1], [1, 3, 2], [4, 0, 1]];

#[test]
fn file_order_keeps_every_vertex_where_the_file_lists_it() {
    let file = positions(0.0);
    let text = obj(&file);
    let kept = trj::mesh::load_obj_bytes_in_file_order(text.as_bytes()).unwrap();
    assert_eq!(kept.mesh.positions, file);
    assert_eq!(kept.mesh.triangles, TRIANGLES);
    let names: Vec<&str> = kept.parts.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["first", "second"]);

    // The mesh import renumbers by first use per object (vertices 1 and 2 twice, the unused
    // one dropped), and its triangles still have the file's corners.
    let first_use = trj::mesh::load_obj_bytes(text.as_bytes()).unwrap().mesh;
    assert_eq!(first_use.positions.len(), 7);
    assert_eq!(first_use.triangles.len(), 3);
    for (t, f) in first_use.triangles.iter().zip(TRIANGLES) {
        for k in 0..3 {
            assert_eq!(
                first_use.positions[t[k] as usize], file[f[k] as usize],
                "corner {k} of {t:?}"
            );
        }
    }

    // A weight divides the position, as tobj reads it; a malformed vertex is refused with
    // its line.
    let weighted = text.replacen("v 1 0 0\n", "v 2 0 0 2\n", 1);
    let back = trj::mesh::load_obj_bytes_in_file_order(weighted.as_bytes()).unwrap();
    assert_eq!(back.mesh.positions, file);
    let broken = text.replacen("v 1 0 0\n", "v 1 zero 0\n", 1);
    let err = trj::mesh::load_obj_bytes_in_file_order(broken.as_bytes())
        .unwrap_err()
        .to_string();
    assert!(err.contains("line 2"), "{err}");
    // A face naming a vertex the file does not have is still an error.
    let dangling = format!("{text}f 1 2 7\n");
    assert!(trj::mesh::load_obj_bytes_in_file_order(dangling.as_bytes()).is_err());
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trj_obj_order_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn close(a: DVec3, b: DVec3) -> bool {
    a.distance(b) < 1e-5
}

#[test]
fn trj_sequence_keeps_the_files_vertex_order() {
    let dir = temp_dir("sequence");
    let frames_dir = dir.join("frames");
    std::fs::create_dir_all(&frames_dir).unwrap();
    std::fs::write(dir.join("rest.obj"), obj(&positions(0.0))).unwrap();
    let frames = 4;
    for t in 0..frames {
        std::fs::write(
            frames_dir.join(format!("f{t}.obj")),
            obj(&positions(t as f64)),
        )
        .unwrap();
    }
    let motion = Motion::rest(Skeleton::canonical(), 30.0, frames).unwrap();
    std::fs::write(
        dir.join("motion.bvh"),
        trj::motion::export::to_bvh_string(&motion),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_trj"))
        .arg("sequence")
        .arg("--rest")
        .arg(dir.join("rest.obj"))
        .arg("--frames")
        .arg(&frames_dir)
        .arg("--motion")
        .arg(dir.join("motion.bvh"))
        .arg("--out")
        .arg(dir.join("made.safetensors"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let seq = Sequence::load(Path::new(&dir.join("made.safetensors"))).unwrap();
    let rest: Vec<DVec3> = seq
        .rest_positions
        .iter()
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect();
    assert_eq!(rest, positions(0.0), "rest vertices in the file's order");
    assert_eq!(seq.faces, TRIANGLES);
    assert_eq!(seq.frames(), frames);
    for t in 0..frames {
        let world = seq.world_positions(t);
        let file = positions(t as f64);
        assert_eq!(world.len(), file.len());
        for (v, (a, b)) in world.iter().zip(&file).enumerate() {
            assert!(
                close(*a, *b),
                "frame {t} vertex {v}: {a} against the file's {b}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}
