//! Background inference: a fixed pool of worker threads fed by a crossbeam channel.
//!
//! A character's [`Character`] (its prepared [`Animator`]) travels with each job and comes
//! back with the result, so one character's windows run strictly in order without locks,
//! while different characters run in parallel on different workers.

use bevy::ecs::entity::Entity;
use crossbeam_channel::{Receiver, Sender, unbounded};
use glam::{DAffine3, DMat3, DVec3};
use std::ops::Range;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, Weak};
use std::time::{Duration, Instant};
use trj::mesh::{PrepareOptions, Surface, TriMesh};
use trj::motion::{RestEstimate, RestPose, RootTransform};
use trj::nn::model::TrjModel;
use trj::runtime::inference::Animator;
use trj::spatial::geometry::vertex_normals;

/// One deformed frame of a character, in the local space of each of its meshes,
/// concatenated in target order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameData {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals.
    pub normals: Vec<[f32; 3]>,
}

/// Where one mesh of a character sits in the concatenated vertex buffer, and the map from
/// the character's root space into the mesh's local space.
#[derive(Clone, Debug)]
pub(crate) struct TargetSpace {
    pub range: Range<usize>,
    pub root_to_local: DAffine3,
}

/// One preparation (weld, operators, factorisation, features, the networks' per-character
/// tensors), shared by every character of the same mesh, weights and settings.
type Prepared = OnceLock<Result<Animator, String>>;

/// What makes two characters' preparations the same.
#[derive(Clone)]
struct PreparationKey {
    /// The weights, by address: a live preparation holds them, so the address is theirs
    /// while the entry can be found.
    model: usize,
    mesh: TriMesh,
    options: PrepareOptions,
    face_budget: usize,
    rest_pose: Option<RestPose>,
}

impl PreparationKey {
    fn same(&self, other: &Self) -> bool {
        self.model == other.model
            && self.face_budget == other.face_budget
            && self.options == other.options
            && self.rest_pose == other.rest_pose
            && self.mesh == other.mesh
    }
}

/// The preparations of the characters alive, found by their key: a character whose mesh is
/// already prepared (or being prepared on another worker, which it then waits for) takes an
/// instance of it. Entries go when the last character holding them does.
#[derive(Default)]
pub(crate) struct Preparations {
    entries: Mutex<Vec<(PreparationKey, Weak<Prepared>)>>,
    made: AtomicU64,
}

impl Preparations {
    /// The preparation for `key`, new if none of the characters alive has it.
    fn find(&self, key: &PreparationKey) -> Arc<Prepared> {
        let mut entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
        entries.retain(|(_, cell)| cell.strong_count() > 0);
        if let Some(cell) = entries
            .iter()
            .find(|(k, _)| k.same(key))
            .and_then(|(_, cell)| cell.upgrade())
        {
            return cell;
        }
        let cell = Arc::new(Prepared::new());
        entries.push((key.clone(), Arc::downgrade(&cell)));
        cell
    }

    /// Surfaces actually prepared since the app started (characters that shared one count
    /// once).
    pub fn made(&self) -> u64 {
        self.made.load(Ordering::Relaxed)
    }
}

/// A prepared character: the model's animator and how to lay its output out.
pub(crate) struct Character {
    animator: Animator,
    /// The preparation its animator is an instance of, held so that later characters of the
    /// same mesh find it.
    _prepared: Arc<Prepared>,
    targets: Vec<TargetSpace>,
    normal_maps: Vec<DMat3>,
    rest_pose_given: bool,
}

impl Character {
    fn prepare(
        preparations: &Preparations,
        model: Arc<TrjModel>,
        key: PreparationKey,
        targets: Vec<TargetSpace>,
    ) -> Result<Self, String> {
        let rest_pose_given = key.rest_pose.is_some();
        let prepared = preparations.find(&key);
        let animator = prepared
            .get_or_init(|| {
                preparations.made.fetch_add(1, Ordering::Relaxed);
                let surface =
                    Surface::prepare(&key.mesh, &key.options).map_err(|e| e.to_string())?;
                let mut animator = Animator::with_face_budget(model, surface, key.face_budget)
                    .map_err(|e| e.to_string())?;
                if let Some(pose) = key.rest_pose {
                    animator.set_rest_pose(pose).map_err(|e| e.to_string())?;
                }
                Ok(animator)
            })
            .as_ref()
            .map_err(Clone::clone)?
            .instance()
            .map_err(|e| e.to_string())?;
        let normal_maps = targets
            .iter()
            .map(|t| t.root_to_local.matrix3.inverse().transpose())
            .collect();
        Ok(Self {
            animator,
            _prepared: prepared,
            targets,
            normal_maps,
            rest_pose_given,
        })
    }

