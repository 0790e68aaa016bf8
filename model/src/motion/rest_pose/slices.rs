//! Arms found in slices of a mesh's surface, for characters whose proportions the stick
//! figure does not fit (big heads, short bodies, arms hanging down).
//!
//! The surface is sampled onto a grid of cells and cut into layers, one cell thick, across
//! an axis; each layer's filled cells fall into blobs (8-connected), and blobs of
//! neighbouring layers that touch are linked. A run follows a limb from layer to layer
//! through the blobs it touches, until it ends in empty space, grows too wide, or runs into
//! a blob that something else leads into:
//!
//! - hanging, in horizontal layers from the top down: from a blob that parts from the side
//!   of a larger body going on across the middle (the armpit; legs part from a crotch with
//!   nothing going on between them, or inside a skirt, not beside it);
//! - held out, in layers across X from the side inwards: from a blob with nothing further
//!   out (the hand), in until it grows thick (the shoulder).
//!
//! The run's centres trace the arm's axis. Nothing here knows where a shoulder is, so a
//! head as wide as the shoulders, or wider, does not matter.

use glam::DVec3;

/// Cells across the mesh's height: about 1.8 cm on a 1.7 m character, finer than the gap
/// between a hanging arm and the body, coarse enough to close a low-poly surface.
const CELLS_PER_HEIGHT: f64 = 96.0;

/// The most cells the grid may have (a mesh far wider than tall gets coarser cells; a
/// character 1.7 m tall has 200 000 to 400 000).
const MAX_CELLS: f64 = 4.0e6;

/// A mesh's surface on a grid of cubic cells.
pub(super) struct Grid {
    /// The mesh's bounds.
    lo: DVec3,
    hi: DVec3,
    origin: DVec3,
    cell: f64,
    size: [usize; 3],
    filled: Vec<bool>,
}

impl Grid {
    /// The cells the faces pass through; `None` for an empty or flat mesh. Faces with an
    /// index out of range are left out.
    pub(super) fn of_surface(positions: &[DVec3], faces: &[[u32; 3]]) -> Option<Self> {
        let (lo, hi) = crate::mesh::bounds(positions)?;
        let extent = hi - lo;
        if !(extent.is_finite() && extent.y > 0.0) {
            return None;
        }
        let cells = |cell: f64| (extent / cell).ceil() + 3.0;
        let mut cell = extent.y / CELLS_PER_HEIGHT;
        while cells(cell).element_product() > MAX_CELLS {
            cell *= 1.25;
        }
        let origin = lo - DVec3::splat(cell);
        let size = cells(cell).to_array().map(|n| n as usize);
        let mut grid = Self {
            lo,
            hi,
            origin,
            cell,
            size,
            filled: vec![false; size[0] * size[1] * size[2]],
        };
        for face in faces {
            let Some([a, b, c]) = face
                .iter()
                .map(|&k| positions.get(k as usize).copied())
                .collect::<Option<Vec<_>>>()
                .and_then(|v| <[DVec3; 3]>::try_from(v).ok())
            else {
                continue;
            };
            // Samples at most half a cell apart along both edges from `a` leave no cell of
            // the face out (and a sliver gets few).
            let steps = |e: DVec3| (2.0 * e.length() / cell).ceil().clamp(1.0, 4096.0) as usize;
            let (m, n) = (steps(b - a), steps(c - a));
            for i in 0..=m {
                let s = i as f64 / m as f64;
                // The samples of this row with s + t <= 1.
                let last = ((1.0 - s) * n as f64 + 1e-9).floor() as usize;
                for j in 0..=last {
                    grid.fill(a + (b - a) * s + (c - a) * (j as f64 / n as f64));
                }
            }
        }
        Some(grid)
    }

    /// The mesh's height.
    pub(super) fn height(&self) -> f64 {
        self.hi.y - self.lo.y
    }

    /// The height of the mesh's lowest point.
    pub(super) fn floor(&self) -> f64 {
        self.lo.y
    }

    fn fill(&mut self, p: DVec3) {
        let i = ((p - self.origin) / self.cell).floor();
        if i.min_element() >= 0.0 {
            let [x, y, z] = i.to_array().map(|v| v as usize);
            if x < self.size[0] && y < self.size[1] && z < self.size[2] {
                self.filled[(x * self.size[1] + y) * self.size[2] + z] = true;
            }
        }
    }

    fn filled(&self, [x, y, z]: [usize; 3]) -> bool {
        self.filled[(x * self.size[1] + y) * self.size[2] + z]
    }

    /// The centre of cell `index` along `axis`.
    fn centre(&self, axis: usize, index: usize) -> f64 {
        self.origin[axis] + (index as f64 + 0.5) * self.cell
    }

