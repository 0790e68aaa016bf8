//! glTF 2.0 / GLB import through the `gltf` crate.
//!
//! Every triangle primitive of every mesh in the default scene is taken with its node's
//! world transform. Skinned meshes are posed by their skin at the rest transforms of the
//! joints (what a viewer shows before any animation plays). The rig is kept aside in
//! [`ImportedSkin`] (the first skin only) for ground-truth generation; the method ignores it.
//! What it takes to pose the same vertices at other node transforms (an animation's) is
//! kept in a [`MeshBinding`].

use super::{ImportedMesh, ImportedSkin, MeshError, Part, SkinJoint, TriMesh};
use glam::{DMat4, DVec3};
use gltf::mesh::Mode;
use std::path::Path;

pub(super) fn load_gltf_bytes(
    bytes: &[u8],
    base: Option<&Path>,
) -> Result<ImportedMesh, MeshError> {
    guarded(|| load_unguarded(bytes, base).map(|l| l.imported))
}

/// Runs `f`, turning a panic inside the gltf crate into an error.
pub(crate) fn guarded<T>(f: impl FnOnce() -> Result<T, MeshError>) -> Result<T, MeshError> {
    // The gltf crate validates the JSON but a hostile file can still reach arithmetic that
    // panics deep inside it; turn any such panic into an error rather than take down the app.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|_| {
        Err(MeshError::Gltf(
            "the glTF parser failed on this file (internal panic caught)".into(),
        ))
    })
}

/// A glTF file as imported, with its parsed document and buffers for code that reads more
/// of it (animations).
pub(crate) struct Loaded {
    /// The parsed JSON.
    pub document: gltf::Document,
    /// The buffers' bytes.
    pub buffers: Vec<gltf::buffer::Data>,
    /// The mesh and skin as [`super::load`] gives them.
    pub imported: ImportedMesh,
    /// How every imported vertex follows the nodes.
    pub binding: MeshBinding,
    /// The glTF index of the skin [`ImportedMesh::skin`] was read from.
    pub skin_index: Option<usize>,
}

/// How each vertex of an imported glTF mesh follows the file's nodes: what it takes to pose
/// the same vertices, in the same order, at other node transforms (an animation's frames).
#[derive(Debug, Clone)]
pub struct MeshBinding {
    vertices: Vec<VertexBinding>,
    /// Per glTF skin index: its joints' nodes and inverse bind matrices (empty for a skin no
    /// imported vertex uses).
    skins: Vec<SkinBinding>,
}

#[derive(Debug, Clone, Default)]
struct SkinBinding {
    nodes: Vec<usize>,
    inverse_bind: Vec<DMat4>,
}

#[derive(Debug, Clone, Copy)]
enum VertexBinding {
    /// Moves rigidly with a node.
    Node { node: usize, local: DVec3 },
    /// Linear blend skinning by up to four joints of a skin.
    Skin {
        skin: usize,
        /// The mesh's node, which carries the vertices the file leaves unweighted.
        node: usize,
        local: DVec3,
        joints: [u16; 4],
        weights: [f32; 4],
    },
}

impl MeshBinding {
    /// Number of vertices (those of [`ImportedMesh::mesh`], in its order).
    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Whether there is no vertex.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    /// The vertices posed at the node world transforms `globals` (one per node of the file,
    /// indexed by node): skinned vertices by linear blend skinning with the file's inverse
    /// bind matrices, the others by their node's transform, in the file's frame. At the
    /// nodes' own transforms this is [`ImportedMesh::mesh`]'s positions.
    pub fn pose(&self, globals: &[DMat4]) -> Vec<DVec3> {
        let global = |n: usize| globals.get(n).copied().unwrap_or(DMat4::IDENTITY);
        let joint_mats: Vec<Vec<DMat4>> = self
            .skins
            .iter()
            .map(|s| {
                s.nodes
                    .iter()
                    .zip(s.inverse_bind.iter())
                    .map(|(&n, ibm)| global(n) * *ibm)
                    .collect()
            })
            .collect();
        self.vertices
            .iter()
            .map(|v| match *v {
                VertexBinding::Node { node, local } => global(node).transform_point3(local),
                VertexBinding::Skin {
                    skin,
                    node,
                    local,
                    joints,
                    weights,
                } => {
                    let mats = &joint_mats[skin];
                    let mut m = DMat4::ZERO;
                    let mut total = 0.0;
                    for k in 0..4 {
                        m += mats[joints[k] as usize] * weights[k] as f64;
                        total += weights[k] as f64;
                    }
                    if total > 1e-8 {
                        (m * (1.0 / total)).transform_point3(local)
                    } else {
                        global(node).transform_point3(local)
                    }
                }
            })
            .collect()
    }
}