    /// Faces of the surface the model sees (the proxy's, above the face budget).
    pub fn faces(&self) -> usize {
        self.animator.geometry().face_count()
    }

    /// The pose the mesh is taken to be modelled in.
    pub fn rest_pose(&self) -> &RestPose {
        self.animator.rest_pose()
    }

    /// What measuring the mesh's arms found (also when a pose was given).
    pub fn rest_estimate(&self) -> RestEstimate {
        self.animator.rest_estimate()
    }

    /// Whether the rest pose was given, not measured.
    pub fn rest_pose_given(&self) -> bool {
        self.rest_pose_given
    }

    /// Faces of the character's whole welded surface.
    pub fn surface_faces(&self) -> usize {
        self.animator.surface().faces.len()
    }

    /// Frames per window.
    pub fn window(&self) -> usize {
        self.animator.window()
    }

    /// Length of the pose features the model takes.
    #[cfg(test)]
    pub fn pose_dim(&self) -> usize {
        self.animator.pose_dim()
    }

    /// `M_t` of one motion frame, in the encoding the character's weights take.
    pub fn pose_features(&self, frame: &trj::motion::Frame) -> Vec<f32> {
        self.animator.pose_features(frame)
    }

    fn compute_window(&mut self, request: &WindowRequest) -> Result<Vec<FrameData>, String> {
        if request.reset {
            match request.causal {
                true => self.animator.reset_frames_at(request.phase),
                false => self.animator.reset(),
            }
            .map_err(|e| e.to_string())?;
        }
        if request.causal {
            // Every pose advances the residual state; only the newest is shown, so only
            // it is laid out for the meshes.
            let mut newest = None;
            for pose in &request.poses {
                newest = Some(self.animator.next_frame(pose).map_err(|e| e.to_string())?);
            }
            let root = request.roots.last().and_then(Option::as_ref);
            return Ok(newest.iter().map(|x| self.frame(x, root)).collect());
        }
        let canonical = self
            .animator
            .next_window(&request.poses)
            .map_err(|e| e.to_string())?;
        Ok(canonical
            .iter()
            .zip(&request.roots)
            .map(|(x, root)| self.frame(x, root.as_ref()))
            .collect())
    }

    /// One frame from the surface positions in the canonical frame.
    fn frame(&self, x: &[DVec3], root: Option<&RootTransform>) -> FrameData {
        let surface = self.animator.surface();
        let positions = self.animator.to_imported(x, root);
        let welded = vertex_normals(x, &surface.faces);
        let turn = root.map_or(glam::DQuat::IDENTITY, |r| r.orientation);
        let mut out = FrameData {
            positions: Vec::with_capacity(positions.len()),
            normals: Vec::with_capacity(positions.len()),
        };
        for (t, map) in self.targets.iter().zip(&self.normal_maps) {
            for i in t.range.clone() {
                let p = t.root_to_local.transform_point3(positions[i]);
                let n = surface
                    .normalization
                    .inverse_direction(turn * welded[surface.links[i].vertex as usize]);
                let n = (*map * n).normalize_or_zero();
                out.positions.push(p.to_array().map(|v| v as f32));
                out.normals.push(n.to_array().map(|v| v as f32));
            }
        }
        out
    }
}

/// The next window of one character.
pub(crate) struct WindowRequest {
    /// Motion generation the window belongs to (results of older generations are dropped).
    pub generation: u64,
    /// Timeline frame of the window's first frame.
    pub first_frame: u64,
    /// Pose features per frame.
    pub poses: Vec<Vec<f32>>,
    /// Root transform per frame (`None`: the pose only).
    pub roots: Vec<Option<RootTransform>>,
    /// Forget the residual state first (motion switch, seek, skip).
    pub reset: bool,
    /// Frames of a live source, each computed as soon as its pose is known (the causal
    /// mode), not as a window of a clip; only the newest comes back.
    pub causal: bool,
    /// With `reset` and `causal`: how many frames into its first window the character
    /// starts ([`Animator::reset_frames_at`]).
    pub phase: usize,
}

