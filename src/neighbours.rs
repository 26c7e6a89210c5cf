//! Geometry of the neighbour search, shared by the CPU reference ([`crate::reference::neighbors`])
//! and the GPU engine (`shaders/common.wgsl`, `shaders/grid.wgsl`, `shaders/neighbours.wgsl`).
//!
//! **Levels.** Under adaptivity `h` varies 4x and more; a single grid sized for the largest `h`
//! makes every small particle visit the whole neighbourhood of the largest one (35 candidates per
//! real neighbour on the adaptive dam break, 8,000 particles at 0.2 s). Particles are therefore
//! grouped into [`MAX_LEVELS`] levels by `h`: level `l` holds `h_min r^l <= h < h_min r^(l+1)`
//! with `r =` [`LEVEL_RATIO`] (the last level is open above). Each level has its own grid with
//! cells of `2 * 1.02 h_hi / CELLS_PER_RADIUS` (`R/2`) along `y` and `z` and
//! [`X_CELLS_PER_CELL`] times narrower along `x` (`R/8`), `h_hi` its largest `h`. A particle `a` looks for
//! neighbours of level `l` within `R = 2 max(h_a, h_hi)` (every pair `|x_a - x_b| < 2 max(h_a,
//! h_b)` is found), visiting only the cells of each row of the level's grid that the sphere of
//! radius `R` touches.
//!
//! **Buckets, not a dense grid.** A cell `(x, y, z)` of level `l` lives in bucket
//! `(x + row_hash(l, y, z)) mod T` of one table of `T` buckets (a power of two, from the particle
//! capacity: nothing is proportional to the domain). A row of cells is a contiguous range of
//! buckets (two when it wraps), so one row costs two offset reads. Cells of different rows that
//! share a bucket are told apart by recomputing the candidate's level and cell.
//!
//! **Order.** The visit order is (level, mirror, z, y, x, particle index): it does not depend on
//! `T` or on the hash, so the CPU and the GPU sum the same terms in the same order.
//!
//! **Chosen by measurement**, on lavapipe (llvmpipe, 2 CPU cores) for the GPU engine, which is the
//! product path, and on the CPU reference. CPU: one density gather with its grid build on two
//! snapshots of the adaptive dam break with 8,000 particles (`examples/neighbour_probe.rs`;
//! candidates are the particles of the visited cells, tested by distance):
//!
//! | scheme | t = 0.07 s: candidates / neighbour, ms | t = 0.2 s (h_max / h_min = 3.9) |
//! |---|---|---|
//! | one grid of `2.04 h_max`, rows culled | 10.0, 24.9 | 27.7, 44.5 |
//! | levels x1.26, cells `R/2` | 2.51, 30.8 | 2.51, 41.8 |
//! | levels x1.41, cells `R/2` | 2.59, 23.8 | 2.91, 30.8 |
//! | levels x2, cells `R/1.5` | 3.44, 17.3 | 5.58, 21.1 |
//! | **levels x2, cells `R/2` (chosen then; cubic cells)** | 2.73, 19.2 | 4.45, 23.4 |
//! | levels x2, cells `R/2.5` | 2.36, 23.2 | 3.84, 30.0 |
//!
//! GPU engine, steps/s of the bench (`--quick --only table1-6992,table2-19964,dam-break-8000`)
//! for cells `R/k`, levels x2, nested loops: k = 1: 8.71 / 5.56 / 7.20; k = 1.5: 10.66 / 7.03 /
//! 9.46; **k = 2: 10.44 / 7.58 / 10.14**; k = 2.5: 10.88 / 7.18 / 9.77; k = 3: 9.47 / 6.59 / 8.60.
//! On the CPU a row costs about ten candidates (a hash, a square root, two offset reads and
//! unpredictable branches), so finer levels and cells, which visit fewer candidates, are slower
//! there; on the GPU cells of `R/2` and `R/2.5` are equally fast and the fastest: `R/2` is chosen.
//!
//! **Measured again over a whole adaptive dam break** (8,000 particles, DFSPH, CPU snapshots at
//! t = 0.075 / 0.206 / 0.355 / 0.494 s with `h_max / h_min` 2.4 / 4.7 / 5.0 / 5.0; the candidates
//! are the same on both engines, the GPU steps/s are `bench --quick --no-cpu --only
//! dam-break-8000` on lavapipe, two interleaved rounds, WCSPH and DFSPH; the CPU ms are one
//! build and density gather at the last snapshot):
//!
//! | levels, cells | candidates / neighbour over the run | GPU WCSPH steps/s | GPU DFSPH steps/s | CPU ms |
//! |---|---|---|---|---|
//! | **4 x2, `R/2` (chosen then; cubic cells)** | 2.73, 4.10, 3.93, 4.21 | 3.23, 3.91 | 1.76, 2.24 | 61 |
//! | 6 x1.41, `R/2` | 2.59, 2.86, 2.80, 2.93 | 2.50, 3.31 | 1.54, 1.83 | 82 |
//! | 6 x1.41, `R/2.5` | 2.23, 2.48, 2.45, 2.57 | 2.59, 2.64 | 1.49, 1.71 | 112 |
//! | 6 x1.41, `R/3` | 2.00, 2.24, 2.23, 2.34 | 2.57, 2.04 | 1.79, 1.59 | 126 |
//! | 9 x1.26, `R/2` | 2.51, 2.49, 2.44, 2.52 | 1.77, 1.87 | 1.31, 1.29 | 108 |
//! | 9 x1.26, `R/2.5` | 2.16, 2.16, 2.14, 2.21 | 1.80, 1.64 | 1.50, 1.35 | 119 |
//!
//! Finer levels and cells bring the candidates below 2.5 at every stage (6 x1.41 with `R/3`, 9
//! x1.26 with `R/2.5`), but on lavapipe, which runs the passes on the same two CPU cores, each
//! level costs its rows' loop overhead and every such scheme is slower than the chosen one
//! (0.52-0.80x under WCSPH, 0.71-1.02x under DFSPH, whose solves walk pair lists). A GPU whose
//! gathers are bound by memory reads rather than by loop overhead may rank them the other way:
//! the level count and ratio are constants here ([`MAX_LEVELS`], [`LEVEL_RATIO`],
//! [`CELLS_PER_RADIUS`], and since the narrow cells below [`X_CELLS_PER_CELL`] and
//! [`TABLE_BUCKETS_PER_PARTICLE`]; the WGSL reads them from the generated prelude and works for any count up
//! to 16, the level's bits in [`cell_key`]:
//! with 6 levels x1.41 and `R/3` the lib tests and the GPU-against-reference contract tests pass,
//! counts exact), to be measured there.
//!
//! **Tried and not adopted: levels fitted to the distribution of `h`, and a model of the ways
//! below 2.5.** `h` clusters by mass (split children, the spawn mass, merges of 2 to 16). In the
//! adaptive dam break (8,000 particles, DFSPH, CPU snapshots at t = 0.06 / 0.17 / 0.36 / 0.50 s)
//! the spawn cluster sits just below `2 h_min`, at the top of level 0, so the children in that
//! level search a sphere sized for twice their `h`. Cutting the four levels at the gaps of a
//! histogram of `h` (64 bins of 1/16 octave from the float bits, a dynamic program over the cuts)
//! brought the CPU twin from 2.96 / 4.07 / 4.06 / 4.22 to 2.72 / 2.91 / 3.04 / 3.12 candidates per
//! neighbour, but it uses all four levels where the fixed ratio uses three, and every particle
//! visits the rows of every level: one build and density gather took 1.2-1.45x as long. Six fitted
//! levels gave 2.54-2.57 (cells `R/2`) and 2.19-2.27 (`R/2.5`) at 1.6-2x the time. The cost is in
//! rows: a large particle searching a fine level visits about `(2 h_a / cell)^2` of its rows. A
//! model of the search (`scripts/neighbour_model.py` on the t = 0.36 s snapshot: no wall mirrors,
//! the table simulated; per particle and per real neighbour): the scheme then chosen (cubic cells) 3.30 candidates,
//! 66 rows, 4.71 table slots; four fitted levels 2.47 candidates, 104 rows, 4.50 slots; a grid per
//! level that also holds the finer levels' particles (a particle searches its own level's grid and
//! the coarser levels only, so nobody searches finer cells) 2.89 candidates, 68 rows, 4.30 slots,
//! with 3.9 grid entries per particle; the same with cells of `R/8` along `x` alone (a row is still
//! one contiguous range, so rows are unchanged) and 8 buckets per entry: 2.41 candidates, 68 rows,
//! 3.31 slots. That last design reaches 2.5 with no more rows and fewer slots, for a grid build
//! about four times larger.
//!
//! **Narrow cells along `x` (built and chosen).** Of that design, the part that costs no grid
//! entries: cells [`X_CELLS_PER_CELL`] times narrower along `x` than along `y` and `z`. A row is
//! one contiguous run of buckets however many cells it holds (two offset reads), so the ends of
//! each row's span are cut finer without a single extra row; the rows then span more buckets, so
//! the table has [`TABLE_BUCKETS_PER_PARTICLE`] buckets per particle (was 2) to keep other rows'
//! particles out of them. Measured on the CPU twin (`neighbour_probe` on runner snapshots of the
//! adaptive dam break, 8,000 particles, DFSPH, t = 0.06 / 0.17 / 0.36 / 0.50 s, `h_max / h_min`
//! 3.1 / 4.7 / 5.0 / 5.0) and on lavapipe (ms per step summed over every pass's GPU timestamps,
//! `bench --quick --no-cpu --only dam-break-8000,table2-19964 --solver wcsph`, two rounds, the
//! builds interleaved; the machine drifted by up to 30% between rounds, so compare within a
//! round; a second set of rounds for the last two rows, with the chosen-cells-R/1.5 row's base 280, 208):
//!
//! | levels; cells `y, z`; cells `x`; buckets per particle | candidates / neighbour (CPU twin) | CPU ms (build + density) | GPU dam-break-8000 ms | GPU table2-19964 ms | bytes / particle |
//! |---|---|---|---|---|---|
//! | 4 x2; `R/2`; `R/2`; 2 (before) | 2.96, 4.07, 4.06, 4.22 | 28, 38, 41, 51 | 250, 270 | 461, 458 | 217 |
//! | **4 x2; `R/2`; `R/8`; 4 (chosen)** | **2.42, 3.32, 3.34, 3.50** | 26, 35, 39, 52 | 248, 259 | 440, 452 | 226 |
//! | 4 x2; `R/2`; `R/16`; 8 | 2.33, 3.19, 3.21, 3.37 | 29, 47, 52, 49 | 256, 249 | 461, 449 | 244 |
//! | 4 x2; `R/1.5`; `R/6`; 4 | 2.91, 3.94, 3.94, 4.15 | 22, 27, 33, 45 | 205, 244 | 438, 425 | 226 |
//! | 6 x1.41; `R/1.5`; `R/6`; 4 | 2.58, 2.77, 2.81, 2.84 | 28, 38, 45, 59 | 297, 303 | 441, 440 | 226 |
//! | 6 x1.41; `R/2`; `R/8`; 4 | 2.14, 2.33, 2.39, 2.41 | 44, 57, 65, 79 | 321, 312 | 445, 376 | 226 |
//! | 4 x2; `R/1.5`; `R/12`; 8 | 2.77, 3.74, 3.75, 3.97 | 25, 36, 39, 50 | 211, 241 | 468, 363 | 244 |
//! | 4 x2; `R/1.5`; `R/12`; 4 | 2.77, 3.74, 3.75, 3.97 | 26, 42, 48, 62 | 203, 231 | 451, 438 | 226 |
//!
//! The chosen cells visit 18-20% fewer candidates over the whole run at the same rows, the same
//! CPU time and 0.96-0.99x the GPU time (within this machine's noise); the bench's
//! `candidates_per_neighbour` (after its 30 `--quick` steps) goes from 2.67 to 2.16 on `dam-break-8000` and
//! from 2.39 to 1.91 on `table2-19964`. DFSPH (one round, `--solver dfsph`): the gather before
//! the solves 148 -> 145 ms, the step's passes 508 -> 505 ms. The only scheme at or below 2.5 at
//! every stage of the run is six levels x1.41 with these narrow cells, and on lavapipe it costs
//! 1.2x the GPU time of a dam-break step and 1.5x the CPU time (its rows: about 1.8x); since the
//! gathers step through the wall mirrors by a mask (`boundary_mirror_mask`), which saved the four
//! levels more than it saves the six their rows, 1.3-1.6x the gathers' time (docs/benchmarks.md). Cells of
//! `R/1.5` (fewest rows) were the fastest in some rounds and not in others; the level count,
//! ratio and cell shapes stay constants to be measured again on a hardware GPU.
//!
//! **Tried and not adopted: buckets ordered by `h`, left at the first particle out of reach.**
//! A small particle searching a coarser level visits rows laid out for the level's largest `h`;
//! with each bucket's slots ordered by `h` descending (then index) a search can leave a cell's
//! bucket at its first particle `b` whose cell is farther than `2 max(h_a, h_b)` (the rest are
//! no larger). Built in both twins (the first and last cells open outward, rows longer than the
//! table exempt); on the same four snapshots the CPU twin went from 2.42 / 3.32 / 3.34 / 3.50 to
//! 2.33 / 2.99 / 3.10 / 3.24 candidates per neighbour (`neighbour_probe`, ms of a build and
//! density gather 35 / 38 / 45 / 57 -> 31 / 42 / 54 / 67: the sort by `h` costs more than the
//! slots saved): the waste is mostly the cells' width along `y` and `z`, not the spread of `h`
//! within a level. Also tried: finding a candidate's cell by multiplying by a stored `1 / cell`
//! instead of dividing (three divisions per candidate): the same CPU time, and on lavapipe
//! 0.92-1.06x the GPU time of a step in three interleaved rounds (noise), so the division stays.

