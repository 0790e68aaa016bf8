//! The parametric body: shape parameters, the generator's own rig, and the mesh.
//!
//! A body is a smooth union of round cones and ellipsoids placed along a T-pose rig whose
//! proportions follow [`Beta`]. The union is an implicit function sampled on a grid and
//! extracted with surface nets; the dense result is decimated with meshoptimizer to the
//! face budget. Each candidate mesh must pass [`check::validate_closed_surface`]
//! (watertight, 2-manifold, outward, genus 0, no self-intersections); a failing candidate is
//! re-extracted on a shifted, finer grid, so every returned body is clean.
//!
//! Bones `0..22` of the rig are the stick figure's joints (driven by a motion's rotations).
//! Non-human variants add bones that copy (part of) a joint's rotation, e.g. a second pair
//! of arms, or that just follow their parent, e.g. a tail.

use glam::{DQuat, DVec3};

use super::check;
use super::skin::{self, SkinWeights};
use super::{SplitMix64, SynthError};
use crate::mesh::TriMesh;
use crate::motion::clip::Frame;
use crate::motion::skeleton::{JOINT_COUNT, Joint, PARENTS, PRIMARY_CHILD, Skeleton};

/// Number of shape parameters in [`Beta`].
pub const BETA_LEN: usize = 10;

/// Smallest face budget the generator accepts (hands and feet need some triangles).
pub const MIN_FACES: usize = 500;

/// Largest face budget the generator accepts.
pub const MAX_FACES: usize = 60_000;

/// Names, allowed ranges and sampling ranges of the shape parameters, in [`Beta::to_array`]
/// order: `(name, allowed min, allowed max, sampled min, sampled max)`.
pub const BETA_RANGES: [(&str, f64, f64, f64, f64); BETA_LEN] = [
    ("height", 0.5, 3.0, 1.45, 2.0),
    ("weight", 0.0, 1.0, 0.0, 1.0),
    ("shoulder_width", 0.6, 1.5, 0.88, 1.15),
    ("hip_width", 0.6, 1.5, 0.88, 1.18),
    ("arm_length", 0.4, 1.5, 0.92, 1.08),
    ("leg_length", 0.4, 1.5, 0.92, 1.08),
    ("limb_thickness", 0.5, 1.6, 0.85, 1.2),
    ("belly", 0.0, 1.0, 0.0, 1.0),
    ("chest", 0.0, 1.0, 0.0, 1.0),
    ("head_size", 0.6, 2.0, 0.92, 1.1),
];

/// Shape parameters of a body.
///
/// Lengths and widths are factors of the canonical 1.75 m stick figure; `weight`, `belly`
/// and `chest` run from 0 (slim, flat) to 1 (heavy, large). `height` is the exact height of
/// the rest mesh, feet to crown, in metres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Beta {
    /// Standing height, metres.
    pub height: f64,
    /// Overall girth: 0 slim to 1 heavy.
    pub weight: f64,
    /// Shoulder width factor.
    pub shoulder_width: f64,
    /// Hip width factor.
    pub hip_width: f64,
    /// Arm length factor.
    pub arm_length: f64,
    /// Leg length factor.
    pub leg_length: f64,
    /// Limb thickness factor.
    pub limb_thickness: f64,
    /// Belly size: 0 flat to 1 large.
    pub belly: f64,
    /// Chest (pectorals, breasts) size: 0 flat to 1 large.
    pub chest: f64,
    /// Head size factor.
    pub head_size: f64,
}

impl Default for Beta {
    /// The average body: 1.75 m, medium build, canonical proportions.
    fn default() -> Self {
        Beta {
            height: 1.75,
            weight: 0.4,
            shoulder_width: 1.0,
            hip_width: 1.0,
            arm_length: 1.0,
            leg_length: 1.0,
            limb_thickness: 1.0,
            belly: 0.3,
            chest: 0.3,
            head_size: 1.0,
        }
    }
}

impl Beta {
    /// The parameters in [`BETA_RANGES`] order.
    pub fn to_array(&self) -> [f64; BETA_LEN] {
        [
            self.height,
            self.weight,
            self.shoulder_width,
            self.hip_width,
            self.arm_length,
            self.leg_length,
            self.limb_thickness,
            self.belly,
            self.chest,
            self.head_size,
        ]
    }

    /// Parameters from an array in [`BETA_RANGES`] order (not validated).
    pub fn from_array(a: [f64; BETA_LEN]) -> Beta {
        Beta {
            height: a[0],
            weight: a[1],
            shoulder_width: a[2],
            hip_width: a[3],
            arm_length: a[4],
            leg_length: a[5],
            limb_thickness: a[6],
            belly: a[7],
            chest: a[8],
            head_size: a[9],
        }
    }

    /// The parameters mapped to `[-1, 1]` over their sampling ranges (what a network sees).
    pub fn normalized(&self) -> [f64; BETA_LEN] {
        let a = self.to_array();
        std::array::from_fn(|i| {
            let (_, _, _, lo, hi) = BETA_RANGES[i];
            2.0 * (a[i] - lo) / (hi - lo) - 1.0
        })
    }

