//! glTF animations: what a file's clips move, and its nodes sampled at any time.
//!
//! A glTF animation is a set of channels, each driving one property (translation, rotation
//! or scale) of one node through a sampler: key times and values with an interpolation
//! (`LINEAR`, with slerp for rotations; `STEP`; `CUBICSPLINE`, a Hermite spline through the
//! keys with the file's in and out tangents). A node no channel drives keeps its own TRS.
//! Before its first key a channel holds the first value, after its last the last.
//!
//! [`GltfAnimations`] reads a file once (its mesh, first skin and the [`MeshBinding`] that
//! poses the same vertices at other node transforms, as [`super::load`] imports them) and
//! then samples node local transforms, node world transforms and the skin joints' world
//! transforms at any time, at a clip's own keys or at a chosen rate ([`SampleRate`]).
//! Morph-target weight channels are not read.

use std::path::Path;

use glam::{DMat4, DQuat, DVec3, DVec4};

use super::gltf::{self as gltf_import, MeshBinding};
use super::{ImportedMesh, MeshError};
use crate::motion::CANONICAL_FPS;

/// A node's local transform: `translation * rotation * scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trs {
    /// Translation.
    pub translation: DVec3,
    /// Rotation (unit quaternion).
    pub rotation: DQuat,
    /// Scale per axis.
    pub scale: DVec3,
}

impl Trs {
    /// The transform as a matrix.
    pub fn matrix(&self) -> DMat4 {
        DMat4::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }
}

/// How a channel interpolates between its keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Linear (slerp for rotations).
    Linear,
    /// The value of the last key reached.
    Step,
    /// Cubic Hermite spline with the file's tangents.
    CubicSpline,
}

/// The node property a channel drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Property {
    /// Translation.
    Translation,
    /// Rotation.
    Rotation,
    /// Scale.
    Scale,
}

/// Where to sample a clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SampleRate {
    /// At every key time of any of its channels.
    Keys,
    /// At this many frames per second from the clip's first key, its last key included
    /// when it falls on a frame.
    Fps(f64),
}

impl Default for SampleRate {
    /// [`CANONICAL_FPS`].
    fn default() -> Self {
        SampleRate::Fps(CANONICAL_FPS)
    }
}

/// One channel as read from the file.
#[derive(Debug, Clone)]
struct Channel {
    node: usize,
    property: Property,
    interpolation: Interpolation,
    times: Vec<f64>,
    /// One value per key (three, in-tangent, value, out-tangent, for a cubic spline);
    /// vectors in `xyz`, quaternions as `(x, y, z, w)`.
    values: Vec<DVec4>,
}

impl Channel {
    fn value(&self, k: usize) -> DVec4 {
        match self.interpolation {
            Interpolation::CubicSpline => self.values[3 * k + 1],
            _ => self.values[k],
        }
    }

    fn sample(&self, t: f64) -> DVec4 {
        let n = self.times.len();
        if n == 1 || t <= self.times[0] {
            return self.value(0);
        }
        if t >= self.times[n - 1] {
            return self.value(n - 1);
        }
        // times[k] <= t < times[k + 1]
        let k = self.times.partition_point(|&x| x <= t) - 1;
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let dt = t1 - t0;
        let s = if dt > 0.0 { (t - t0) / dt } else { 0.0 };
        match self.interpolation {
            Interpolation::Step => self.value(k),
            Interpolation::Linear => match self.property {
                Property::Rotation => {
                    let a = DQuat::from_vec4(self.value(k)).normalize();
                    let b = DQuat::from_vec4(self.value(k + 1)).normalize();
                    DVec4::from(a.slerp(b, s))
                }
                _ => self.value(k).lerp(self.value(k + 1), s),
            },
            Interpolation::CubicSpline => {
                let v0 = self.values[3 * k + 1];
                let b0 = self.values[3 * k + 2];
                let a1 = self.values[3 * (k + 1)];
                let v1 = self.values[3 * (k + 1) + 1];
                let (s2, s3) = (s * s, s * s * s);
                let v = v0 * (2.0 * s3 - 3.0 * s2 + 1.0)
                    + b0 * (dt * (s3 - 2.0 * s2 + s))
                    + v1 * (-2.0 * s3 + 3.0 * s2)
                    + a1 * (dt * (s3 - s2));
                match self.property {
                    Property::Rotation => v.normalize_or(DVec4::W),
                    _ => v,
                }
            }
        }
    }
}