/// Parses a glTF/GLB and reads its buffers, with every view and accessor checked.
pub(crate) fn parse(
    bytes: &[u8],
    base: Option<&Path>,
) -> Result<(gltf::Document, Vec<gltf::buffer::Data>), MeshError> {
    let gltf::Gltf { document, blob } = open(bytes)?;
    check_node_trees(&document)?;
    check_sizes(&document, blob.as_ref().map(|b| b.len()))?;
    let buffers = gltf::import_buffers(&document, base, blob).map_err(|e| match e {
        gltf::Error::BufferLength {
            buffer,
            expected,
            actual,
        } => MeshError::Truncated {
            what: format!("buffer {buffer}"),
            claimed: expected as u64,
            available: actual as u64,
        },
        other => MeshError::Gltf(other.to_string()),
    })?;
    check_views(&document, &buffers)?;
    check_types(&document)?;
    Ok((document, buffers))
}

/// The glTF parser's reading of `bytes`, with what it gets wrong put right: a file that is
/// not glTF at all (a web page saved under a `.glb` name) is said to be so, not reported as
/// a JSON syntax error, and a scene without `nodes` (an empty scene, which the glTF spec
/// allows and the parser does not) is read as empty.
fn open(bytes: &[u8]) -> Result<gltf::Gltf, MeshError> {
    check_positions(bytes)?;
    let error = match gltf::Gltf::from_slice(bytes) {
        Ok(gltf) => return Ok(gltf),
        Err(e) => e,
    };
    let text = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes);
    let is_glb = bytes.starts_with(b"glTF");
    if !is_glb && text.trim_ascii_start().first() != Some(&b'{') {
        let start: String = String::from_utf8_lossy(&bytes[..bytes.len().min(40)])
            .chars()
            .map(|c| if c.is_control() { ' ' } else { c })
            .collect();
        return Err(MeshError::NotGltf {
            start: start.trim().to_owned(),
        });
    }
    let (json, blob) = if is_glb {
        let glb =
            gltf::binary::Glb::from_slice(bytes).map_err(|e| MeshError::Gltf(e.to_string()))?;
        (glb.json.into_owned(), glb.bin.map(|b| b.into_owned()))
    } else {
        (text.to_vec(), None)
    };
    let Ok(mut value) = serde_json::from_slice::<serde_json::Value>(&json) else {
        return Err(MeshError::Gltf(error.to_string()));
    };
    let mut mended = false;
    for scene in value
        .get_mut("scenes")
        .and_then(|s| s.as_array_mut())
        .into_iter()
        .flatten()
        .filter_map(|s| s.as_object_mut())
    {
        if !scene.contains_key("nodes") {
            scene.insert("nodes".into(), serde_json::Value::Array(Vec::new()));
            mended = true;
        }
    }
    if !mended {
        return Err(MeshError::Gltf(error.to_string()));
    }
    let root: gltf::json::Root =
        serde_json::from_value(value).map_err(|e| MeshError::Gltf(e.to_string()))?;
    let document = gltf::Document::from_json(root).map_err(|e| MeshError::Gltf(e.to_string()))?;
    Ok(gltf::Gltf { document, blob })
}