    /// Checks every parameter is finite and inside its allowed range.
    pub fn validate(&self) -> Result<(), SynthError> {
        for (value, (name, min, max, _, _)) in self.to_array().into_iter().zip(BETA_RANGES) {
            if !value.is_finite() || value < min || value > max {
                return Err(SynthError::InvalidBeta {
                    name,
                    value,
                    min,
                    max,
                });
            }
        }
        Ok(())
    }

    /// A random plausible adult: height 1.45-2.0 m, slim to heavy, with belly and limb
    /// thickness correlated with weight as they are in people.
    pub fn sample(rng: &mut SplitMix64) -> Beta {
        let r = |i: usize| (BETA_RANGES[i].3, BETA_RANGES[i].4);
        let clamp = |i: usize, v: f64| v.clamp(r(i).0, r(i).1);
        let height = clamp(0, 1.72 + 0.095 * rng.normalish());
        // Skewed towards average builds, with a tail of heavy bodies.
        let weight = clamp(1, rng.unit().powf(1.3));
        let belly = clamp(7, 0.85 * weight + 0.3 * (rng.unit() - 0.4));
        let chest = clamp(8, rng.unit());
        let limb_thickness = clamp(6, 0.9 + 0.22 * weight + 0.05 * rng.normalish());
        Beta {
            height,
            weight,
            shoulder_width: clamp(2, 1.0 + 0.05 * rng.normalish()),
            hip_width: clamp(3, 1.0 + 0.06 * rng.normalish() + 0.06 * weight),
            arm_length: clamp(4, 1.0 + 0.03 * rng.normalish()),
            leg_length: clamp(5, 1.0 + 0.03 * rng.normalish()),
            limb_thickness,
            belly,
            chest,
            head_size: clamp(9, 1.0 + 0.035 * rng.normalish()),
        }
    }
}

/// Human or one of the non-human variants used to test generalisation.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// A person.
    Human,
    /// A second pair of arms below the first, copying the first pair's motion (damped).
    FourArms,
    /// A tail that follows the pelvis and swings with soft-tissue dynamics.
    Tail,
    /// A head about 1.6 times as large, on a thicker neck.
    BigHead,
    /// Short, thick arms and legs.
    Stubby,
}

impl Variant {
    /// The non-human variants.
    pub const NON_HUMAN: [Variant; 4] = [
        Variant::FourArms,
        Variant::Tail,
        Variant::BigHead,
        Variant::Stubby,
    ];

    /// Lower-case name, as in the manifest.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Human => "human",
            Variant::FourArms => "four_arms",
            Variant::Tail => "tail",
            Variant::BigHead => "big_head",
            Variant::Stubby => "stubby",
        }
    }
}

/// What drives a rig bone's local rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Driver {
    /// A stick-figure joint: its rotation from the motion (the root: the root orientation).
    Joint(usize),
    /// A fraction (slerp from identity) of a stick-figure joint's local rotation.
    Mimic {
        /// The joint copied.
        joint: usize,
        /// 1 copies the rotation, 0 keeps the bone rigid on its parent.
        amount: f64,
    },
    /// Rigid on the parent.
    Fixed,
    /// Rigid on the parent in [`Rig::pose`]; swung by a damped spring behind its parent's
    /// motion when the sequence simulates dangling parts ([`Dangle`](super::dangle::Dangle)).
    Dangle,
}

/// One bone of the generator's rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigBone {
    /// Parent bone (`None` for the pelvis only).
    pub parent: Option<usize>,
    /// Rest position of the bone's head (its pivot), metres.
    pub head: DVec3,
    /// Rest position of the bone's far end (the segment used for bone heat).
    pub tail: DVec3,
    /// How the bone rotates.
    pub driver: Driver,
}

/// The generator's rig: the 22 stick joints first (same indices), then variant extras.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// Bones, parents before children.
    pub bones: Vec<RigBone>,
}

/// World placement of every rig bone at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RigPose {
    /// Bone head positions, metres.
    pub heads: Vec<DVec3>,
    /// Bone orientations relative to the rest (identity at rest).
    pub rotations: Vec<DQuat>,
}

impl Rig {
    /// Number of bones.
    pub fn len(&self) -> usize {
        self.bones.len()
    }

    /// Whether the rig has no bones (never true for a generated body).
    pub fn is_empty(&self) -> bool {
        self.bones.is_empty()
    }

    /// Rest pelvis position: the pivot of the root transform.
    pub fn rest_root(&self) -> DVec3 {
        self.bones[0].head
    }

    /// Rest positions of the 22 stick joints.
    pub fn rest_joints(&self) -> [DVec3; JOINT_COUNT] {
        std::array::from_fn(|j| self.bones[j].head)
    }