use bevy::math::{IVec3, UVec3, Vec3};
use bytemuck::{Pod, Zeroable};

use crate::kernel::SUPPORT;

/// Most levels (WGSL `NEIGHBOUR_LEVELS`): with [`LEVEL_RATIO`] they span `h_max / h_min` up to 8
/// before the last level is open-ended.
pub const MAX_LEVELS: usize = 4;
/// Ratio of `h` between consecutive levels.
pub const LEVEL_RATIO: f32 = 2.0;
/// Cells per search radius `2 h_hi` of a level (along `y` and `z`: the rows).
pub const CELLS_PER_RADIUS: f32 = 2.0;
/// Cells along `x` per cell along `y` and `z` (a power of two, so that `cell / X_CELLS_PER_CELL`
/// and the scaling by it are exact). A row of cells is one contiguous run of buckets whatever
/// its length, so narrower cells along `x` cut the candidates at the ends of each row without
/// adding rows; they take more buckets ([`TABLE_BUCKETS_PER_PARTICLE`]).
pub const X_CELLS_PER_CELL: u32 = 4;
/// Buckets of the neighbour table per particle (before rounding up to a power of two; WGSL
/// `neighbour_table_for`): a row spans about `X_CELLS_PER_CELL` times more buckets than cells
/// along `y`, and other rows' particles in those buckets are slots read for nothing.
pub const TABLE_BUCKETS_PER_PARTICLE: u32 = 4;
/// Slack on the cell size and the culling radius (covers the rounding of cell indices).
pub const CELL_SLACK: f32 = 1.02;
/// Most cells per axis of one level (2^20: a cell key packs into 64 bits; a level wider than
/// this gets wider cells).
pub const MAX_CELLS_PER_AXIS: u32 = 1 << 20;