    /// The layers across `axis` (0 for X, 1 for Y), in order of increasing coordinate, each
    /// cut into blobs.
    pub(super) fn layers(&self, axis: usize) -> Vec<Layer> {
        let (u, v) = if axis == 0 { (1, 2) } else { (0, 2) };
        let (nu, nv) = (self.size[u], self.size[v]);
        (0..self.size[axis])
            .map(|t| {
                let at = |a: usize, b: usize| {
                    let mut c = [0; 3];
                    c[axis] = t;
                    c[u] = a;
                    c[v] = b;
                    self.filled(c)
                };
                let mut label = vec![usize::MAX; nu * nv];
                let mut blobs = Vec::new();
                for start in 0..nu * nv {
                    if label[start] != usize::MAX || !at(start / nv, start % nv) {
                        continue;
                    }
                    let id = blobs.len();
                    let mut cells = vec![start];
                    label[start] = id;
                    let mut next = 0;
                    while next < cells.len() {
                        let (a, b) = (cells[next] / nv, cells[next] % nv);
                        next += 1;
                        for (da, db) in NEIGHBOURS {
                            let (Some(a2), Some(b2)) =
                                (a.checked_add_signed(da), b.checked_add_signed(db))
                            else {
                                continue;
                            };
                            if a2 < nu && b2 < nv && label[a2 * nv + b2] == usize::MAX && at(a2, b2)
                            {
                                label[a2 * nv + b2] = id;
                                cells.push(a2 * nv + b2);
                            }
                        }
                    }
                    let points: Vec<[f64; 2]> = cells
                        .iter()
                        .map(|&k| [self.centre(u, k / nv), self.centre(v, k % nv)])
                        .collect();
                    blobs.push(Blob::of(&points));
                }
                Layer {
                    at: self.centre(axis, t),
                    blobs,
                    label,
                    columns: nv,
                }
            })
            .collect()
    }
}

/// The 8 neighbours of a cell in a layer.
const NEIGHBOURS: [(isize, isize); 8] = [
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, -1),
    (0, 1),
    (1, -1),
    (1, 0),
    (1, 1),
];

/// One layer of cells across an axis.
pub(super) struct Layer {
    /// The layer's coordinate along the axis.
    pub(super) at: f64,
    /// Its blobs.
    pub(super) blobs: Vec<Blob>,
    /// The blob of each cell (`usize::MAX`: empty), row-major over the layer's two axes.
    label: Vec<usize>,
    columns: usize,
}

impl Layer {
    /// Pairs `(blob here, blob of next)` of blobs that touch (share a cell or a neighbour
    /// of one, seen along the axis).
    pub(super) fn links(&self, next: &Layer) -> Vec<(usize, usize)> {
        let mut pairs = Vec::new();
        let rows = self.label.len() / self.columns.max(1);
        for (k, &here) in self.label.iter().enumerate() {
            if here == usize::MAX {
                continue;
            }
            let (a, b) = (k / self.columns, k % self.columns);
            for (da, db) in NEIGHBOURS.iter().chain(&[(0, 0)]) {
                let (Some(a2), Some(b2)) = (a.checked_add_signed(*da), b.checked_add_signed(*db))
                else {
                    continue;
                };
                if a2 < rows && b2 < self.columns {
                    let there = next.label[a2 * self.columns + b2];
                    if there != usize::MAX {
                        pairs.push((here, there));
                    }
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        pairs
    }
}

/// A connected set of filled cells in a layer, in the layer's two coordinates `(u, v)`:
/// `(y, z)` for layers across X, `(x, z)` across Y.
#[derive(Debug, Clone, Copy)]
pub(super) struct Blob {
    /// Cells in it.
    pub(super) cells: usize,
    /// The mean of its cell centres.
    pub(super) centre: [f64; 2],
    /// The smallest coordinates of its cells.
    pub(super) min: [f64; 2],
    /// The largest.
    pub(super) max: [f64; 2],
}

impl Blob {
    fn of(points: &[[f64; 2]]) -> Self {
        let n = points.len() as f64;
        let mut blob = Self {
            cells: points.len(),
            centre: [0.0; 2],
            min: [f64::INFINITY; 2],
            max: [f64::NEG_INFINITY; 2],
        };
        for p in points {
            for (i, &c) in p.iter().enumerate() {
                blob.centre[i] += c / n;
                blob.min[i] = blob.min[i].min(c);
                blob.max[i] = blob.max[i].max(c);
            }
        }
        blob
    }

    /// The blobs' cells together.
    fn union<'a>(blobs: impl Iterator<Item = &'a Blob>) -> Blob {
        let mut all = Blob {
            cells: 0,
            centre: [0.0; 2],
            min: [f64::INFINITY; 2],
            max: [f64::NEG_INFINITY; 2],
        };
        for b in blobs {
            for i in 0..2 {
                all.centre[i] += b.centre[i] * b.cells as f64;
                all.min[i] = all.min[i].min(b.min[i]);
                all.max[i] = all.max[i].max(b.max[i]);
            }
            all.cells += b.cells;
        }
        for c in &mut all.centre {
            *c /= all.cells.max(1) as f64;
        }
        all
    }

    /// Its size along each of its coordinates.
    pub(super) fn extent(&self) -> [f64; 2] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1]]
    }
}