    /// Forward kinematics: `frame`'s rotations applied to the rig, the pelvis placed at
    /// `root` (already scaled to this body). The rest frame gives back the rest heads
    /// exactly (the heads are propagated as rest offsets, which identity rotations keep).
    pub fn pose(&self, frame: &Frame, root: DVec3) -> RigPose {
        self.pose_with(frame, root, &[])
    }

    /// [`pose`](Self::pose) with the local rotations of the [`Driver::Dangle`] bones taken
    /// from `dangling` (indexed by bone; bones past its end, and an empty slice, stay rigid).
    pub fn pose_with(&self, frame: &Frame, root: DVec3, dangling: &[DQuat]) -> RigPose {
        let n = self.bones.len();
        let mut heads = vec![DVec3::ZERO; n];
        let mut rotations = vec![DQuat::IDENTITY; n];
        for (b, bone) in self.bones.iter().enumerate() {
            let local = match bone.driver {
                Driver::Joint(j) => frame.rotations[j],
                Driver::Mimic { joint, amount } => {
                    let q = frame.rotations[joint];
                    let q = if q.w < 0.0 { -q } else { q };
                    DQuat::IDENTITY.slerp(q, amount).normalize()
                }
                Driver::Fixed => DQuat::IDENTITY,
                Driver::Dangle => dangling.get(b).copied().unwrap_or(DQuat::IDENTITY),
            };
            match bone.parent {
                None => {
                    heads[b] = root;
                    rotations[b] = local;
                }
                Some(p) => {
                    // Displacement from the rest head, so identity rotations give the rest
                    // heads exactly (no rounding from re-adding offsets).
                    let offset = bone.head - self.bones[p].head;
                    let parent_shift = heads[p] - self.bones[p].head;
                    heads[b] = bone.head + parent_shift + (rotations[p] * offset - offset);
                    rotations[b] = (rotations[p] * local).normalize();
                }
            }
        }
        RigPose { heads, rotations }
    }

    /// Joint positions of the stick figure in a pose.
    pub fn joints_of(&self, pose: &RigPose) -> [DVec3; JOINT_COUNT] {
        std::array::from_fn(|j| pose.heads[j])
    }

    fn transform(&mut self, f: impl Fn(DVec3) -> DVec3) {
        for b in &mut self.bones {
            b.head = f(b.head);
            b.tail = f(b.tail);
        }
    }
}

/// An implicit primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    /// A cone with spherical caps of radius `ra` at `a` and `rb` at `b`.
    RoundCone {
        a: DVec3,
        b: DVec3,
        ra: f64,
        rb: f64,
    },
    /// An axis-aligned ellipsoid.
    Ellipsoid { c: DVec3, r: DVec3 },
}

impl Shape {
    /// Signed distance (exact for round cones, a close bound for ellipsoids).
    fn distance(&self, p: DVec3) -> f64 {
        match *self {
            Shape::RoundCone { a, b, ra, rb } => round_cone(p, a, b, ra, rb),
            Shape::Ellipsoid { c, r } => {
                let q = p - c;
                let k0 = (q / r).length();
                let k1 = (q / (r * r)).length();
                if k1 < 1e-12 {
                    -r.min_element()
                } else {
                    k0 * (k0 - 1.0) / k1
                }
            }
        }
    }

    fn bounds(&self) -> (DVec3, DVec3) {
        match *self {
            Shape::RoundCone { a, b, ra, rb } => (
                (a - DVec3::splat(ra)).min(b - DVec3::splat(rb)),
                (a + DVec3::splat(ra)).max(b + DVec3::splat(rb)),
            ),
            Shape::Ellipsoid { c, r } => (c - r, c + r),
        }
    }
}

/// Inigo Quilez's exact round-cone distance.
fn round_cone(p: DVec3, a: DVec3, b: DVec3, r1: f64, r2: f64) -> f64 {
    let ba = b - a;
    let l2 = ba.length_squared();
    let rr = r1 - r2;
    let a2 = l2 - rr * rr;
    let il2 = 1.0 / l2;
    let pa = p - a;
    let y = pa.dot(ba);
    let z = y - l2;
    let x2 = (pa * l2 - ba * y).length_squared();
    let y2 = y * y * l2;
    let z2 = z * z * l2;
    let k = rr.signum() * rr * rr * x2;
    if z.signum() * a2 * z2 > k {
        return (x2 + z2).sqrt() * il2 - r2;
    }
    if y.signum() * a2 * y2 < k {
        return (x2 + y2).sqrt() * il2 - r1;
    }
    ((x2 * a2 * il2).sqrt() + y * rr) * il2 - r1
}

/// A primitive with the bone it belongs to and how soft its tissue is.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Primitive {
    shape: Shape,
    bone: usize,
    softness: f64,
}

/// Sharpness of the smooth union, 1/m: the blend bulges by `ln 2 / K` (about 1 cm) where
/// two primitives meet, enough to round armpits and crotch without swallowing detail.
const BLEND_K: f64 = 65.0;

/// Sharpness of the softness map's blend, 1/m (smoother than the surface).
const SOFT_K: f64 = 30.0;