// The narrow cells' scaling is exact only by a power of two; the neighbour grid's counting sort
// shares the binning's buffers, sized for the larger table, which the engine expects to be the
// neighbour table (the binning table has 2 buckets per particle).
const _: () = assert!(X_CELLS_PER_CELL.is_power_of_two() && TABLE_BUCKETS_PER_PARTICLE >= 2);

/// Buckets in a table for `n` particles: the power of two at or above `2 n` (at least 1,024;
/// WGSL `table_for`). The GPU allocates the table for its capacity and uses, each step, the
/// table for its live count, as the CPU twin does: the same bucket order on both.
pub fn table_size(n: u32) -> u32 {
    buckets_for(n, 2)
}

/// The power of two at or above `per_particle n`, at least 1,024 (WGSL `buckets_for`).
fn buckets_for(n: u32, per_particle: u32) -> u32 {
    (n as u64 * per_particle as u64).max(1024).next_power_of_two().min(1 << 31) as u32
}

/// Buckets in the neighbour table for `n` particles: the power of two at or above
/// [`TABLE_BUCKETS_PER_PARTICLE`]` n` (at least 1,024; WGSL `neighbour_table_for`). As for
/// [`table_size`], the GPU has room for its capacity and uses the table for its live count.
pub fn neighbour_table_size(n: u32) -> u32 {
    buckets_for(n, TABLE_BUCKETS_PER_PARTICLE)
}

