//! Importing avatars (.glb, .gltf, .obj) and clips (.bvh) while the app runs: each file is
//! read and checked on its own thread (a large or broken file never stalls the frame), then
//! the result joins the scene. Every failure becomes a line in the panel, never a panic.

use bevy::asset::RenderAssetUsages;
use bevy::asset::io::{AssetSource, AssetSourceBuilder};
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use bevy::window::FileDragAndDrop;
use bevy_trj::MotionClip;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::Instant;

/// Name of the asset source that reads any file by its absolute path.
pub const FILE_SOURCE: &str = "file";

/// Faces above which an avatar is refused. Above the plugin's face budget (5,000) the
/// networks run on a proxy, so inference cost stays flat, but welding, decimating and
/// binding still grow with the surface, and a million-face mesh would keep a worker busy
/// for a long while.
pub const MAX_FACES: usize = 100_000;

/// Files bigger than this are refused before reading.
const MAX_FILE_BYTES: u64 = 256 << 20;

/// Registers the asset source for files outside the assets folder (call before the
/// `AssetPlugin` is added).
pub fn register_file_source(app: &mut App) {
    app.register_asset_source(
        FILE_SOURCE,
        AssetSourceBuilder::new(AssetSource::get_default_reader("/".to_string())),
    );
}

/// The asset path of a file in the [`FILE_SOURCE`] source.
pub fn file_asset_path(path: &Path) -> String {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let text = absolute.to_string_lossy().replace('\\', "/");
    format!("{FILE_SOURCE}://{}", text.trim_start_matches('/'))
}

/// Triangles with texture coordinates (V flipped to the top-left origin of images).
pub type ObjMesh = trj::mesh::RenderBuffer;

/// The Bevy mesh of an OBJ (main-world data kept: the animator reads and rewrites it).
pub fn obj_to_mesh(obj: &ObjMesh) -> Mesh {
    let mut mesh = Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    )
    .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, obj.positions.clone())
    .with_inserted_indices(Indices::U32(obj.indices.clone()));
    if let Some(uvs) = &obj.uvs {
        mesh.insert_attribute(Mesh::ATTRIBUTE_UV_0, uvs.clone());
    }
    match &obj.normals {
        Some(n) => mesh.insert_attribute(Mesh::ATTRIBUTE_NORMAL, n.clone()),
        None => mesh.compute_smooth_normals(),
    }
    mesh
}

/// What kind of avatar file it was.
#[derive(Debug, Clone)]
pub enum AvatarKind {
    /// glTF or GLB: loaded as a scene by Bevy.
    Gltf,
    /// OBJ: built into a mesh here.
    Obj(Box<ObjMesh>),
}

/// An avatar file that passed the checks.
#[derive(Debug, Clone)]
pub struct AvatarFile {
    /// The file.
    pub path: PathBuf,
    /// Faces the model will see.
    pub faces: usize,
    /// Lower corner of the bounding box, file units.
    pub min: Vec3,
    /// Upper corner of the bounding box, file units.
    pub max: Vec3,
    /// The data.
    pub kind: AvatarKind,
}

/// A finished import.
pub enum Imported {
    /// A new character.
    Avatar(AvatarFile),
    /// A new clip.
    Clip {
        /// The clip.
        clip: MotionClip,
        /// Its file name.
        name: String,
    },
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default()
}

/// Reads and checks any supported file (the work of an import thread).
pub fn read_file(path: &Path) -> Result<Imported, String> {
    let name = file_name(path);
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot open {name}: {e}"))?;
    if !meta.is_file() {
        return Err(format!("{name} is not a file"));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(format!(
            "{name} is {} MiB; the demo reads files up to {} MiB",
            meta.len() >> 20,
            MAX_FILE_BYTES >> 20
        ));
    }
    match extension(path).as_str() {
        "bvh" => read_clip(path, &name),
        "glb" | "gltf" | "obj" => read_avatar(path, &name).map(Imported::Avatar),
        other => Err(format!(
            "{name}: .{other} files are neither avatars (.glb, .gltf, .obj) nor clips (.bvh)"
        )),
    }
}