/// Refuses a primitive whose `POSITION` names an accessor the file does not have. The glTF
/// parser reads that accessor before it checks the index, and panics on one past the end (a
/// panic [`guarded`] would catch, but not in a game built with `panic = "abort"`; found by
/// the `gltf_clip` fuzz target). Files whose JSON does not parse are left to the parser's
/// own message.
fn check_positions(bytes: &[u8]) -> Result<(), MeshError> {
    let json = match gltf::binary::Glb::from_slice(bytes) {
        Ok(glb) => glb.json,
        Err(_) => std::borrow::Cow::Borrowed(bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes)),
    };
    // The parser skips unknown fields without checking their text is UTF-8, so read the
    // text as it would (a broken character in an unknown key must not hide the check).
    let parsed = serde_json::from_slice::<serde_json::Value>(&json)
        .or_else(|_| serde_json::from_str(&String::from_utf8_lossy(&json)));
    let Ok(root) = parsed else {
        return Ok(());
    };
    let list =
        |v: Option<&serde_json::Value>| v.and_then(|v| v.as_array()).cloned().unwrap_or_default();
    let accessors = list(root.get("accessors")).len();
    for (m, mesh) in list(root.get("meshes")).iter().enumerate() {
        for (p, primitive) in list(mesh.get("primitives")).iter().enumerate() {
            let Some(position) = primitive.get("attributes").and_then(|a| a.get("POSITION")) else {
                continue;
            };
            if !position.as_u64().is_some_and(|i| (i as usize) < accessors) {
                return Err(MeshError::Gltf(format!(
                    "mesh {m}, primitive {p}: its POSITION names accessor {position}, and the \
                     file has {accessors} accessors"
                )));
            }
        }
    }
    Ok(())
}

/// Imports a glTF/GLB from memory, keeping the document, the buffers and the binding.
/// Unguarded: call it through [`guarded`].
pub(crate) fn load_unguarded(bytes: &[u8], base: Option<&Path>) -> Result<Loaded, MeshError> {
    let (document, buffers) = parse(bytes, base)?;
    let (imported, binding, skin_index) = import(&document, &buffers)?;
    Ok(Loaded {
        document,
        buffers,
        imported,
        binding,
        skin_index,
    })
}