/// Options of [`Body::generate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyOptions {
    /// Shape parameters.
    pub beta: Beta,
    /// Human or a non-human variant.
    pub variant: Variant,
    /// Face budget of the decimated mesh (the result has at most this many faces).
    pub faces: usize,
}

impl Default for BodyOptions {
    fn default() -> Self {
        BodyOptions {
            beta: Beta::default(),
            variant: Variant::Human,
            faces: 4000,
        }
    }
}

/// A generated body: its rest mesh, rig, skinning weights and softness map.
#[derive(Debug, Clone)]
pub struct Body {
    /// Shape parameters.
    pub beta: Beta,
    /// Human or non-human variant.
    pub variant: Variant,
    /// The rest mesh: T-pose, metres, Y up, facing +Z, feet on `y = 0`, closed and outward.
    pub mesh: TriMesh,
    /// The generator's rig (bones `0..22` are the stick joints).
    pub rig: Rig,
    /// Bone-heat skinning weights over the rig's bones.
    pub weights: SkinWeights,
    /// Tissue softness per vertex, 0 (rigid: head, hands, shins) to 1 (belly), before the
    /// per-body scale of [`Body::softness_scale`].
    pub softness: Vec<f64>,
}

impl Body {
    /// The body skinned by its own rig into `frame`'s pose, its pelvis where it rests: the
    /// same body modelled in another rest pose (an A-pose, say), vertex for vertex.
    pub fn posed(&self, frame: &Frame) -> TriMesh {
        let pose = self.rig.pose(frame, self.rig.rest_root());
        TriMesh {
            positions: skin::linear_blend(&self.mesh.positions, &self.weights, &self.rig, &pose),
            triangles: self.mesh.triangles.clone(),
        }
    }

    /// Generates a body. Errors on invalid parameters ([`SynthError::InvalidBeta`],
    /// [`SynthError::InvalidFaces`]) or if no clean surface could be made.
    pub fn generate(options: &BodyOptions) -> Result<Body, SynthError> {
        options.beta.validate()?;
        if !(MIN_FACES..=MAX_FACES).contains(&options.faces) {
            return Err(SynthError::InvalidFaces(options.faces));
        }
        let (mut rig, prims) = build(&options.beta, options.variant);
        let mut last_error = String::new();
        for attempt in 0..6 {
            match extract(&prims, options.faces, options.beta.height, attempt) {
                Ok(mut mesh) => {
                    let (lo, hi) = crate::mesh::bounds(&mesh.positions)
                        .ok_or_else(|| SynthError::Meshing("empty mesh".into()))?;
                    // Feet on y = 0 and the exact height; x and z scale about the axis.
                    let s = options.beta.height / (hi.y - lo.y);
                    let normalise = |p: DVec3| DVec3::new(p.x * s, (p.y - lo.y) * s, p.z * s);
                    for p in &mut mesh.positions {
                        *p = normalise(*p);
                    }
                    let scaled: Vec<Primitive> = prims
                        .iter()
                        .map(|p| transform_primitive(p, s, lo.y))
                        .collect();
                    if let Err(e) = check::validate_closed_surface(&mesh) {
                        last_error = e;
                        continue;
                    }
                    rig.transform(normalise);
                    let (assignment, softness) = classify(&mesh.positions, &scaled);
                    let weights = skin::bone_heat(&mesh, &rig, &assignment)?;
                    return Ok(Body {
                        beta: options.beta,
                        variant: options.variant,
                        mesh,
                        rig,
                        weights,
                        softness,
                    });
                }
                Err(e) => last_error = e,
            }
        }
        Err(SynthError::Meshing(format!(
            "no clean surface after 6 attempts: {last_error}"
        )))
    }

    /// How soft this body is overall: heavier bodies and bigger bellies jiggle more.
    pub fn softness_scale(&self) -> f64 {
        0.35 + 0.5 * self.beta.weight + 0.35 * self.beta.belly
    }

    /// Height of the rest mesh, metres.
    pub fn height(&self) -> f64 {
        self.beta.height
    }

    /// The stick figure of the motion library at this body's height (uniform proportions),
    /// for code that needs a [`Skeleton`]; the body's own proportions are in [`Body::rig`].
    pub fn skeleton(&self) -> Result<Skeleton, SynthError> {
        Ok(Skeleton::with_height(self.beta.height)?)
    }
}

fn transform_primitive(p: &Primitive, s: f64, y0: f64) -> Primitive {
    let f = |v: DVec3| DVec3::new(v.x * s, (v.y - y0) * s, v.z * s);
    let shape = match p.shape {
        Shape::RoundCone { a, b, ra, rb } => Shape::RoundCone {
            a: f(a),
            b: f(b),
            ra: ra * s,
            rb: rb * s,
        },
        Shape::Ellipsoid { c, r } => Shape::Ellipsoid { c: f(c), r: r * s },
    };
    Primitive { shape, ..*p }
}