/// One level of the search (mirror of the WGSL `NeighbourLevel`, 32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct NeighbourLevel {
    /// Lowest `h` of the level (m): `h_min r^l`.
    pub threshold: f32,
    /// Largest `h` of the level (m); 0 when the level is empty.
    pub h_hi: f32,
    /// Cell size (m) along `y` and `z`; along `x` cells are `cell / X_CELLS_PER_CELL` wide.
    pub cell: f32,
    /// Unused (alignment).
    pub _pad0: u32,
    /// Cells per axis (along `x`, of the narrow cells).
    pub dims: [u32; 3],
    /// Unused (alignment).
    pub _pad1: u32,
}

/// The levels of one grid build.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NeighbourLevels {
    /// Per level; empty levels have `h_hi == 0`.
    pub levels: [NeighbourLevel; MAX_LEVELS],
}

impl NeighbourLevels {
    /// The thresholds from the smallest `h` (the same multiplications as `setup_levels` in
    /// `shaders/grid.wgsl`, so both engines put every particle into the same level).
    pub fn from_h_min(h_min: f32) -> Self {
        let mut levels = [NeighbourLevel::default(); MAX_LEVELS];
        let mut t = h_min;
        for level in &mut levels {
            level.threshold = t;
            t *= LEVEL_RATIO;
        }
        Self { levels }
    }