fn import(
    document: &gltf::Document,
    buffers: &[gltf::buffer::Data],
) -> Result<(ImportedMesh, MeshBinding, Option<usize>), MeshError> {
    let globals = node_globals(document);
    let mut bindings: Vec<VertexBinding> = Vec::new();
    let mut skin_bindings: Vec<SkinBinding> =
        vec![SkinBinding::default(); document.skins().count()];
    let mut mesh = TriMesh::default();
    let mut warnings = Vec::new();
    let mut ignored = 0usize;
    let mut parts = Vec::new();
    // The first skin met, and per vertex its weights (empty where another skin or none).
    let mut skin_data: Option<(Vec<usize>, ImportedSkin, usize)> = None;
    let mut influences: Vec<Vec<(u16, f64)>> = Vec::new();
    let roots: Vec<gltf::Node> = match document
        .default_scene()
        .or_else(|| document.scenes().next())
    {
        Some(scene) => scene.nodes().collect(),
        None => {
            let has_parent = has_parent(document);
            document
                .nodes()
                .filter(|n| !has_parent[n.index()])
                .collect()
        }
    };
    let mut stack = roots;
    while let Some(node) = stack.pop() {
        stack.extend(node.children());
        let Some(gmesh) = node.mesh() else { continue };
        let first = mesh.triangles.len();
        for primitive in gmesh.primitives() {
            let mode = primitive.mode();
            if !matches!(
                mode,
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
            ) {
                ignored += 1;
                continue;
            }
            let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let Some(positions) = reader.read_positions() else {
                warnings.push(format!(
                    "mesh {:?}: a primitive without positions was skipped",
                    gmesh.name()
                ));
                continue;
            };
            let local: Vec<DVec3> = positions.map(|p| DVec3::from(p.map(f64::from))).collect();
            let skinned = match (node.skin(), reader.read_joints(0), reader.read_weights(0)) {
                (Some(skin), Some(joints), Some(weights)) => {
                    let skin_reader = skin.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
                    let inverse_bind: Vec<DMat4> = match skin_reader.read_inverse_bind_matrices() {
                        Some(m) => m.map(mat4).collect(),
                        None => vec![DMat4::IDENTITY; skin.joints().count()],
                    };
                    let inverse_bind: Vec<DMat4> = inverse_bind
                        .iter()
                        .copied()
                        .chain(std::iter::repeat(DMat4::IDENTITY))
                        .take(skin.joints().count())
                        .collect();
                    let joint_mats: Vec<DMat4> = skin
                        .joints()
                        .zip(&inverse_bind)
                        .map(|(j, ibm)| globals[j.index()] * *ibm)
                        .collect();
                    skin_bindings[skin.index()] = SkinBinding {
                        nodes: skin.joints().map(|j| j.index()).collect(),
                        inverse_bind,
                    };
                    let joints: Vec<[u16; 4]> = joints.into_u16().collect();
                    let weights: Vec<[f32; 4]> = weights.into_f32().collect();
                    if joints.len() != local.len() || weights.len() != local.len() {
                        return Err(MeshError::Gltf(format!(
                            "mesh {:?}: skin attributes do not match the vertex count",
                            gmesh.name()
                        )));
                    }
                    let first_skin = skin_data.get_or_insert_with(|| {
                        (
                            skin.joints().map(|j| j.index()).collect(),
                            skin_joints(document, &skin, &globals),
                            skin.index(),
                        )
                    });
                    // Exporters give each mesh of a character its own skin over the same
                    // joints (Blender: one per mesh): such weights are kept, renumbered to
                    // the first skin's joints. A skin over other joints cannot share them.
                    let renumber: Option<Vec<u16>> = skin
                        .joints()
                        .map(|j| {
                            first_skin
                                .0
                                .iter()
                                .position(|&n| n == j.index())
                                .map(|k| k as u16)
                        })
                        .collect();
                    let keep_weights = renumber.is_some();
                    if !keep_weights {
                        warnings.push(format!(
                            "mesh {:?} uses a second skin over other joints; only the first \
                             skin's weights are kept",
                            gmesh.name()
                        ));
                    }
                    let renumber = renumber.unwrap_or_default();
                    let mut out = Vec::with_capacity(local.len());
                    for ((p, j), w) in local.iter().zip(&joints).zip(&weights) {
                        let mut m = DMat4::ZERO;
                        let mut total = 0.0;
                        for k in 0..4 {
                            let Some(jm) = joint_mats.get(j[k] as usize) else {
                                return Err(MeshError::Gltf(format!(
                                    "mesh {:?}: vertex refers to joint {} of a {}-joint skin",
                                    gmesh.name(),
                                    j[k],
                                    joint_mats.len()
                                )));
                            };
                            m += *jm * w[k] as f64;
                            total += w[k] as f64;
                        }
                        let mut inf: Vec<(u16, f64)> = Vec::new();
                        if keep_weights && total > 1e-8 {
                            for k in 0..4 {
                                if w[k] > 0.0 {
                                    let jk = renumber[j[k] as usize];
                                    match inf.iter_mut().find(|(n, _)| *n == jk) {
                                        Some(e) => e.1 += w[k] as f64 / total,
                                        None => inf.push((jk, w[k] as f64 / total)),
                                    }
                                }
                            }
                        }
                        influences.push(inf);
                        bindings.push(VertexBinding::Skin {
                            skin: skin.index(),
                            node: node.index(),
                            local: *p,
                            joints: *j,
                            weights: *w,
                        });
                        // Unweighted vertices, which no joint moves, stay with the mesh's
                        // node, as a viewer with no skinning shows them; the file's own
                        // coordinates would put them at the node's origin at its scale.
                        out.push(if total > 1e-8 {
                            (m * (1.0 / total)).transform_point3(*p)
                        } else {
                            globals[node.index()].transform_point3(*p)
                        });
                    }
                    Some(out)
                }
                _ => None,
            };
            let world: Vec<DVec3> = match skinned {
                Some(p) => p,
                None => {
                    influences.resize(mesh.positions.len() + local.len(), Vec::new());
                    bindings.extend(local.iter().map(|&p| VertexBinding::Node {
                        node: node.index(),
                        local: p,
                    }));
                    local
                        .iter()
                        .map(|&p| globals[node.index()].transform_point3(p))
                        .collect()
                }
            };
            let count = world.len();
            let indices: Vec<u32> = match reader.read_indices() {
                Some(ix) => ix.into_u32().collect(),
                None => (0..count as u32).collect(),
            };
            let base = mesh.positions.len() as u32;
            let flip = globals[node.index()].determinant() < 0.0 && node.skin().is_none();
            for (k, tri) in triangles(mode, &indices).into_iter().enumerate() {
                if let Some(&bad) = tri.iter().find(|&&i| i as usize >= count) {
                    return Err(MeshError::IndexOutOfRange {
                        triangle: mesh.triangles.len() + k,
                        index: bad.into(),
                        count,
                    });
                }
                let [a, b, c] = tri.map(|i| base + i);
                // A mirroring transform turns the winding inside out; undo it.
                mesh.triangles
                    .push(if flip { [a, c, b] } else { [a, b, c] });
            }
            mesh.positions.extend(world);
        }
        let name = gmesh.name().or(node.name()).unwrap_or_default().to_string();
        parts.push(Part {
            name,
            triangles: first..mesh.triangles.len(),
        });
    }
    if ignored > 0 {
        warnings.push(format!("ignored {ignored} point or line primitives"));
    }
    let what = (ignored > 0).then(|| format!("{ignored} point or line primitives"));
    let mut imported = ImportedMesh::finish(mesh, parts, warnings, what)?;
    let skin_index = skin_data.as_ref().map(|s| s.2);
    imported.skin = skin_data.map(|(_, mut skin, _)| {
        skin.influences = influences;
        skin
    });
    let binding = MeshBinding {
        vertices: bindings,
        skins: skin_bindings,
    };
    Ok((imported, binding, skin_index))
}