fn read_clip(path: &Path, name: &str) -> Result<Imported, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {name}: {e}"))?;
    let text = String::from_utf8(bytes).map_err(|_| format!("{name} is not text, so not a BVH"))?;
    let clip = MotionClip::from_bvh(&text, name).map_err(|e| e.to_string())?;
    Ok(Imported::Clip {
        clip,
        name: name.to_string(),
    })
}

fn read_avatar(path: &Path, name: &str) -> Result<AvatarFile, String> {
    let imported = trj::mesh::load(path).map_err(|e| format!("cannot use {name}: {e}"))?;
    let faces = imported.mesh.triangles.len();
    if faces > MAX_FACES {
        return Err(format!(
            "{name} has {faces} faces; the demo animates avatars of up to {MAX_FACES} \
             (inference time grows with faces). Decimate it first, e.g. \
             `trj simplify --input {name} --out small.obj --faces 20000`"
        ));
    }
    let (lo, hi) = imported
        .mesh
        .bounds()
        .ok_or_else(|| format!("{name} has no vertices"))?;
    let kind = if extension(path) == "obj" {
        AvatarKind::Obj(Box::new(read_obj(path, name)?))
    } else {
        AvatarKind::Gltf
    };
    Ok(AvatarFile {
        path: path.to_path_buf(),
        faces,
        min: Vec3::new(lo.x as f32, lo.y as f32, lo.z as f32),
        max: Vec3::new(hi.x as f32, hi.y as f32, hi.z as f32),
        kind,
    })
}

/// The OBJ with one vertex per position/UV/normal combination, as a renderer needs it.
fn read_obj(path: &Path, name: &str) -> Result<ObjMesh, String> {
    let options = trj::mesh::RenderOptions {
        flip_v: true,
        part: None,
    };
    trj::mesh::load_obj_render(path, &options).map_err(|e| format!("cannot read {name}: {e}"))
}

/// Who asked for an import, which decides what happens to the result.
#[derive(Debug, Clone)]
pub enum Origin {
    /// One of the characters that ship with the demo.
    Shipped(crate::scene::ShippedAvatar),
    /// The user (drop, dialog, path field or command line).
    User,
}

/// An import in progress.
pub struct ImportJob {
    /// The file.
    pub path: PathBuf,
    /// Who asked.
    pub origin: Origin,
    /// When it started.
    pub started: Instant,
    /// Order of the request: characters stand in the row in this order.
    pub order: usize,
    thread: Option<JoinHandle<Result<Imported, String>>>,
}

/// A line of the import log.
#[derive(Debug, Clone)]
pub struct LogLine {
    /// What happened.
    pub text: String,
    /// Whether it is a failure.
    pub error: bool,
    /// Whether the user dismissed it from the top of the panel.
    pub dismissed: bool,
}

/// Imports in progress and what became of the finished ones.
#[derive(Resource, Default)]
pub struct Imports {
    /// Running.
    pub jobs: Vec<ImportJob>,
    /// Finished, newest last.
    pub log: Vec<LogLine>,
    /// Requests so far.
    requested: usize,
}

impl Imports {
    /// Starts reading `path` on its own thread.
    pub fn start(&mut self, path: PathBuf, origin: Origin) {
        let thread_path = path.clone();
        let thread = std::thread::Builder::new()
            .name(format!("import {}", file_name(&path)))
            .spawn(move || read_file(&thread_path));
        match thread {
            Ok(thread) => {
                self.requested += 1;
                self.jobs.push(ImportJob {
                    path,
                    origin,
                    started: Instant::now(),
                    order: self.requested,
                    thread: Some(thread),
                });
            }
            Err(e) => self.error(format!("cannot start importing {}: {e}", file_name(&path))),
        }
    }

    /// Adds a failure to the log.
    pub fn error(&mut self, text: String) {
        warn!("{text}");
        self.log.push(LogLine {
            text,
            error: true,
            dismissed: false,
        });
    }

    /// Adds a success to the log.
    pub fn info(&mut self, text: String) {
        info!("{text}");
        self.log.push(LogLine {
            text,
            error: false,
            dismissed: false,
        });
    }

    /// Whether nothing is being read.
    pub fn idle(&self) -> bool {
        self.jobs.is_empty()
    }
}