    /// The level of a particle with smoothing length `h`.
    #[inline]
    pub fn level_of(&self, h: f32) -> usize {
        let mut l = 0;
        while l + 1 < MAX_LEVELS && h >= self.levels[l + 1].threshold {
            l += 1;
        }
        l
    }

    /// Cell size and dims of every non-empty level, once `h_hi` is known (`setup_grid`).
    pub fn finish(&mut self, extent: Vec3) {
        for level in &mut self.levels {
            if level.h_hi > 0.0 {
                let (cell, dims) = level_cells(level.h_hi, extent);
                level.cell = cell;
                level.dims = dims.to_array();
            }
        }
    }
}

/// Cell size (along `y` and `z`) and dims of a level whose largest `h` is `h_hi` over a domain
/// of `extent`.
pub fn level_cells(h_hi: f32, extent: Vec3) -> (f32, UVec3) {
    let mut cell = (SUPPORT * h_hi * CELL_SLACK / CELLS_PER_RADIUS).max(1e-6);
    let needed = extent * x_scale() / MAX_CELLS_PER_AXIS as f32;
    cell = cell.max(needed.x.max(needed.y).max(needed.z));
    let dims = (extent / cell_sizes(cell)).ceil().as_uvec3().clamp(UVec3::ONE, UVec3::splat(MAX_CELLS_PER_AXIS));
    (cell, dims)
}

/// `(X_CELLS_PER_CELL, 1, 1)`: cells per unit of `cell` along each axis.
#[inline]
pub fn x_scale() -> Vec3 {
    Vec3::new(X_CELLS_PER_CELL as f32, 1.0, 1.0)
}

/// The sizes of a level's cells along each axis: `(cell / X_CELLS_PER_CELL, cell, cell)`.
#[inline]
pub fn cell_sizes(cell: f32) -> Vec3 {
    Vec3::new(cell / X_CELLS_PER_CELL as f32, cell, cell)
}

/// `floor(v)` as an integer, without a call into libm (`f32::floor` is one on targets without
/// SSE4.1, and the neighbour search takes millions per step); exact for `|v| < 2^31`.
#[inline]
pub fn floor_i32(v: f32) -> i32 {
    let t = v as i32;
    if (t as f32) > v { t - 1 } else { t }
}

/// Cell of a point in a level: `floor((x - origin) / cell_sizes(cell))`, clamped into the
/// level's dims.
#[inline]
pub fn cell_of(x: Vec3, origin: Vec3, level: &NeighbourLevel) -> UVec3 {
    let v = (x - origin) / cell_sizes(level.cell);
    let c = IVec3::new(floor_i32(v.x), floor_i32(v.y), floor_i32(v.z));
    let dims = UVec3::from_array(level.dims).as_ivec3();
    c.clamp(IVec3::ZERO, dims - IVec3::ONE).as_uvec3()
}

/// A cell's identity as one number: `level << 60 | z << 40 | y << 20 | x` (the row is
/// `key >> 20`).
#[inline]
pub fn cell_key(level: u32, c: UVec3) -> u64 {
    (level as u64) << 60 | (c.z as u64) << 40 | (c.y as u64) << 20 | c.x as u64
}