/// The joints of a skin: names, parents within the skin, rest positions.
fn skin_joints(document: &gltf::Document, skin: &gltf::Skin, globals: &[DMat4]) -> ImportedSkin {
    let mut node_parent = vec![None; document.nodes().count()];
    for node in document.nodes() {
        for child in node.children() {
            node_parent[child.index()] = Some(node.index());
        }
    }
    let nodes: Vec<usize> = skin.joints().map(|j| j.index()).collect();
    let joints = skin
        .joints()
        .map(|j| {
            // The nearest ancestor node that is itself a joint of this skin.
            let mut up = node_parent[j.index()];
            let parent = loop {
                match up {
                    None => break None,
                    Some(p) => match nodes.iter().position(|&n| n == p) {
                        Some(k) => break Some(k),
                        None => up = node_parent[p],
                    },
                }
            };
            SkinJoint {
                name: j.name().unwrap_or_default().to_string(),
                parent,
                position: globals[j.index()].w_axis.truncate(),
            }
        })
        .collect();
    ImportedSkin {
        joints,
        influences: Vec::new(),
    }
}

pub(crate) fn mat4(m: [[f32; 4]; 4]) -> DMat4 {
    DMat4::from_cols_array_2d(&m.map(|c| c.map(f64::from)))
}

fn has_parent(document: &gltf::Document) -> Vec<bool> {
    let mut parent = vec![false; document.nodes().count()];
    for node in document.nodes() {
        for child in node.children() {
            parent[child.index()] = true;
        }
    }
    parent
}

