//! CPU twin of the render grid build (`shaders/render_grid.wgsl`) and of the ray cast in the
//! metaball material (`shaders/metaball.wgsl`): the oracle the image tests compare the GPU with.

use bevy::math::{IVec3, Vec3};

use super::grid::{bucket, GpuRenderGrid};
use super::material::GpuMetaballParams;

const FAR: f32 = 3.4e38;

/// A render grid on the CPU: the same buckets, starts and entries as the GPU's (entries in a
/// bucket may come in another order there: the GPU scatters with atomics).
pub struct CpuRenderGrid {
    /// The grid's uniform.
    pub grid: GpuRenderGrid,
    /// First entry of each bucket (`buckets + 1`).
    pub starts: Vec<u32>,
    /// Item indices by bucket.
    pub entries: Vec<u32>,
    /// `(position, radius)` per item.
    pub items: Vec<[f32; 4]>,
    /// The items' bounding box (`count_items`' bounds; `None` without items).
    pub bounds: Option<(Vec3, Vec3)>,
}

/// The bracket of one ray (see `Bracket` in metaball.wgsl).
#[derive(Clone, Copy, Debug)]
pub struct RayBracket {
    /// First entry into a support sphere `S_p`.
    pub t_low: f32,
    /// Radius of that sphere.
    pub r_low: f32,
    /// First entry into an inner sphere `S'_p`.
    pub t_high: f32,
}