/// A limb followed through layers: from where it starts (a free end, or where it leaves a
/// body) to where it ends in empty space or runs into something it cannot be.
#[derive(Debug, Clone)]
pub(super) struct Run {
    /// The axis its layers are across (0 for X, 1 for Y).
    pub(super) along: usize,
    /// The centre of the run's cells in each layer, in 3-D, in slicing order.
    pub(super) path: Vec<DVec3>,
    /// Whether it ends against something (a body it meets), not in empty space.
    pub(super) meets: bool,
}

/// Which side of the middle (`x = 0`) a blob of horizontal layers lies on: `0` for +X,
/// `1` for -X, `None` across it.
fn side_of(b: &Blob) -> Option<usize> {
    if b.min[0] > 0.0 {
        Some(0)
    } else if b.max[0] < 0.0 {
        Some(1)
    } else {
        None
    }
}

/// Runs hanging down beside a larger body that goes on across the middle, per side
/// (`[+X, -X]`): an arm hanging down, in horizontal layers from the top. Legs leave a
/// crotch with nothing going on in the middle, or inside a skirt, not beside it. A run
/// stops where its cells would reach across the middle or grow wider than `thick`.
pub(super) fn hanging(grid: &Grid, thick: f64) -> [Vec<Run>; 2] {
    let mut layers = grid.layers(1);
    layers.reverse();
    let margin = grid.cell;
    let central = |b: &Blob| b.min[0] < -margin && b.max[0] > margin;
    let layers: Vec<&Layer> = layers.iter().collect();
    follow(
        &layers,
        1,
        |blobs, parents, siblings, b| {
            let blob = &blobs[b];
            let side = side_of(blob)?;
            // (A body larger than the arm: a skirt's flap in front of the legs is not one.)
            let beside = |c: &Blob| {
                c.cells >= blob.cells
                    && match side {
                        0 => blob.centre[0] > c.max[0],
                        _ => blob.centre[0] < c.min[0],
                    }
            };
            let splits = parents.len() == 1
                && siblings
                    .iter()
                    .any(|&c| c != b && central(&blobs[c]) && beside(&blobs[c]));
            splits.then_some(side)
        },
        |cells| {
            let (lo, hi) = (cells.min[0], cells.max[0]);
            (lo > 0.0 || hi < 0.0) && cells.extent()[0].max(cells.extent()[1]) <= thick
        },
        |c, y| DVec3::new(c[0], y, c[1]),
    )
}

/// Runs held out sideways, per side (`[+X, -X]`): from a blob with nothing further out
/// (a hand) in, through layers across X, until its cells grow wider than `thin` (the
/// shoulder) or reach the middle.
pub(super) fn held_out(grid: &Grid, thin: f64) -> [Vec<Run>; 2] {
    let layers = grid.layers(0);
    let mut found = [Vec::new(), Vec::new()];
    for (side, sign) in [(0usize, 1.0), (1, -1.0)] {
        let mut outside: Vec<&Layer> = layers.iter().filter(|l| sign * l.at > 0.0).collect();
        if side == 0 {
            outside.reverse();
        }
        let [mine, _] = follow(
            &outside,
            0,
            |_, parents, _, _| parents.is_empty().then_some(0),
            |cells| cells.extent()[0].max(cells.extent()[1]) <= thin,
            |c, x| DVec3::new(x, c[0], c[1]),
        );
        found[side] = mine;
    }
    found
}