/// World transform of every node at its rest (file) transform.
pub(crate) fn node_globals(document: &gltf::Document) -> Vec<DMat4> {
    let locals: Vec<DMat4> = document
        .nodes()
        .map(|n| mat4(n.transform().matrix()))
        .collect();
    node_globals_with(document, &locals)
}

/// World transform of every node when node `i` has the local transform `locals[i]`.
pub(crate) fn node_globals_with(document: &gltf::Document, locals: &[DMat4]) -> Vec<DMat4> {
    let has_parent = has_parent(document);
    let mut global: Vec<Option<DMat4>> = vec![None; has_parent.len()];
    let mut stack: Vec<(gltf::Node, DMat4)> = document
        .nodes()
        .filter(|n| !has_parent[n.index()])
        .map(|n| (n, DMat4::IDENTITY))
        .collect();
    while let Some((node, parent)) = stack.pop() {
        // A node reached twice (malformed file) keeps its first transform; no endless loop.
        if global[node.index()].is_some() {
            continue;
        }
        let g = parent * locals.get(node.index()).copied().unwrap_or(DMat4::IDENTITY);
        global[node.index()] = Some(g);
        stack.extend(node.children().map(|c| (c, g)));
    }
    global
        .into_iter()
        .map(|g| g.unwrap_or(DMat4::IDENTITY))
        .collect()
}

/// Refuses nodes that do not form trees, as the glTF spec requires them to: a node that is
/// the child of two parents (or of itself), or a loop of parents. The parser does not check
/// this, and every walk over the nodes would go round a loop for ever (found by the
/// `gltf_parse` fuzz target: a file whose import never returned).
fn check_node_trees(document: &gltf::Document) -> Result<(), MeshError> {
    let n = document.nodes().count();
    let mut parent: Vec<Option<usize>> = vec![None; n];
    for node in document.nodes() {
        for child in node.children() {
            let c = child.index();
            if c == node.index() || parent[c].replace(node.index()).is_some() {
                return Err(MeshError::Gltf(format!(
                    "node {c} is a child of two nodes, or of itself: the nodes do not form trees"
                )));
            }
        }
    }
    // Up from every node: a node met again on the way up is a loop.
    let (open, done) = (1u8, 2u8);
    let mut state = vec![0u8; n];
    for start in 0..n {
        let mut path = Vec::new();
        let mut at = Some(start);
        while let Some(x) = at {
            if state[x] == done {
                break;
            }
            if state[x] == open {
                return Err(MeshError::Gltf(format!(
                    "node {x} is its own ancestor: the nodes do not form trees"
                )));
            }
            state[x] = open;
            path.push(x);
            at = parent[x];
        }
        for x in path {
            state[x] = done;
        }
    }
    Ok(())
}

/// Rejects byte lengths that the file cannot hold before anything is allocated for them.
fn check_sizes(document: &gltf::Document, blob: Option<usize>) -> Result<(), MeshError> {
    for buffer in document.buffers() {
        if let gltf::buffer::Source::Bin = buffer.source() {
            let available = blob.unwrap_or(0) as u64;
            if buffer.length() as u64 > available {
                return Err(MeshError::Truncated {
                    what: format!("buffer {} (GLB binary chunk)", buffer.index()),
                    claimed: buffer.length() as u64,
                    available,
                });
            }
        }
    }
    Ok(())
}