impl CpuRenderGrid {
    /// Builds the grid of `items` like `count_items` / scan / `scatter_items`: each item in the
    /// bucket of every cell its sphere overlaps, once per bucket.
    pub fn build(grid: GpuRenderGrid, items: Vec<[f32; 4]>) -> Self {
        let buckets = grid.buckets as usize;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); buckets];
        let mut seen = Vec::new();
        for (i, item) in items.iter().enumerate() {
            let (lo, hi) = cell_range(&grid, item);
            seen.clear();
            for z in lo.z..=hi.z {
                for y in lo.y..=hi.y {
                    for x in lo.x..=hi.x {
                        let c = IVec3::new(x, y, z);
                        if sphere_meets_cell(&grid, item, c) {
                            let b = cell_index(&grid, c);
                            if !seen.contains(&b) {
                                seen.push(b);
                                lists[b].push(i as u32);
                            }
                        }
                    }
                }
            }
        }
        let mut starts = Vec::with_capacity(buckets + 1);
        let mut entries = Vec::new();
        for list in &lists {
            starts.push(entries.len() as u32);
            entries.extend_from_slice(list);
        }
        starts.push(entries.len() as u32);
        let bounds = items.iter().fold(None, |b: Option<(Vec3, Vec3)>, it| {
            let (c, r) = (Vec3::new(it[0], it[1], it[2]), Vec3::splat(it[3]));
            Some(b.map_or((c - r, c + r), |(lo, hi)| (lo.min(c - r), hi.max(c + r))))
        });
        Self { grid, starts, entries, items, bounds }
    }

    fn cell_coord(&self, x: Vec3) -> IVec3 {
        let c = ((x - self.grid.origin) / self.grid.cell).floor().as_ivec3();
        c.clamp(IVec3::ZERO, self.grid.dims.as_ivec3() - IVec3::ONE)
    }

    fn cell_entries(&self, k: usize) -> &[u32] {
        let end = (self.starts[k + 1]).min(self.grid.max_entries) as usize;
        let start = (self.starts[k] as usize).min(end);
        &self.entries[start..end]
    }

    /// `F(x)` of Eq 11.
    pub fn field(&self, m: &GpuMetaballParams, x: Vec3) -> f32 {
        let k = cell_index(&self.grid, self.cell_coord(x));
        let mut f = 0.0;
        for &e in self.cell_entries(k) {
            let it = self.items[e as usize];
            let q = x - Vec3::new(it[0], it[1], it[2]);
            let r2 = it[3] * it[3];
            let d2 = q.dot(q);
            if d2 < r2 {
                f += m.height * (-(d2 / r2) / (2.0 * m.sigma * m.sigma)).exp();
            }
        }
        f
    }

    /// Entry and exit of the ray through the grid box, clipped to the items' box (`ray_box` and
    /// `ray_water` in metaball.wgsl).
    pub fn ray_box(&self, o: Vec3, d: Vec3) -> (f32, f32) {
        let Some((lo, hi)) = self.bounds else { return (1.0, 0.0) };
        let (t0, t1) = ray_through(o, d, self.grid.origin, self.grid.origin + self.grid.dims.as_vec3() * self.grid.cell);
        let (w0, w1) = ray_through(o, d, lo, hi);
        (t0.max(w0), t1.min(w1))
    }

    /// The 3-D DDA bracket of `bracket()` in metaball.wgsl.
    pub fn bracket(&self, m: &GpuMetaballParams, o: Vec3, d: Vec3, t_start: f32, t_end: f32) -> RayBracket {
        let mut b = RayBracket { t_low: FAR, r_low: 0.0, t_high: FAR };
        let step = IVec3::new(d.x.signum() as i32, d.y.signum() as i32, d.z.signum() as i32);
        let cell = self.grid.cell;
        let mut c = self.cell_coord(o + d * t_start);
        let cell_lo = self.grid.origin + c.as_vec3() * cell;
        let next_face = cell_lo + Vec3::select(step.cmpgt(IVec3::ZERO), Vec3::splat(cell), Vec3::ZERO);
        let mut t_next = Vec3::select(d.cmpne(Vec3::ZERO), (next_face - o) / d, Vec3::splat(FAR));
        let t_delta = cell / d.abs();
        let c2 = m.c2 * m.c2;
        let mut t_cell = t_start;
        let dims = self.grid.dims.as_ivec3();
        for _ in 0..(self.grid.dims.x + self.grid.dims.y + self.grid.dims.z + 3) {
            if t_cell > t_end || t_cell > b.t_high {
                break;
            }
            for &e in self.cell_entries(cell_index(&self.grid, c)) {
                let it = self.items[e as usize];
                let oc = o - Vec3::new(it[0], it[1], it[2]);
                let half_b = oc.dot(d);
                let oc2 = oc.dot(oc);
                let r2 = it[3] * it[3];
                let disc = half_b * half_b - (oc2 - r2);
                if disc < 0.0 {
                    continue;
                }
                let s = disc.sqrt();
                if -half_b + s < t_start {
                    continue;
                }
                let entry = (-half_b - s).max(t_start);
                if entry < b.t_low {
                    b.t_low = entry;
                    b.r_low = it[3];
                }
                let disc_inner = half_b * half_b - (oc2 - c2 * r2);
                if disc_inner >= 0.0 {
                    let si = disc_inner.sqrt();
                    if -half_b + si >= t_start {
                        b.t_high = b.t_high.min((-half_b - si).max(t_start));
                    }
                }
            }
            if t_next.x <= t_next.y && t_next.x <= t_next.z {
                t_cell = t_next.x;
                t_next.x += t_delta.x;
                c.x += step.x;
            } else if t_next.y <= t_next.z {
                t_cell = t_next.y;
                t_next.y += t_delta.y;
                c.y += step.y;
            } else {
                t_cell = t_next.z;
                t_next.z += t_delta.z;
                c.z += step.z;
            }
            if c.cmplt(IVec3::ZERO).any() || c.cmpge(dims).any() {
                break;
            }
        }
        b
    }

    /// `cast_ray()` of metaball.wgsl: the first `t` with `F = C`, or `None`.
    pub fn cast(&self, m: &GpuMetaballParams, o: Vec3, d: Vec3, t_start: f32, t_end: f32) -> Option<f32> {
        let b = self.bracket(m, o, d, t_start, t_end);
        if b.t_low > t_end {
            return None;
        }
        if self.field(m, o + d * b.t_low) >= m.iso {
            return Some(b.t_low);
        }
        let (mut lo, mut hi) = (b.t_low, b.t_high);
        if b.t_high > t_end {
            let delta = m.march_step * b.r_low;
            let mut t = b.t_low;
            let mut found = false;
            for _ in 0..m.march_steps {
                t += delta;
                if t > t_end {
                    break;
                }
                if self.field(m, o + d * t) >= m.iso {
                    hi = t;
                    lo = t - delta;
                    found = true;
                    break;
                }
            }
            if !found {
                return None;
            }
        }
        for _ in 0..m.bisection_iterations {
            let mid = 0.5 * (lo + hi);
            if self.field(m, o + d * mid) >= m.iso {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some(hi)
    }

    /// Casts the pixel ray `o + d t` through the grid box; `None` when it misses the fluid.
    pub fn cast_through_box(&self, m: &GpuMetaballParams, o: Vec3, d: Vec3) -> Option<f32> {
        let (t0, t1) = self.ray_box(o, d);
        let t_start = t0.max(0.0);
        if t_start >= t1 {
            return None;
        }
        self.cast(m, o, d, t_start, t1)
    }
}

fn ray_through(o: Vec3, d: Vec3, box_lo: Vec3, box_hi: Vec3) -> (f32, f32) {
    let a = (box_lo - o) / d;
    let b = (box_hi - o) / d;
    (a.min(b).max_element(), a.max(b).min_element())
}

fn cell_range(grid: &GpuRenderGrid, item: &[f32; 4]) -> (IVec3, IVec3) {
    let p = Vec3::new(item[0], item[1], item[2]);
    let r = Vec3::splat(item[3]);
    let max = grid.dims.as_ivec3() - IVec3::ONE;
    let lo = ((p - r - grid.origin) / grid.cell).floor().as_ivec3().clamp(IVec3::ZERO, max);
    let hi = ((p + r - grid.origin) / grid.cell).floor().as_ivec3().clamp(IVec3::ZERO, max);
    (lo, hi)
}

fn sphere_meets_cell(grid: &GpuRenderGrid, item: &[f32; 4], c: IVec3) -> bool {
    let p = Vec3::new(item[0], item[1], item[2]);
    let lo = grid.origin + c.as_vec3() * grid.cell;
    let nearest = p.clamp(lo, lo + Vec3::splat(grid.cell));
    (p - nearest).length_squared() <= item[3] * item[3]
}

/// The bucket of cell `c` (`render_bucket`).
fn cell_index(grid: &GpuRenderGrid, c: IVec3) -> usize {
    bucket(c.as_uvec3(), grid.buckets) as usize
}