/// The nearest primitive's bone for every vertex (for bone heat) and the blended softness.
fn classify(positions: &[DVec3], prims: &[Primitive]) -> (Vec<usize>, Vec<f64>) {
    let mut assignment = Vec::with_capacity(positions.len());
    let mut softness = Vec::with_capacity(positions.len());
    for &p in positions {
        let d: Vec<f64> = prims.iter().map(|q| q.shape.distance(p)).collect();
        let nearest = d
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        assignment.push(prims[nearest].bone);
        let dmin = d[nearest];
        let (mut sw, mut w) = (0.0, 0.0);
        for (q, &di) in prims.iter().zip(&d) {
            let e = (-SOFT_K * (di - dmin)).exp();
            sw += e * q.softness;
            w += e;
        }
        softness.push(sw / w);
    }
    (assignment, softness)
}

/// Rig and primitives of a body, in canonical units before the final height scaling.
fn build(beta: &Beta, variant: Variant) -> (Rig, Vec<Primitive>) {
    let mut arm = beta.arm_length;
    let mut leg = beta.leg_length;
    let mut thick = beta.limb_thickness;
    let mut head_size = beta.head_size;
    let mut neck_thick = 1.0;
    match variant {
        Variant::Stubby => {
            arm *= 0.62;
            leg *= 0.6;
            thick *= 1.2;
        }
        Variant::BigHead => {
            head_size *= 1.6;
            neck_thick = 1.25;
        }
        _ => {}
    }
    let g = beta.weight;
    let torso = 0.88 + 0.45 * g;
    let limb = thick * (0.88 + 0.45 * g);

    // Rest joint positions: canonical offsets with the segment factors of beta.
    let canonical = Skeleton::canonical();
    let mut off = *canonical.offsets();
    use Joint::*;
    for j in [LeftKnee, RightKnee, LeftAnkle, RightAnkle] {
        off[j as usize] *= leg;
    }
    for j in [LeftElbow, RightElbow, LeftWrist, RightWrist] {
        off[j as usize] *= arm;
    }
    let stubby_hips = if variant == Variant::Stubby {
        1.25
    } else {
        1.0
    };
    for j in [LeftHip, RightHip] {
        off[j as usize].x *= beta.hip_width * (1.0 + 0.15 * g) * stubby_hips;
    }
    for j in [LeftCollar, RightCollar, LeftShoulder, RightShoulder] {
        off[j as usize].x *= beta.shoulder_width;
    }
    let foot_h = canonical.rest_foot_height();
    let pelvis_y = foot_h
        - off[LeftFoot as usize].y
        - off[LeftAnkle as usize].y
        - off[LeftKnee as usize].y
        - off[LeftHip as usize].y;
    let mut p = [DVec3::ZERO; JOINT_COUNT];
    p[0] = DVec3::new(0.0, pelvis_y, 0.0);
    for j in 1..JOINT_COUNT {
        let parent = PARENTS[j].expect("only the pelvis has no parent");
        p[j] = p[parent] + off[j];
    }
    let hand_len = 0.18 * arm.max(0.8);
    let end = |j: Joint| -> DVec3 {
        match j {
            LeftFoot | RightFoot => p[j as usize] + DVec3::new(0.0, 0.0, 0.07),
            Head => p[j as usize] + DVec3::new(0.0, 0.195 * head_size, 0.0),
            LeftWrist => p[j as usize] + DVec3::new(hand_len, 0.0, 0.0),
            RightWrist => p[j as usize] + DVec3::new(-hand_len, 0.0, 0.0),
            _ => p[j as usize],
        }
    };
    let mut bones: Vec<RigBone> = (0..JOINT_COUNT)
        .map(|j| {
            let joint = Joint::ALL[j];
            let tail = match (j, PRIMARY_CHILD[j]) {
                (0, _) => p[Spine1 as usize],
                (_, Some(c)) => p[c],
                (_, None) => end(joint),
            };
            RigBone {
                parent: PARENTS[j],
                head: p[j],
                tail,
                driver: Driver::Joint(j),
            }
        })
        .collect();
    let jp = |j: Joint| p[j as usize];
    let mut prims = Vec::new();
    let mut add = |shape: Shape, bone: usize, softness: f64| {
        prims.push(Primitive {
            shape,
            bone,
            softness,
        })
    };
    let ell = |c: DVec3, r: DVec3| Shape::Ellipsoid { c, r };
    let cone = |a: DVec3, b: DVec3, ra: f64, rb: f64| Shape::RoundCone { a, b, ra, rb };
    let v = DVec3::new;

    // Torso.
    let pelvis = jp(Pelvis);
    let hip_x = jp(LeftHip).x;
    add(
        ell(
            pelvis + v(0.0, -0.02, -0.01),
            v(
                (0.15 * beta.hip_width * torso).max(hip_x + 0.03),
                0.1,
                0.105 * torso,
            ),
        ),
        Pelvis as usize,
        0.45,
    );
    for s in [1.0, -1.0] {
        add(
            ell(
                pelvis + v(s * 0.06 * beta.hip_width, -0.065, -0.05 - 0.02 * g),
                v(0.075, 0.085, 0.07) * (0.92 + 0.35 * g),
            ),
            Pelvis as usize,
            0.9,
        );
    }
    add(
        ell(
            jp(Spine1) + v(0.0, 0.02, 0.0),
            v(0.125 * torso, 0.12, 0.09 * torso),
        ),
        Spine1 as usize,
        0.6,
    );
    let b = beta.belly;
    add(
        ell(
            jp(Spine1) + v(0.0, -0.01, 0.015 + 0.055 * b),
            v(0.105 + 0.04 * b, 0.1 + 0.03 * b, 0.07 + 0.065 * b) * (0.92 + 0.2 * g),
        ),
        Spine1 as usize,
        1.0,
    );
    add(
        ell(
            jp(Spine2) + v(0.0, 0.06, -0.005),
            v(
                0.145 * beta.shoulder_width * torso.sqrt(),
                0.15,
                0.1 * torso,
            ),
        ),
        Spine2 as usize,
        0.25,
    );
    add(
        ell(
            jp(Spine3) + v(0.0, 0.07, -0.015),
            v(0.15 * beta.shoulder_width, 0.1, 0.092 * torso),
        ),
        Spine3 as usize,
        0.2,
    );
    let c = beta.chest;
    for s in [1.0, -1.0] {
        add(
            ell(
                jp(Spine3) + v(s * 0.07 * beta.shoulder_width, 0.0, 0.05 + 0.035 * c),
                v(0.065, 0.055 + 0.012 * c, 0.045 + 0.035 * c),
            ),
            Spine3 as usize,
            0.85,
        );
    }
    // Shoulder girdle (trapezius to the deltoids), one per side.
    for (collar, shoulder, s) in [
        (LeftCollar, LeftShoulder, 1.0),
        (RightCollar, RightShoulder, -1.0),
    ] {
        add(
            cone(
                v(s * 0.03, jp(Neck).y - 0.04, jp(collar).z),
                jp(shoulder),
                0.065 * torso.sqrt(),
                0.052 * limb,
            ),
            collar as usize,
            0.15,
        );
    }
    // Neck and head.
    add(
        cone(
            jp(Neck) + v(0.0, -0.04, 0.0),
            jp(Head) + v(0.0, 0.01, 0.0),
            0.058 * neck_thick * (0.92 + 0.25 * g),
            0.05 * neck_thick,
        ),
        Neck as usize,
        0.05,
    );
    let hs = head_size;
    let head = jp(Head);
    add(
        ell(head + v(0.0, 0.09, 0.012) * hs, v(0.078, 0.108, 0.094) * hs),
        Head as usize,
        0.0,
    );
    add(
        ell(head + v(0.0, 0.035, 0.035) * hs, v(0.055, 0.05, 0.06) * hs),
        Head as usize,
        0.0,
    );
    add(
        ell(head + v(0.0, 0.07, 0.1) * hs, v(0.014, 0.022, 0.018) * hs),
        Head as usize,
        0.0,
    );

    // Arms.
    let arm_prims = |add: &mut dyn FnMut(Shape, usize, f64),
                     sh: DVec3,
                     el: DVec3,
                     wr: DVec3,
                     bones: [usize; 3],
                     scale: f64| {
        let s = (el.x - sh.x).signum();
        add(
            ell(
                sh + v(s * 0.01, 0.005, 0.0),
                v(0.065, 0.058, 0.058) * limb * scale,
            ),
            bones[0],
            0.35,
        );
        add(
            cone(sh, el, 0.048 * limb * scale, 0.037 * limb * scale),
            bones[0],
            0.65,
        );
        add(
            cone(
                el,
                wr,
                0.039 * limb * scale,
                0.027 * thick * (0.95 + 0.1 * g) * scale,
            ),
            bones[1],
            0.15,
        );
        let hand = 0.95 + 0.1 * thick;
        add(
            ell(
                wr + v(s * 0.47 * hand_len, 0.0, 0.0),
                v(0.47 * hand_len, 0.022, 0.045) * hand * scale,
            ),
            bones[2],
            0.0,
        );
        add(
            cone(
                wr + v(s * 0.02, -0.005, 0.025 * scale),
                wr + v(s * 0.045, -0.01, 0.08 * scale),
                0.016 * hand * scale,
                0.013 * hand * scale,
            ),
            bones[2],
            0.0,
        );
    };
    arm_prims(
        &mut add,
        jp(LeftShoulder),
        jp(LeftElbow),
        jp(LeftWrist),
        [
            LeftShoulder as usize,
            LeftElbow as usize,
            LeftWrist as usize,
        ],
        1.0,
    );
    arm_prims(
        &mut add,
        jp(RightShoulder),
        jp(RightElbow),
        jp(RightWrist),
        [
            RightShoulder as usize,
            RightElbow as usize,
            RightWrist as usize,
        ],
        1.0,
    );

    // Legs.
    for (hip, knee, ankle, footj) in [
        (LeftHip, LeftKnee, LeftAnkle, LeftFoot),
        (RightHip, RightKnee, RightAnkle, RightFoot),
    ] {
        let x = jp(hip).x;
        // Thighs stay apart (a gap between the legs) so walking does not tear a web.
        // Below the crotch the legs keep at least 3 cm between them.
        let r_thigh = (0.082 * limb).min(0.85 * x.abs());
        let r_knee = (0.052 * limb).min(x.abs() - 0.018);
        add(
            cone(jp(hip) + v(0.0, 0.02, 0.0), jp(knee), r_thigh, r_knee),
            hip as usize,
            0.7,
        );
        add(
            cone(jp(knee), jp(ankle), r_knee * 0.96, 0.03 * limb),
            knee as usize,
            0.05,
        );
        add(
            ell(
                jp(knee) + v(0.0, -0.13 * leg, -0.025),
                v((0.047 * limb).min(x.abs() - 0.025), 0.1 * leg, 0.05 * limb),
            ),
            knee as usize,
            0.25,
        );
        let fw = 0.95 + 0.1 * thick;
        let ball_z = jp(footj).z;
        add(
            ell(
                v(x, 0.038, 0.42 * ball_z),
                v(0.045 * fw, 0.038, 0.105 + 0.12 * (ball_z - 0.12)),
            ),
            ankle as usize,
            0.0,
        );
        add(
            ell(v(x, 0.025, ball_z + 0.03), v(0.043 * fw, 0.025, 0.05)),
            footj as usize,
            0.0,
        );
    }

    // Variants.
    match variant {
        Variant::FourArms => {
            for (shj, elj, wrj, s) in [
                (LeftShoulder, LeftElbow, LeftWrist, 1.0),
                (RightShoulder, RightElbow, RightWrist, -1.0),
            ] {
                let scale = 0.9;
                let sh = v(s * 0.16 * beta.shoulder_width, jp(Spine2).y + 0.02, -0.005);
                let el = sh + (jp(elj) - jp(shj)) * scale;
                let wr = el + (jp(wrj) - jp(elj)) * scale;
                let tip = wr + v(s * hand_len, 0.0, 0.0);
                let base = bones.len();
                bones.push(RigBone {
                    parent: Some(Spine2 as usize),
                    head: sh,
                    tail: el,
                    driver: Driver::Mimic {
                        joint: shj as usize,
                        amount: 0.6,
                    },
                });
                bones.push(RigBone {
                    parent: Some(base),
                    head: el,
                    tail: wr,
                    driver: Driver::Mimic {
                        joint: elj as usize,
                        amount: 0.8,
                    },
                });
                bones.push(RigBone {
                    parent: Some(base + 1),
                    head: wr,
                    tail: tip,
                    driver: Driver::Mimic {
                        joint: wrj as usize,
                        amount: 1.0,
                    },
                });
                // The inner end of the upper arm reaches into the ribcage.
                add(
                    cone(v(s * 0.06, sh.y, sh.z), sh, 0.05 * limb, 0.045 * limb),
                    base,
                    0.3,
                );
                arm_prims(&mut add, sh, el, wr, [base, base + 1, base + 2], scale);
            }
        }
        Variant::Tail => {
            let start = pelvis + v(0.0, -0.03, -0.09);
            let points = [
                start,
                start + v(0.0, -0.02, -0.2),
                start + v(0.0, -0.09, -0.4),
                start + v(0.0, -0.2, -0.58),
            ];
            let radii = [0.055, 0.042, 0.03, 0.016];
            let softness = [0.3, 0.6, 0.85, 1.0];
            let mut parent = Pelvis as usize;
            for k in 0..3 {
                let b = bones.len();
                bones.push(RigBone {
                    parent: Some(parent),
                    head: points[k],
                    tail: points[k + 1],
                    driver: Driver::Dangle,
                });
                add(
                    cone(points[k], points[k + 1], radii[k], radii[k + 1]),
                    b,
                    softness[k],
                );
                parent = b;
            }
        }
        _ => {}
    }
    (Rig { bones }, prims)
}