/// Checks every view and accessor against the data really present, with overflow-safe
/// arithmetic, so the readers below never index out of range.
fn check_views(document: &gltf::Document, buffers: &[gltf::buffer::Data]) -> Result<(), MeshError> {
    for view in document.views() {
        let available = buffers.get(view.buffer().index()).map_or(0, |b| b.len()) as u64;
        let end = (view.offset() as u64).saturating_add(view.length() as u64);
        if end > available {
            return Err(MeshError::Truncated {
                what: format!("buffer view {}", view.index()),
                claimed: end,
                available,
            });
        }
    }
    for accessor in document.accessors() {
        let what = format!("accessor {}", accessor.index());
        if accessor.count() == 0 {
            return Err(MeshError::Gltf(format!("{what} has zero elements")));
        }
        let Some(view) = accessor.view() else {
            continue;
        };
        let element = accessor.size() as u64;
        let stride = view.stride().map_or(element, |s| s as u64);
        let claimed = (accessor.offset() as u64)
            .saturating_add(stride.saturating_mul(accessor.count() as u64 - 1))
            .saturating_add(element);
        if claimed > view.length() as u64 {
            return Err(MeshError::Truncated {
                what,
                claimed,
                available: view.length() as u64,
            });
        }
        if accessor.sparse().is_some() {
            return Err(MeshError::Gltf(format!(
                "{what} is sparse, which is not supported for geometry"
            )));
        }
    }
    Ok(())
}

/// Checks that every accessor the import reads has a type glTF allows for what it holds:
/// the parser's readers take the types on trust and panic on one they do not expect (found
/// by the `gltf_clip` fuzz target: indices of floats).
fn check_types(document: &gltf::Document) -> Result<(), MeshError> {
    use gltf::Semantic;
    use gltf::accessor::{DataType as T, Dimensions as D};
    let refuse = |accessor: &gltf::Accessor, what: &str| {
        Err(MeshError::Gltf(format!(
            "accessor {} holds {what} as {:?} {:?}, which glTF does not allow",
            accessor.index(),
            accessor.dimensions(),
            accessor.data_type()
        )))
    };
    for mesh in document.meshes() {
        for primitive in mesh.primitives() {
            if let Some(a) = primitive.indices()
                && !(a.dimensions() == D::Scalar
                    && matches!(a.data_type(), T::U8 | T::U16 | T::U32))
            {
                return refuse(&a, "indices");
            }
            for (semantic, a) in primitive.attributes() {
                let (d, t) = (a.dimensions(), a.data_type());
                let allowed = match semantic {
                    Semantic::Positions | Semantic::Normals => d == D::Vec3 && t == T::F32,
                    Semantic::Tangents => d == D::Vec4 && t == T::F32,
                    Semantic::Joints(_) => d == D::Vec4 && matches!(t, T::U8 | T::U16),
                    Semantic::Weights(_) => d == D::Vec4 && matches!(t, T::F32 | T::U8 | T::U16),
                    Semantic::TexCoords(_) => d == D::Vec2 && matches!(t, T::F32 | T::U8 | T::U16),
                    Semantic::Colors(_) => {
                        matches!(d, D::Vec3 | D::Vec4) && matches!(t, T::F32 | T::U8 | T::U16)
                    }
                    // `Semantic::Extras`, which exists when a crate beside this one (Bevy's
                    // glTF loader) turns on the gltf crate's `extras` feature.
                    #[allow(unreachable_patterns)]
                    _ => true,
                };
                if !allowed {
                    return refuse(&a, &format!("{semantic:?}"));
                }
            }
        }
    }
    for skin in document.skins() {
        if let Some(a) = skin.inverse_bind_matrices()
            && !(a.dimensions() == D::Mat4 && a.data_type() == T::F32)
        {
            return refuse(&a, "inverse bind matrices");
        }
    }
    Ok(())
}

/// Triangles of a primitive in any of the three triangle modes.
fn triangles(mode: Mode, indices: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::TriangleStrip => (2..indices.len())
            .map(|i| {
                let (a, b, c) = (indices[i - 2], indices[i - 1], indices[i]);
                if i % 2 == 0 { [a, b, c] } else { [b, a, c] }
            })
            .collect(),
        Mode::TriangleFan => (2..indices.len())
            .map(|i| [indices[0], indices[i - 1], indices[i]])
            .collect(),
        _ => indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
    }
}