/// A finished import for the scene to take in.
#[derive(Message)]
pub struct ImportFinished {
    /// Order of the request.
    pub order: usize,
    /// Who asked.
    pub origin: Origin,
    /// What was read.
    pub imported: Imported,
}

/// Asks for a file to be imported (from the panel or the command line).
#[derive(Message, Clone, Debug)]
pub struct ImportRequest(pub PathBuf);

/// Starts an import for every request and every file dropped on the window.
pub fn start_imports(
    mut requests: MessageReader<ImportRequest>,
    mut drops: MessageReader<FileDragAndDrop>,
    mut imports: ResMut<Imports>,
) {
    for ImportRequest(path) in requests.read() {
        imports.start(path.clone(), Origin::User);
    }
    for drop in drops.read() {
        if let FileDragAndDrop::DroppedFile { path_buf, .. } = drop {
            imports.start(path_buf.clone(), Origin::User);
        }
    }
}

/// Takes back the imports whose thread has finished.
pub fn finish_imports(mut imports: ResMut<Imports>, mut finished: MessageWriter<ImportFinished>) {
    let mut i = 0;
    while i < imports.jobs.len() {
        if !imports.jobs[i]
            .thread
            .as_ref()
            .is_some_and(JoinHandle::is_finished)
        {
            i += 1;
            continue;
        }
        let mut job = imports.jobs.remove(i);
        let name = file_name(&job.path);
        match job.thread.take().map(JoinHandle::join) {
            Some(Ok(Ok(imported))) => {
                finished.write(ImportFinished {
                    order: job.order,
                    origin: job.origin,
                    imported,
                });
            }
            Some(Ok(Err(reason))) => imports.error(reason),
            Some(Err(_)) | None => {
                imports.error(format!("importing {name} crashed; the file was skipped"))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str, bytes: &[u8]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("trj-demo-import-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    fn error_of(path: &Path) -> String {
        match read_file(path) {
            Err(e) => e,
            Ok(_) => panic!("{} was accepted", path.display()),
        }
    }

    #[test]
    fn a_corrupt_glb_is_refused_with_a_message() {
        let e = error_of(&temp("corrupt.glb", b"glTF\x02\x00\x00\x00garbage"));
        assert!(e.contains("corrupt.glb"), "{e}");
    }

    #[test]
    fn a_file_that_is_not_a_mesh_is_refused() {
        let e = error_of(&temp("notes.txt", b"hello"));
        assert!(e.contains("neither avatars"), "{e}");
        let e = error_of(&temp("fake.obj", &[0xff, 0xfe, 0x00, 0x12, 0x80]));
        assert!(e.contains("fake.obj"), "{e}");
    }

    #[test]
    fn a_mesh_with_too_many_faces_is_refused() {
        // 2 * 600 * 500 = 600,000 triangles over a grid.
        let text = trj::mesh::shapes::grid(600, 500, 6.0, 5.0).to_obj();
        let e = error_of(&temp("dense.obj", text.as_bytes()));
        assert!(e.contains("600000 faces"), "{e}");
    }

    #[test]
    fn a_bvh_of_an_unknown_skeleton_is_refused() {
        let bvh = "HIERARCHY\nROOT Thing\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n  JOINT Tentacle\n  {\n    OFFSET 0 1 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 1 0\n    }\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.033333\n0 0 0 0 0 0 0 0 0\n0 0 0 0 0 0 0 0 0\n";
        let e = error_of(&temp("alien.bvh", bvh.as_bytes()));
        assert!(e.contains("alien.bvh"), "{e}");
    }

    #[test]
    fn the_shipped_avatars_pass() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/avatars");
        for file in crate::scene::SHIPPED_AVATARS.iter().map(|a| a.file) {
            let path = dir.join(file.trim_start_matches("avatars/"));
            match read_file(&path) {
                // CesiumMan ships unchanged with 4,672 faces; the rest are decimated to 3,000.
                Ok(Imported::Avatar(a)) => assert!(a.faces <= 5_000, "{file}: {} faces", a.faces),
                Ok(_) => panic!("{file} read as a clip"),
                Err(e) => panic!("{e}"),
            }
        }
    }
}