pub(crate) enum Job {
    Prepare {
        id: u64,
        entity: Entity,
        model: Arc<TrjModel>,
        mesh: TriMesh,
        options: PrepareOptions,
        face_budget: usize,
        targets: Vec<TargetSpace>,
        rest_pose: Option<RestPose>,
    },
    Window {
        id: u64,
        entity: Entity,
        character: Box<Character>,
        request: WindowRequest,
    },
    /// Holds the worker that takes it until the gate opens (or its sender is dropped): a
    /// test's stand-in for inference slower than any clock.
    #[cfg(test)]
    Hold(crossbeam_channel::Receiver<()>),
}

pub(crate) enum Outcome {
    Prepared {
        id: u64,
        entity: Entity,
        result: Result<Box<Character>, String>,
        elapsed: Duration,
    },
    Window {
        id: u64,
        entity: Entity,
        /// `None` when the worker panicked: the character's state cannot be trusted.
        character: Option<Box<Character>>,
        generation: u64,
        first_frame: u64,
        result: Result<Vec<FrameData>, String>,
        elapsed: Duration,
    },
}

fn panic_message(payload: Box<dyn std::any::Any + Send>) -> String {
    let text = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    format!("inference panicked: {text}")
}

fn run(job: Job, preparations: &Preparations) -> Outcome {
    let start = Instant::now();
    match job {
        Job::Prepare {
            id,
            entity,
            model,
            mesh,
            options,
            face_budget,
            targets,
            rest_pose,
        } => {
            let key = PreparationKey {
                model: Arc::as_ptr(&model) as usize,
                mesh,
                options,
                face_budget,
                rest_pose,
            };
            let result = catch_unwind(AssertUnwindSafe(|| {
                Character::prepare(preparations, model, key, targets)
            }))
            .unwrap_or_else(|p| Err(panic_message(p)))
            .map(Box::new);
            Outcome::Prepared {
                id,
                entity,
                result,
                elapsed: start.elapsed(),
            }
        }
        Job::Window {
            id,
            entity,
            mut character,
            request,
        } => {
            let result = catch_unwind(AssertUnwindSafe(|| character.compute_window(&request)));
            let (character, result) = match result {
                Ok(r) => (Some(character), r),
                Err(p) => (None, Err(panic_message(p))),
            };
            Outcome::Window {
                id,
                entity,
                character,
                generation: request.generation,
                first_frame: request.first_frame,
                result,
                elapsed: start.elapsed(),
            }
        }
        #[cfg(test)]
        Job::Hold(_) => unreachable!("the worker loop takes holds itself"),
    }
}

/// The worker threads and their two channels. Dropping it closes the job channel; each
/// worker finishes its current job and exits.
pub(crate) struct WorkerPool {
    jobs: Sender<Job>,
    pub results: Receiver<Outcome>,
    /// The preparations the workers share.
    pub preparations: Arc<Preparations>,
    /// The threads the jobs' networks and solves fan out on, one per core, below the
    /// game's threads (the workers hold it; kept here for the tests).
    #[cfg(test)]
    compute: Arc<rayon::ThreadPool>,
}

/// Puts the calling thread below the game's threads. A game's main thread must get its tick
/// even on a machine whose every core the workers keep busy; where the system refuses, the
/// thread runs at the normal priority.
fn lower_priority() {
    if let Err(e) =
        thread_priority::set_current_thread_priority(thread_priority::ThreadPriority::Min)
    {
        bevy::log::debug!("a TRJ worker thread keeps its priority: {e:?}");
    }
}

