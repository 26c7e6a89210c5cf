//! Neighbour search for the interaction pass (the twin of `shaders/grid.wgsl` and
//! `shaders/neighbours.wgsl`): particles in levels by `h`, each level a grid of cells hashed into
//! one table of buckets, built by counting sort (count, prefix sum, scatter in index order). See
//! [`crate::neighbours`] for the geometry and why it was chosen.

use bevy::math::{UVec3, Vec3};

use super::scan::exclusive_scan;
use crate::neighbours::{self, NeighbourLevels};
use crate::particle::Particle;
use crate::scene::FluidDomain;

/// The neighbour table over a particle set.
#[derive(Clone, Debug, Default)]
pub struct NeighbourGrid {
    origin: Vec3,
    levels: NeighbourLevels,
    table: u32,
    /// `start[b]..start[b + 1]` is the range of `indices` in bucket `b`.
    start: Vec<u32>,
    /// Particle indices, grouped by bucket, ascending within a bucket.
    indices: Vec<u32>,
    /// [`neighbours::cell_key`] of each entry of `indices` (tells apart the cells that share a
    /// bucket; the GPU recomputes it from the particle instead).
    keys: Vec<u64>,
}

impl NeighbourGrid {
    /// Builds the levels and the table (of [`neighbours::neighbour_table_size`] buckets for this many
    /// particles, as on the GPU) over the current positions and `h`.
    pub fn build(particles: &[Particle], domain: &FluidDomain) -> Self {
        Self::build_with_table(particles, domain, neighbours::neighbour_table_size(particles.len() as u32))
    }

    /// As [`NeighbourGrid::build`], with `table` buckets (a power of two). The neighbours found do
    /// not depend on it, nor their order unless a row is longer than the table.
    pub fn build_with_table(particles: &[Particle], domain: &FluidDomain, table: u32) -> Self {
        assert!(table.is_power_of_two(), "the neighbour table needs a power-of-two size");
        let h_min = particles.iter().map(|p| p.h).fold(f32::INFINITY, f32::min);
        let mut levels = NeighbourLevels::from_h_min(if h_min.is_finite() { h_min } else { 1.0 });
        for p in particles {
            let l = levels.level_of(p.h);
            levels.levels[l].h_hi = levels.levels[l].h_hi.max(p.h);
        }
        levels.finish(domain.extent());
        let mut grid = Self { origin: domain.min, levels, table, start: Vec::new(), indices: Vec::new(), keys: Vec::new() };
        let cells: Vec<(u32, u64)> = particles.iter().map(|p| grid.cell_of(p)).collect();
        let mut counts = vec![0u32; table as usize];
        for &(b, _) in &cells {
            counts[b as usize] += 1;
        }
        let (mut start, total) = exclusive_scan(&counts);
        start.push(total);
        let mut cursor = start.clone();
        let mut indices = vec![0u32; particles.len()];
        let mut keys = vec![0u64; particles.len()];
        for (i, &(b, key)) in cells.iter().enumerate() {
            let slot = cursor[b as usize] as usize;
            indices[slot] = i as u32;
            keys[slot] = key;
            cursor[b as usize] += 1;
        }
        grid.start = start;
        grid.indices = indices;
        grid.keys = keys;
        grid
    }

    /// The levels of this build.
    pub fn levels(&self) -> &NeighbourLevels {
        &self.levels
    }

    /// Buckets in the table.
    pub fn table_size(&self) -> u32 {
        self.table
    }

    /// Bucket and cell key of a particle.
    #[inline]
    fn cell_of(&self, p: &Particle) -> (u32, u64) {
        let l = self.levels.level_of(p.h);
        let c = neighbours::cell_of(p.position, self.origin, &self.levels.levels[l]);
        (neighbours::bucket(l as u32, c, self.table), neighbours::cell_key(l as u32, c))
    }