/// What one animation of a file is and what it moves.
#[derive(Debug, Clone, PartialEq)]
pub struct AnimationInfo {
    /// Its index in the file.
    pub index: usize,
    /// Its name in the file, or `animation<index>` for an unnamed one.
    pub name: String,
    /// Time of its first key, seconds.
    pub start: f64,
    /// Time of its last key, seconds.
    pub end: f64,
    /// Most keys of any of its channels.
    pub keys: usize,
    /// Nodes it drives (translation, rotation or scale), ascending.
    pub nodes: Vec<usize>,
    /// Joints of the first skin it drives directly (indices into
    /// [`ImportedSkin::joints`](super::ImportedSkin)), ascending.
    pub joints: Vec<usize>,
    /// Interpolations its channels use.
    pub interpolations: Vec<Interpolation>,
}

impl AnimationInfo {
    /// Length in seconds, first key to last.
    pub fn duration(&self) -> f64 {
        self.end - self.start
    }
}

/// A glTF file's mesh, skin, node tree and animations, ready to be sampled.
#[derive(Debug, Clone)]
pub struct GltfAnimations {
    /// The mesh and first skin, as [`super::load`] imports them.
    pub imported: ImportedMesh,
    /// How the imported vertices follow the nodes.
    pub binding: MeshBinding,
    document: gltf::Document,
    node_names: Vec<String>,
    node_parent: Vec<Option<usize>>,
    rest: Vec<Trs>,
    /// Node of every joint of the first skin.
    skin_nodes: Vec<usize>,
    infos: Vec<AnimationInfo>,
    channels: Vec<Vec<Channel>>,
}

/// The channels of animation `index` as the file writes them.
fn animation_json(document: &gltf::Document, index: usize) -> &[gltf::json::animation::Channel] {
    document
        .as_json()
        .animations
        .get(index)
        .map_or(&[], |a| a.channels.as_slice())
}