/// Grid spacing for a face budget: the dense extraction has about ten times the budget's
/// faces, so the decimation has room to put triangles where the curvature is.
fn grid_spacing(faces: usize, height: f64) -> f64 {
    let area = 2.0 * (height / 1.75).powi(2);
    // Surface nets give about 2.4 triangles per h^2 of surface.
    let h = (2.4 * area / (10.0 * faces as f64)).sqrt();
    // The canonical body is meshed before scaling, so h is in canonical units.
    (h * 1.75 / height).clamp(0.006, 0.016)
}

/// Samples the smooth union on a grid, extracts it and decimates it. `attempt` shifts and
/// refines the grid so a failed candidate is not repeated.
fn extract(
    prims: &[Primitive],
    faces: usize,
    height: f64,
    attempt: u32,
) -> Result<TriMesh, String> {
    use fast_surface_nets::ndshape::{RuntimeShape, Shape as _};
    use fast_surface_nets::{SurfaceNetsBuffer, surface_nets};

    let h = grid_spacing(faces, height) * 0.9f64.powi(attempt as i32);
    let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
    for p in prims {
        let (a, b) = p.shape.bounds();
        lo = lo.min(a);
        hi = hi.max(b);
    }
    let jitter = DVec3::new(0.37, 0.61, 0.23) * (attempt as f64 * 0.5).fract();
    let origin = lo - DVec3::splat(3.0 * h) - jitter * h;
    let n = ((hi + DVec3::splat(3.0 * h) - origin) / h).ceil();
    let dims = [n.x as u32 + 1, n.y as u32 + 1, n.z as u32 + 1];
    let count = dims.iter().map(|&d| d as usize).product::<usize>();
    if count > 60_000_000 {
        return Err(format!("sampling grid too large ({count} points)"));
    }
    // Sum of exp(-K d) over primitives, each only over its own box: farther away its term
    // is below e^-5 and changes the surface by well under a millimetre.
    let mut sum = vec![0.0f64; count];
    let margin = 5.0 / BLEND_K;
    let (sx, sxy) = (dims[0] as usize, dims[0] as usize * dims[1] as usize);
    for p in prims {
        let (a, b) = p.shape.bounds();
        let i0 = ((a - DVec3::splat(margin) - origin) / h)
            .floor()
            .max(DVec3::ZERO);
        let i1 = ((b + DVec3::splat(margin) - origin) / h)
            .ceil()
            .min(DVec3::new(
                dims[0] as f64 - 1.0,
                dims[1] as f64 - 1.0,
                dims[2] as f64 - 1.0,
            ));
        for z in i0.z as usize..=i1.z as usize {
            for y in i0.y as usize..=i1.y as usize {
                for x in i0.x as usize..=i1.x as usize {
                    let q = origin + DVec3::new(x as f64, y as f64, z as f64) * h;
                    let d = p.shape.distance(q);
                    if d < margin {
                        sum[x + y * sx + z * sxy] += (-BLEND_K * d).exp();
                    }
                }
            }
        }
    }
    let field: Vec<f32> = sum
        .iter()
        .map(|&s| {
            if s > 0.0 {
                let f = -s.ln() / BLEND_K;
                // Exact zeros would put surface vertices on grid points; nudge them off.
                if f == 0.0 { 1e-7 } else { f as f32 }
            } else {
                1.0
            }
        })
        .collect();
    let shape = RuntimeShape::<u32, 3>::new(dims);
    debug_assert_eq!(shape.size() as usize, count);
    let mut buffer = SurfaceNetsBuffer::default();
    surface_nets(
        &field,
        &shape,
        [0; 3],
        [dims[0] - 1, dims[1] - 1, dims[2] - 1],
        &mut buffer,
    );
    if buffer.indices.is_empty() {
        return Err("the implicit surface is empty".into());
    }
    let dense = TriMesh {
        positions: buffer
            .positions
            .iter()
            .map(|q| origin + DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64) * h)
            .collect(),
        triangles: buffer
            .indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
    };
    let dense_report = check::topology(&dense);
    if !dense_report.is_closed_manifold() {
        return Err(format!("dense extraction not manifold: {dense_report:?}"));
    }
    let target = faces.min(dense.triangles.len());
    let simplified = meshopt::simplify_decoder(
        &buffer.indices,
        &buffer.positions,
        3 * target,
        1.0,
        meshopt::SimplifyOptions::Regularize,
        None,
    );
    let mut mesh = compact(&dense.positions, &simplified);
    if check::signed_volume(&mesh) < 0.0 {
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
    Ok(mesh)
}

/// Keeps only the referenced vertices, renumbered in order of first use.
fn compact(positions: &[DVec3], indices: &[u32]) -> TriMesh {
    let mut remap = vec![u32::MAX; positions.len()];
    let mut out = Vec::new();
    let triangles = indices
        .chunks_exact(3)
        .map(|t| {
            [t[0], t[1], t[2]].map(|i| {
                let r = &mut remap[i as usize];
                if *r == u32::MAX {
                    *r = out.len() as u32;
                    out.push(positions[i as usize]);
                }
                *r
            })
        })
        .collect();
    TriMesh {
        positions: out,
        triangles,
    }
}

/// Body `index` of a dataset: its shape parameters drawn from `seed` (independent of the
/// other bodies, so bodies can be generated in any order).
pub fn sample_beta(seed: u64, index: u64) -> Beta {
    Beta::sample(&mut SplitMix64::derive(seed, 1, index))
}

/// The `redraw`-th replacement shape of body `index` (`redraw >= 1`), for a body whose
/// shape could not be meshed cleanly: its own random stream, so other bodies are unchanged.
pub fn redraw_beta(seed: u64, index: u64, redraw: u64) -> Beta {
    Beta::sample(&mut SplitMix64::derive(seed, 1000 + redraw, index))
}