/// Follows runs through `layers` in order. A blob starts a run (on the side `starts`
/// names) when nothing in the layer before leads into it and `starts` accepts it, given
/// the layer's blobs, the blob's parents in the layer before, their other children, and the
/// blob. A run goes on into every blob its blobs touch in the next layer, as long as
/// `keeps` accepts their cells together and nothing else leads into them; runs that come
/// together (fingers into a hand) go on as the longest.
fn follow(
    layers: &[&Layer],
    along: usize,
    starts: impl Fn(&[Blob], &[usize], &[usize], usize) -> Option<usize>,
    keeps: impl Fn(&Blob) -> bool,
    to_3d: impl Fn([f64; 2], f64) -> DVec3,
) -> [Vec<Run>; 2] {
    let mut done: [Vec<Run>; 2] = [Vec::new(), Vec::new()];
    // Runs open in the current layer: (its blobs, side, run).
    let mut open: Vec<(Vec<usize>, usize, Run)> = Vec::new();
    let mut previous: Option<&Layer> = None;
    for &layer in layers {
        let (mut children, mut parents) = (Vec::new(), vec![Vec::new(); layer.blobs.len()]);
        if let Some(upper) = previous {
            children = vec![Vec::new(); upper.blobs.len()];
            for (a, b) in upper.links(layer) {
                children[a].push(b);
                parents[b].push(a);
            }
        }
        // Each open run's blobs in this layer; runs that share one go on as one, the
        // longest (the fingers' runs as the arm's).
        let mut next: Vec<(Vec<usize>, usize, Run)> = Vec::new();
        let mut followed = vec![false; children.len()];
        for &b in open.iter().flat_map(|(blobs, _, _)| blobs) {
            followed[b] = true;
        }
        for (blobs, side, mut run) in open.drain(..) {
            let mut reached: Vec<usize> = blobs.iter().flat_map(|&b| children[b].clone()).collect();
            if reached.is_empty() {
                done[side].push(run);
                continue;
            }
            // Running into something no run follows (the torso, another limb) ends it.
            if reached
                .iter()
                .any(|&c| parents[c].iter().any(|&p| !followed[p]))
            {
                run.meets = true;
                done[side].push(run);
                continue;
            }
            let mut entry = (std::mem::take(&mut reached), side, run);
            while let Some(k) = next
                .iter()
                .position(|(theirs, _, _)| theirs.iter().any(|c| entry.0.contains(c)))
            {
                let (theirs, their_side, other) = next.swap_remove(k);
                entry.0.extend(theirs);
                if other.path.len() > entry.2.path.len() {
                    (entry.1, entry.2) = (their_side, other);
                }
            }
            entry.0.sort_unstable();
            entry.0.dedup();
            next.push(entry);
        }
        for (blobs, side, mut run) in next {
            let cells = Blob::union(blobs.iter().map(|&b| &layer.blobs[b]));
            if keeps(&cells) {
                run.path.push(to_3d(cells.centre, layer.at));
                open.push((blobs, side, run));
            } else {
                run.meets = true;
                done[side].push(run);
            }
        }
        for (b, blob) in layer.blobs.iter().enumerate() {
            if open.iter().any(|(bs, _, _)| bs.contains(&b)) {
                continue;
            }
            let siblings: Vec<usize> = parents[b]
                .iter()
                .flat_map(|&p| children[p].clone())
                .collect();
            if let Some(side) =
                starts(&layer.blobs, &parents[b], &siblings, b).filter(|_| keeps(blob))
            {
                open.push((
                    vec![b],
                    side,
                    Run {
                        along,
                        path: vec![to_3d(blob.centre, layer.at)],
                        meets: false,
                    },
                ));
            }
        }
        previous = Some(layer);
    }
    for (_, side, run) in open {
        done[side].push(run);
    }
    done
}

impl Run {
    /// The run's axis, pointing the way it runs (least squares through its centres, against
    /// the coordinate it is sliced along), and the axes of its first and second halves.
    /// `None` for a run too short to tell (under 6 layers).
    pub(super) fn axes(&self) -> Option<[DVec3; 3]> {
        if self.path.len() < 6 {
            return None;
        }
        let half = self.path.len() / 2;
        Some([
            line_direction(&self.path, self.along)?,
            line_direction(&self.path[..half], self.along)?,
            line_direction(&self.path[half..], self.along)?,
        ])
    }
}

/// The direction of the least-squares line through `points` as a function of their
/// coordinate `along`, pointing from the first point towards the last. `None` when the
/// points do not spread along it.
fn line_direction(points: &[DVec3], along: usize) -> Option<DVec3> {
    let n = points.len() as f64;
    let mean = points.iter().copied().sum::<DVec3>() / n;
    let t = |p: &DVec3| p[along] - mean[along];
    let spread: f64 = points.iter().map(|p| t(p) * t(p)).sum();
    if spread.is_nan() || spread <= 0.0 {
        return None;
    }
    // The slope of every coordinate against `along` (1 for `along` itself).
    let slope = points.iter().map(|p| (*p - mean) * t(p)).sum::<DVec3>() / spread;
    let run = points[points.len() - 1][along] - points[0][along];
    (slope * run.signum()).try_normalize()
}