impl GltfAnimations {
    /// Reads a glTF or GLB file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, MeshError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|reason| MeshError::Io {
            path: path.into(),
            reason,
        })?;
        Self::from_bytes(&bytes, path.parent())
    }

    /// Reads a glTF (JSON) or GLB from memory; `base` is the folder external buffers are
    /// read from (`None`: only embedded buffers).
    pub fn from_bytes(bytes: &[u8], base: Option<&Path>) -> Result<Self, MeshError> {
        gltf_import::guarded(|| Self::read(bytes, base))
    }

    fn read(bytes: &[u8], base: Option<&Path>) -> Result<Self, MeshError> {
        let loaded = gltf_import::load_unguarded(bytes, base)?;
        let document = loaded.document;
        let buffers = loaded.buffers;
        let node_count = document.nodes().count();
        let mut node_parent = vec![None; node_count];
        for node in document.nodes() {
            for child in node.children() {
                node_parent[child.index()] = Some(node.index());
            }
        }
        let node_names: Vec<String> = document
            .nodes()
            .map(|n| n.name().unwrap_or_default().to_string())
            .collect();
        let rest: Vec<Trs> = document
            .nodes()
            .map(|n| {
                let (t, r, s) = n.transform().decomposed();
                Trs {
                    translation: DVec3::from(t.map(f64::from)),
                    rotation: DQuat::from_vec4(DVec4::from(r.map(f64::from))).normalize(),
                    scale: DVec3::from(s.map(f64::from)),
                }
            })
            .collect();
        let skin_nodes: Vec<usize> = loaded
            .skin_index
            .and_then(|i| document.skins().nth(i))
            .map(|s| s.joints().map(|j| j.index()).collect())
            .unwrap_or_default();

        let mut infos = Vec::new();
        let mut channels = Vec::new();
        for animation in document.animations() {
            let index = animation.index();
            let name = animation
                .name()
                .filter(|n| !n.is_empty())
                .map_or_else(|| format!("animation{index}"), str::to_string);
            let bad = |what: String| MeshError::Gltf(format!("animation {name:?}: {what}"));
            // The parser does not check a channel's target (its node and its property), and
            // reading an unchecked one panics: check them here (found by the gltf_clip fuzz
            // target).
            for (c, json) in animation_json(&document, index).into_iter().enumerate() {
                if !matches!(json.target.path, gltf::json::validation::Checked::Valid(_)) {
                    return Err(bad(format!(
                        "channel {c} animates a property glTF does not have"
                    )));
                }
                if json.target.node.value() >= node_count {
                    return Err(bad(format!(
                        "channel {c} animates node {}, and the file has {node_count} nodes",
                        json.target.node.value()
                    )));
                }
            }
            let mut list = Vec::new();
            for channel in animation.channels() {
                let target = channel.target();
                let property = match target.property() {
                    gltf::animation::Property::Translation => Property::Translation,
                    gltf::animation::Property::Rotation => Property::Rotation,
                    gltf::animation::Property::Scale => Property::Scale,
                    gltf::animation::Property::MorphTargetWeights => continue,
                };
                let interpolation = match channel.sampler().interpolation() {
                    gltf::animation::Interpolation::Linear => Interpolation::Linear,
                    gltf::animation::Interpolation::Step => Interpolation::Step,
                    gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
                };
                // The reader takes the accessors' types on trust and panics on one glTF does
                // not allow for the property (found by the gltf_clip fuzz target).
                use gltf::accessor::{DataType, Dimensions};
                let (input, output) = (channel.sampler().input(), channel.sampler().output());
                let allowed = match property {
                    Property::Rotation => {
                        output.dimensions() == Dimensions::Vec4
                            && matches!(
                                output.data_type(),
                                DataType::I8
                                    | DataType::U8
                                    | DataType::I16
                                    | DataType::U16
                                    | DataType::F32
                            )
                    }
                    _ => {
                        output.dimensions() == Dimensions::Vec3
                            && output.data_type() == DataType::F32
                    }
                };
                if input.dimensions() != Dimensions::Scalar
                    || input.data_type() != DataType::F32
                    || !allowed
                {
                    return Err(bad(format!(
                        "a channel whose key times are {:?} {:?} and values {:?} {:?}, which \
                         glTF does not allow for its property",
                        input.dimensions(),
                        input.data_type(),
                        output.dimensions(),
                        output.data_type()
                    )));
                }
                let reader = channel.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
                let times: Vec<f64> = reader
                    .read_inputs()
                    .ok_or_else(|| bad("a channel without key times".into()))?
                    .map(f64::from)
                    .collect();
                use gltf::animation::util::ReadOutputs;
                let v3 = |v: [f32; 3]| DVec4::new(v[0] as f64, v[1] as f64, v[2] as f64, 0.0);
                let values: Vec<DVec4> = match reader
                    .read_outputs()
                    .ok_or_else(|| bad("a channel without values".into()))?
                {
                    ReadOutputs::Translations(it) | ReadOutputs::Scales(it) => it.map(v3).collect(),
                    ReadOutputs::Rotations(r) => r
                        .into_f32()
                        .map(|q| DVec4::from(q.map(f64::from)))
                        .collect(),
                    ReadOutputs::MorphTargetWeights(_) => continue,
                };
                let per_key = if interpolation == Interpolation::CubicSpline {
                    3
                } else {
                    1
                };
                if times.is_empty() || values.len() != per_key * times.len() {
                    return Err(bad(format!(
                        "a channel with {} key times and {} values",
                        times.len(),
                        values.len()
                    )));
                }
                if times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] < w[0]) {
                    return Err(bad("key times that are not finite and increasing".into()));
                }
                if values.iter().any(|v| !v.is_finite()) {
                    return Err(bad("a value that is not a finite number".into()));
                }
                list.push(Channel {
                    node: target.node().index(),
                    property,
                    interpolation,
                    times,
                    values,
                });
            }
            let start = list
                .iter()
                .map(|c| c.times[0])
                .fold(f64::INFINITY, f64::min);
            let end = list
                .iter()
                .map(|c| c.times[c.times.len() - 1])
                .fold(f64::NEG_INFINITY, f64::max);
            let (start, end) = if list.is_empty() {
                (0.0, 0.0)
            } else {
                (start, end)
            };
            let mut nodes: Vec<usize> = list.iter().map(|c| c.node).collect();
            nodes.sort_unstable();
            nodes.dedup();
            let joints: Vec<usize> = (0..skin_nodes.len())
                .filter(|&k| nodes.binary_search(&skin_nodes[k]).is_ok())
                .collect();
            let mut interpolations: Vec<Interpolation> = Vec::new();
            for c in &list {
                if !interpolations.contains(&c.interpolation) {
                    interpolations.push(c.interpolation);
                }
            }
            infos.push(AnimationInfo {
                index,
                name,
                start,
                end,
                keys: list.iter().map(|c| c.times.len()).max().unwrap_or(0),
                nodes,
                joints,
                interpolations,
            });
            channels.push(list);
        }
        Ok(GltfAnimations {
            imported: loaded.imported,
            binding: loaded.binding,
            document,
            node_names,
            node_parent,
            rest,
            skin_nodes,
            infos,
            channels,
        })
    }

    /// The file's animations, in its order.
    pub fn animations(&self) -> &[AnimationInfo] {
        &self.infos
    }

    /// The animation called `name`: its exact name, else the part after the last `|`
    /// (Blender's `Armature|Walk` answers to `Walk`), else its index; `None` if none is.
    pub fn find(&self, name: &str) -> Option<usize> {
        let exact = self.infos.iter().position(|a| a.name == name);
        exact
            .or_else(|| {
                let short: Vec<usize> = (0..self.infos.len())
                    .filter(|&i| self.infos[i].name.rsplit('|').next() == Some(name))
                    .collect();
                (short.len() == 1).then(|| short[0])
            })
            .or_else(|| {
                name.trim_start_matches('#')
                    .parse::<usize>()
                    .ok()
                    .filter(|&i| i < self.infos.len())
            })
    }

    /// Number of nodes in the file.
    pub fn node_count(&self) -> usize {
        self.node_names.len()
    }

    /// A node's name (empty when the file gives none).
    pub fn node_name(&self, node: usize) -> &str {
        self.node_names.get(node).map_or("", String::as_str)
    }

    /// A node's parent node.
    pub fn node_parent(&self, node: usize) -> Option<usize> {
        self.node_parent.get(node).copied().flatten()
    }

    /// The node of every joint of the first skin, in [`ImportedSkin::joints`](super::ImportedSkin)
    /// order; empty without a skin.
    pub fn skin_nodes(&self) -> &[usize] {
        &self.skin_nodes
    }

    /// Whether `animation` moves `node`: drives it or one of its ancestors.
    pub fn moves(&self, animation: usize, node: usize) -> bool {
        let nodes = &self.infos[animation].nodes;
        let mut up = Some(node);
        let mut steps = 0;
        while let Some(n) = up {
            if nodes.binary_search(&n).is_ok() {
                return true;
            }
            steps += 1;
            if steps > self.node_names.len() {
                break;
            }
            up = self.node_parent(n);
        }
        false
    }

    /// Every node's own (file) local transform.
    pub fn rest_locals(&self) -> &[Trs] {
        &self.rest
    }

    /// Every node's local transform in `animation` at time `t` (seconds, the file's clock):
    /// driven properties sampled, the others the node's own.
    pub fn sample_locals(&self, animation: usize, t: f64) -> Vec<Trs> {
        let mut locals = self.rest.clone();
        for c in &self.channels[animation] {
            let Some(l) = locals.get_mut(c.node) else {
                continue;
            };
            let v = c.sample(t);
            match c.property {
                Property::Translation => l.translation = v.truncate(),
                Property::Rotation => {
                    l.rotation = DQuat::from_vec4(v).normalize();
                }
                Property::Scale => l.scale = v.truncate(),
            }
        }
        locals
    }

    /// World transforms of every node for local transforms `locals` (one per node).
    pub fn node_globals(&self, locals: &[Trs]) -> Vec<DMat4> {
        let m: Vec<DMat4> = locals.iter().map(Trs::matrix).collect();
        gltf_import::node_globals_with(&self.document, &m)
    }

    /// World transforms of every node at the nodes' own transforms (the pose the mesh was
    /// imported in).
    pub fn rest_globals(&self) -> Vec<DMat4> {
        self.node_globals(&self.rest)
    }

    /// World transforms of every node in `animation` at time `t`.
    pub fn sample_globals(&self, animation: usize, t: f64) -> Vec<DMat4> {
        self.node_globals(&self.sample_locals(animation, t))
    }

    /// The first skin's joints picked out of node world transforms, in skin order.
    pub fn joints_of(&self, globals: &[DMat4]) -> Vec<DMat4> {
        self.skin_nodes.iter().map(|&n| globals[n]).collect()
    }

    /// World transforms of the first skin's joints in `animation` at time `t`.
    pub fn joint_globals(&self, animation: usize, t: f64) -> Vec<DMat4> {
        self.joints_of(&self.sample_globals(animation, t))
    }

    /// The imported vertices posed at node world transforms `globals` (see
    /// [`MeshBinding::pose`]).
    pub fn pose_mesh(&self, globals: &[DMat4]) -> Vec<DVec3> {
        self.binding.pose(globals)
    }

    /// Every key time of `animation`'s channels, ascending, without repeats (keys closer
    /// than a microsecond are one).
    pub fn key_times(&self, animation: usize) -> Vec<f64> {
        let mut times: Vec<f64> = self.channels[animation]
            .iter()
            .flat_map(|c| c.times.iter().copied())
            .collect();
        times.sort_by(f64::total_cmp);
        times.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
        times
    }

    /// The times at which to sample `animation` at `rate`. Errors for a rate that is not
    /// positive and finite.
    pub fn sample_times(&self, animation: usize, rate: SampleRate) -> Result<Vec<f64>, MeshError> {
        let info = &self.infos[animation];
        match rate {
            SampleRate::Keys => {
                let keys = self.key_times(animation);
                Ok(if keys.is_empty() { vec![0.0] } else { keys })
            }
            SampleRate::Fps(fps) => {
                if !(fps.is_finite() && fps > 0.0 && fps <= 10_000.0) {
                    return Err(MeshError::InvalidOption(format!(
                        "a sampling rate must be positive, got {fps} fps"
                    )));
                }
                let count = (info.duration() * fps + 1e-6).floor() as usize + 1;
                Ok((0..count).map(|i| info.start + i as f64 / fps).collect())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(interpolation: Interpolation, property: Property, values: Vec<DVec4>) -> Channel {
        Channel {
            node: 0,
            property,
            interpolation,
            times: vec![0.0, 1.0, 3.0],
            values,
        }
    }

    #[test]
    fn linear_step_and_cubic_channels_interpolate_as_the_spec_says() {
        let v = |x: f64| DVec4::new(x, 0.0, 0.0, 0.0);
        let lin = channel(
            Interpolation::Linear,
            Property::Translation,
            vec![v(0.0), v(2.0), v(6.0)],
        );
        assert_eq!(lin.sample(-1.0), v(0.0));
        assert_eq!(lin.sample(0.5), v(1.0));
        assert_eq!(lin.sample(2.0), v(4.0));
        assert_eq!(lin.sample(9.0), v(6.0));
        let step = channel(
            Interpolation::Step,
            Property::Translation,
            vec![v(0.0), v(2.0), v(6.0)],
        );
        assert_eq!(step.sample(0.99), v(0.0));
        assert_eq!(step.sample(1.0), v(2.0));
        assert_eq!(step.sample(2.9), v(2.0));
        // A cubic spline with tangents of a straight line at unit speed is that line.
        let cubic = channel(
            Interpolation::CubicSpline,
            Property::Translation,
            vec![
                v(1.0),
                v(0.0),
                v(1.0),
                v(1.0),
                v(1.0),
                v(1.0),
                v(1.0),
                v(3.0),
                v(1.0),
            ],
        );
        for t in [0.25, 0.5, 1.5, 2.75] {
            assert!((cubic.sample(t).x - t).abs() < 1e-12, "{t}");
        }
        // Rotations slerp: halfway between identity and a half turn about y is a quarter turn.
        let q = DQuat::from_rotation_y(std::f64::consts::PI * 0.999);
        let rot = channel(
            Interpolation::Linear,
            Property::Rotation,
            vec![DVec4::W, DVec4::from(q), DVec4::from(q)],
        );
        let half = DQuat::from_vec4(rot.sample(0.5));
        assert!(half.angle_between(DQuat::from_rotation_y(std::f64::consts::PI * 0.4995)) < 1e-9);
    }
}