/// Chris Wellons' `lowbias32` integer hash (WGSL `hash_u32`, same wrapping arithmetic).
#[inline]
pub fn hash_u32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Where row `(y, z)` of level `l` starts in the table (before adding `x` and wrapping): one
/// `lowbias32` round over a multiply-xor of the three (a row costs one hash).
#[inline]
pub fn row_hash(level: u32, y: u32, z: u32) -> u32 {
    hash_u32(y.wrapping_mul(0x9e37_79b1) ^ z.wrapping_mul(0x85eb_ca77) ^ level.wrapping_mul(0xc2b2_ae3d))
}

/// Bucket of cell `c` of level `l` in a table of `table` (a power of two) buckets.
#[inline]
pub fn bucket(level: u32, c: UVec3, table: u32) -> u32 {
    c.x.wrapping_add(row_hash(level, c.y, c.z)) & (table - 1)
}

/// The rows and row spans of a level's grid that a sphere touches (the query of one level and
/// one mirror; the same arithmetic inline in `for_each_neighbour`, `shaders/neighbours.wgsl`).
/// Culling only needs to be conservative: cells it keeps that hold no neighbour cost candidates,
/// not accuracy.
#[derive(Clone, Copy, Debug)]
pub struct SphereRows {
    /// Centre relative to the grid origin, in units of `cell` (the `y` and `z` cells).
    p: Vec3,
    /// Radius (with [`CELL_SLACK`]) squared, in cells squared.
    r2: f32,
    /// Rows that may be touched: `lo.y..=hi.y` by `lo.z..=hi.z` (`x`: the first narrow cell).
    pub lo: IVec3,
    /// See `lo`.
    pub hi: IVec3,
    x_max: i32,
}

impl SphereRows {
    /// The query of the sphere `(q, radius)` in `level` of a grid at `origin`. `q` may lie
    /// outside the domain (a mirror image).
    #[inline]
    pub fn new(q: Vec3, origin: Vec3, level: &NeighbourLevel, radius: f32) -> Self {
        let inv = 1.0 / level.cell;
        let p = (q - origin) * inv;
        let r = radius * CELL_SLACK * inv;
        let floor = |v: Vec3| IVec3::new(floor_i32(v.x), floor_i32(v.y), floor_i32(v.z));
        let dims = UVec3::from_array(level.dims).as_ivec3();
        let lo = floor((p - Vec3::splat(r)) * x_scale()).max(IVec3::ZERO);
        let hi = floor((p + Vec3::splat(r)) * x_scale()).min(dims - IVec3::ONE);
        Self { p, r2: r * r, lo, hi, x_max: dims.x - 1 }
    }

    /// Squared distance (in cells) from the centre to slab `k..k+1` of one axis.
    #[inline]
    pub fn slab2(p: f32, k: i32) -> f32 {
        let d = (k as f32 - p).max(p - (k + 1) as f32).max(0.0);
        d * d
    }

    /// The (narrow) cells `x0..=x1` of row `(y, z)` the sphere touches, given `slab2` of the
    /// row's `y` and `z` (computed once per `y` and per `z`), or `None`.
    #[inline]
    pub fn span(&self, dy2: f32, dz2: f32) -> Option<(i32, i32)> {
        let d2 = dy2 + dz2;
        if d2 >= self.r2 {
            return None;
        }
        let w = (self.r2 - d2).sqrt();
        let xs = X_CELLS_PER_CELL as f32;
        let x0 = floor_i32((self.p.x - w) * xs).max(self.lo.x);
        let x1 = floor_i32((self.p.x + w) * xs).min(self.x_max);
        (x0 <= x1).then_some((x0, x1))
    }