    /// Calls `f` with every particle of level `level` whose cell the sphere of radius `radius`
    /// around `q` touches (a superset of the level's particles within `radius` of `q`; `q` may lie
    /// outside the domain, e.g. a wall mirror image), in (z, y, x, index) order (a row of at least as
    /// many cells as the table has buckets: in bucket order, every bucket once). Returns the
    /// number of table slots examined (the candidates, counting other rows' particles that share
    /// a bucket).
    #[inline]
    pub fn for_each_in_sphere(&self, level: usize, q: Vec3, radius: f32, mut f: impl FnMut(u32)) -> u32 {
        let lv = &self.levels.levels[level];
        if lv.h_hi <= 0.0 {
            return 0;
        }
        let rows = neighbours::SphereRows::new(q, self.origin, lv, radius);
        let centre = rows.centre();
        let mask = self.table - 1;
        let mut examined = 0;
        for z in rows.lo.z..=rows.hi.z {
            let dz2 = neighbours::SphereRows::slab2(centre.z, z);
            for y in rows.lo.y..=rows.hi.y {
                let Some((x0, x1)) = rows.span(neighbours::SphereRows::slab2(centre.y, y), dz2) else { continue };
                let row_start = UVec3::new(x0 as u32, y as u32, z as u32);
                let row = neighbours::cell_key(level as u32, row_start) >> 20;
                // A row of at least as many cells as the table has buckets (a particle far larger
                // than the level's, few particles): every bucket once, from the first.
                let (first, last) = if (x1 - x0) as u32 >= mask {
                    (0, mask)
                } else {
                    let first = neighbours::bucket(level as u32, row_start, self.table);
                    (first, (first + (x1 - x0) as u32) & mask)
                };
                let ranges = if first <= last {
                    [(self.start[first as usize], self.start[last as usize + 1]), (0, 0)]
                } else {
                    [(self.start[first as usize], self.start[self.table as usize]), (0, self.start[last as usize + 1])]
                };
                for (a, b) in ranges {
                    let (a, b) = (a as usize, b as usize);
                    examined += (b - a) as u32;
                    for (&i, &key) in self.indices[a..b].iter().zip(&self.keys[a..b]) {
                        let x = (key & 0xf_ffff) as i32;
                        if key >> 20 == row && x >= x0 && x <= x1 {
                            f(i);
                        }
                    }
                }
            }
        }
        examined
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neighbours::MAX_LEVELS;

    #[test]
    fn a_row_longer_than_the_table_is_read_once() {
        // Small particles along a long thin domain (thousands of narrow cells along x) and a
        // query whose sphere spans more of them than the table of 1,024 buckets holds.
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::new(1.0, 0.01, 0.01), cell_size: 0.01 };
        let ps: Vec<Particle> = (0..600).map(|i| Particle::new(Vec3::new((i as f32 + 0.5) / 600.0, 0.005, 0.005), Vec3::ZERO, 1.0, 1.0, 0.0005)).collect();
        let grid = NeighbourGrid::build_with_table(&ps, &domain, 1024);
        assert!(grid.levels().levels[0].dims[0] > 4 * 1024, "{:?}", grid.levels().levels[0]);
        let q = Vec3::new(0.5, 0.005, 0.005);
        let ha = 0.2f32;
        let mut found = Vec::new();
        let radius = 2.0 * ha.max(grid.levels().levels[0].h_hi);
        grid.for_each_in_sphere(0, q, radius, |i| {
            if ps[i as usize].position.distance(q) < 2.0 * ha {
                found.push(i)
            }
        });
        found.sort_unstable();
        let n = found.len();
        found.dedup();
        assert_eq!(found.len(), n, "a particle visited twice");
        let brute: Vec<u32> = (0..ps.len() as u32).filter(|&i| ps[i as usize].position.distance(q) < 2.0 * ha).collect();
        assert_eq!(found, brute);
        assert!(brute.len() > 400);
    }

    #[test]
    fn finds_every_neighbour_of_every_size_once() {
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::new(1.0, 0.5, 0.3), cell_size: 0.01 };
        let mut s = 3u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        // h from 0.01 to 0.045: three levels in use.
        let ps: Vec<Particle> = (0..3000)
            .map(|_| {
                let x = Vec3::new(rnd(), rnd() * 0.5, rnd() * 0.3);
                Particle::new(x, Vec3::ZERO, 1.0, 1.0, 0.01 + 0.035 * rnd() * rnd())
            })
            .collect();
        // A small table forces bucket collisions between rows; a large one has almost none.
        for table in [1024, 1 << 16] {
            let grid = NeighbourGrid::build_with_table(&ps, &domain, table);
            assert!(grid.levels().levels.iter().filter(|l| l.h_hi > 0.0).count() >= 3);
            for q in [Vec3::new(0.5, 0.25, 0.15), Vec3::new(0.0, 0.0, 0.0), Vec3::new(-0.03, 0.2, 0.31), Vec3::new(0.99, 0.49, 0.01)] {
                for ha in [0.01f32, 0.03] {
                    let mut found = Vec::new();
                    for l in 0..MAX_LEVELS {
                        let radius = 2.0 * ha.max(grid.levels().levels[l].h_hi);
                        grid.for_each_in_sphere(l, q, radius, |i| {
                            let p = &ps[i as usize];
                            if p.position.distance(q) < 2.0 * ha.max(p.h) {
                                found.push(i)
                            }
                        });
                    }
                    let mut sorted = found.clone();
                    sorted.sort_unstable();
                    sorted.dedup();
                    assert_eq!(sorted.len(), found.len(), "a particle visited twice (table {table})");
                    let brute: Vec<u32> = (0..ps.len() as u32)
                        .filter(|&i| ps[i as usize].position.distance(q) < 2.0 * ha.max(ps[i as usize].h))
                        .collect();
                    assert_eq!(sorted, brute, "query {q}, h {ha}, table {table}");
                    assert!(!brute.is_empty() || q.x < 0.0);
                }
            }
        }
    }
}