impl WorkerPool {
    pub fn new(threads: usize) -> std::io::Result<Self> {
        let (jobs, inbox) = unbounded::<Job>();
        let (outbox, results) = unbounded::<Outcome>();
        let preparations = Arc::new(Preparations::default());
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let compute = Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(cores)
                .thread_name(|i| format!("trj-compute-{i}"))
                .start_handler(|_| lower_priority())
                .build()
                .map_err(std::io::Error::other)?,
        );
        for i in 0..threads.max(1) {
            let inbox = inbox.clone();
            let outbox = outbox.clone();
            let preparations = preparations.clone();
            let compute = compute.clone();
            std::thread::Builder::new()
                .name(format!("trj-worker-{i}"))
                .spawn(move || {
                    lower_priority();
                    for job in inbox.iter() {
                        #[cfg(test)]
                        let job = match job {
                            Job::Hold(gate) => {
                                let _ = gate.recv();
                                continue;
                            }
                            job => job,
                        };
                        if outbox
                            .send(compute.install(|| run(job, &preparations)))
                            .is_err()
                        {
                            break;
                        }
                    }
                })?;
        }
        Ok(Self {
            jobs,
            results,
            preparations,
            #[cfg(test)]
            compute,
        })
    }

    /// Queues a job (never blocks: the channel is unbounded, and each character has at most
    /// one job queued or running).
    pub fn submit(&self, job: Job) {
        // The workers only stop when the pool itself is dropped.
        let _ = self.jobs.send(job);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::TrjWeights;
    use trj::mesh::shapes;

    fn receive(pool: &WorkerPool) -> Outcome {
        pool.results
            .recv_timeout(Duration::from_secs(300))
            .expect("the worker answers")
    }

    fn window(poses: usize, pose_dim: usize) -> WindowRequest {
        WindowRequest {
            generation: 1,
            first_frame: 0,
            poses: vec![vec![0.0; pose_dim]; poses],
            roots: vec![None; poses],
            reset: false,
            causal: false,
            phase: 0,
        }
    }

    /// The compute threads the jobs run on sit below the thread that made the pool (the
    /// game's), so a saturated machine still gives the main thread its tick.
    #[test]
    #[cfg(target_os = "linux")]
    fn jobs_run_below_the_games_threads() {
        // The thread's nice value, field 19 of its stat line (after the parenthesised name).
        let nice = || -> i64 {
            let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
            let after = &stat[stat.rfind(')').unwrap() + 2..];
            after.split(' ').nth(16).unwrap().parse().unwrap()
        };
        let pool = WorkerPool::new(1).unwrap();
        let ours = nice();
        let theirs = pool.compute.install(nice);
        assert!(
            theirs > ours,
            "compute threads at nice {theirs}, the caller at {ours}"
        );
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(pool.compute.current_num_threads(), cores);
    }

    /// A panic inside a job (here a target range past the mesh's vertices, a bug the
    /// plugin guards against elsewhere) comes back as an error with its message, the
    /// character's untrustworthy state is dropped, and the same worker takes the next job.
    #[test]
    fn a_panicking_job_is_reported_and_the_worker_goes_on() {
        let model = TrjWeights::shipped().model;
        let pool = WorkerPool::new(1).unwrap();
        let mesh = shapes::icosphere(1, 0.5);
        let n = mesh.positions.len();
        let entity = Entity::PLACEHOLDER;
        let prepare = |targets| Job::Prepare {
            id: 1,
            entity,
            model: model.clone(),
            mesh: mesh.clone(),
            options: PrepareOptions::default(),
            face_budget: 5_000,
            targets,
            rest_pose: None,
        };
        let space = |range| TargetSpace {
            range,
            root_to_local: DAffine3::IDENTITY,
        };
        let prepared = |outcome| match outcome {
            Outcome::Prepared { result, .. } => result.expect("prepares"),
            Outcome::Window { .. } => panic!("a window answered a preparation"),
        };
        pool.submit(prepare(vec![space(0..n + 10)]));
        let broken = prepared(receive(&pool));
        let pose_dim = broken.pose_dim();
        pool.submit(Job::Window {
            id: 1,
            entity,
            character: broken,
            request: window(4, pose_dim),
        });
        match receive(&pool) {
            Outcome::Window {
                character, result, ..
            } => {
                assert!(
                    character.is_none(),
                    "a panicked character is not handed back"
                );
                let e = result.unwrap_err();
                assert!(e.starts_with("inference panicked: "), "{e}");
                assert!(e.contains("index out of bounds"), "{e}");
            }
            Outcome::Prepared { .. } => panic!("a preparation answered a window"),
        }
        // The worker survived and computes the next character's window.
        pool.submit(prepare(vec![space(0..n)]));
        let good = prepared(receive(&pool));
        pool.submit(Job::Window {
            id: 1,
            entity,
            character: good,
            request: window(4, pose_dim),
        });
        match receive(&pool) {
            Outcome::Window {
                character, result, ..
            } => {
                assert!(character.is_some());
                let frames = result.unwrap();
                assert_eq!(frames.len(), 4);
                assert_eq!(frames[0].positions.len(), n);
            }
            Outcome::Prepared { .. } => panic!("a preparation answered a window"),
        }
    }
}