    /// The centre, in units of `cell` (not of the narrow cells along `x`).
    pub fn centre(&self) -> Vec3 {
        self.p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_i32_is_floor() {
        for v in [0.0f32, -0.0, 0.5, -0.5, 1.0, -1.0, 2.999_999_8, -2.999_999_8, 1e6 + 0.5, -1e6 - 0.5, 7.0, -7.0] {
            assert_eq!(floor_i32(v), v.floor() as i32, "{v}");
        }
    }

    #[test]
    fn levels_split_h_by_the_ratio() {
        // Written for any level count and ratio (the constants are chosen by measurement).
        let levels = NeighbourLevels::from_h_min(0.01);
        let t = |l: usize| levels.levels[l].threshold;
        assert_eq!(t(0), 0.01);
        assert!((t(2) - 0.01 * LEVEL_RATIO * LEVEL_RATIO).abs() < 1e-6);
        assert_eq!(levels.level_of(0.01), 0);
        assert_eq!(levels.level_of(t(1) * 0.999), 0);
        assert_eq!(levels.level_of(t(1)), 1);
        assert_eq!(levels.level_of(t(2) * 0.999), 1);
        assert_eq!(levels.level_of(t(2) * 1.001), 2);
        assert_eq!(levels.level_of(1.0), MAX_LEVELS - 1);
    }

    #[test]
    fn cells_are_narrower_along_x_and_the_table_follows_the_count() {
        let (cell, dims) = level_cells(0.01, Vec3::splat(1.0));
        assert_eq!(cell, SUPPORT * 0.01 * CELL_SLACK / CELLS_PER_RADIUS);
        assert_eq!(dims.x.div_ceil(X_CELLS_PER_CELL), dims.y, "{dims}");
        assert_eq!(cell_sizes(cell).x * X_CELLS_PER_CELL as f32, cell, "exact: a power of two");
        let level = NeighbourLevel { cell, dims: dims.to_array(), h_hi: 0.01, ..Default::default() };
        // A point 0.3 cells from the origin along each axis is in narrow cell floor(0.3 * 4) = 1
        // along x when the cells are four to a cell (and in the first along y and z).
        let c = cell_of(Vec3::splat(cell * 0.3), Vec3::ZERO, &level);
        assert_eq!(c, UVec3::new((0.3 * X_CELLS_PER_CELL as f32) as u32, 0, 0));
        // A domain too wide for 2^20 narrow cells of the wanted size gets wider cells, so that
        // every point's x cell fits the key's 20 bits without the clamp.
        let extent = Vec3::new(1000.0, 1.0, 1.0);
        let (wide_cell, wide) = level_cells(1e-4, extent);
        assert!(wide_cell > SUPPORT * 1e-4 * CELL_SLACK / CELLS_PER_RADIUS);
        assert!((extent.x / cell_sizes(wide_cell).x).ceil() <= MAX_CELLS_PER_AXIS as f32, "{wide}");
        for n in [0, 1, 255, 256, 257, 1000, 1 << 20] {
            let t = neighbour_table_size(n);
            assert!(t.is_power_of_two() && t >= 1024 && t as u64 >= TABLE_BUCKETS_PER_PARTICLE as u64 * n as u64, "{n} -> {t}");
            assert!(t <= 1024.max(2 * TABLE_BUCKETS_PER_PARTICLE * n), "{n} -> {t}");
        }
    }

    #[test]
    fn a_row_is_contiguous_in_the_table() {
        let t = table_size(1000);
        assert!(t.is_power_of_two() && t >= 2000);
        let b0 = bucket(2, UVec3::new(10, 7, 3), t);
        for x in 11..40 {
            assert_eq!(bucket(2, UVec3::new(x, 7, 3), t), (b0 + x - 10) & (t - 1));
        }
        // Other rows and levels land elsewhere.
        assert_ne!(row_hash(2, 7, 3), row_hash(2, 8, 3));
        assert_ne!(row_hash(2, 7, 3), row_hash(3, 7, 3));
    }

    #[test]
    fn row_spans_cover_the_sphere() {
        let mut levels = NeighbourLevels::from_h_min(0.01);
        levels.levels[0].h_hi = 0.0125;
        levels.finish(Vec3::splat(1.0));
        let level = levels.levels[0];
        let q = Vec3::new(0.5, 0.5, 0.5);
        let r = 0.025;
        let mut s = 5u64;
        for _ in 0..2000 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let d = Vec3::new((s >> 40) as f32, (s >> 20 & 0xfffff) as f32, (s & 0xfffff) as f32) / Vec3::new(16777216.0, 1048576.0, 1048576.0);
            let p = q + (d - 0.5) * 2.0 * r;
            if p.distance(q) >= r {
                continue;
            }
            let c = cell_of(p, Vec3::ZERO, &level).as_ivec3();
            let rows = SphereRows::new(q, Vec3::ZERO, &level, r);
            let pc = rows.centre();
            let (x0, x1) = rows.span(SphereRows::slab2(pc.y, c.y), SphereRows::slab2(pc.z, c.z)).expect("row touched");
            assert!(x0 <= c.x && c.x <= x1, "{p}");
            assert!(c.y >= rows.lo.y && c.y <= rows.hi.y && c.z >= rows.lo.z && c.z <= rows.hi.z);
        }
    }
}
