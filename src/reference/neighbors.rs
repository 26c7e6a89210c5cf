//! Neighbour search for the interaction pass: a uniform cell grid with cells as wide as the largest
//! interaction radius `2 h_max`, built by counting sort (Hoetzlein's insert / prefix sum / copy),
//! so that every neighbour of a point lies in the 3 x 3 x 3 cells around it.

use bevy::math::{IVec3, UVec3, Vec3};

use super::scan::exclusive_scan;
use crate::particle::Particle;
use crate::scene::FluidDomain;

/// A uniform grid of particle indices.
#[derive(Clone, Debug, Default)]
pub struct CellGrid {
    origin: Vec3,
    cell: f32,
    dims: UVec3,
    /// `start[c]..start[c + 1]` is the range of `indices` in cell `c`.
    start: Vec<u32>,
    /// Particle indices, grouped by cell, ascending within a cell.
    indices: Vec<u32>,
}

impl CellGrid {
    /// Builds the grid over the domain with cell size `cell` (m); points are clamped into it.
    pub fn build(particles: &[Particle], domain: &FluidDomain, cell: f32) -> Self {
        let extent = domain.extent();
        let dims = ((extent / cell).ceil().max(Vec3::ONE)).as_uvec3();
        let mut grid = Self { origin: domain.min, cell, dims, start: Vec::new(), indices: Vec::new() };
        let n_cells = (dims.x * dims.y * dims.z) as usize;
        let cells: Vec<u32> = particles.iter().map(|p| grid.linear(grid.cell_of(p.position))).collect();
        let mut counts = vec![0u32; n_cells];
        for &c in &cells {
            counts[c as usize] += 1;
        }
        let (mut start, total) = exclusive_scan(&counts);
        start.push(total);
        let mut cursor = start.clone();
        let mut indices = vec![0u32; particles.len()];
        for (i, &c) in cells.iter().enumerate() {
            indices[cursor[c as usize] as usize] = i as u32;
            cursor[c as usize] += 1;
        }
        grid.start = start;
        grid.indices = indices;
        grid
    }

    /// Cell size (m).
    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    fn cell_of(&self, x: Vec3) -> UVec3 {
        let c = ((x - self.origin) / self.cell).floor();
        c.clamp(Vec3::ZERO, (self.dims - UVec3::ONE).as_vec3()).as_uvec3()
    }

    fn linear(&self, c: UVec3) -> u32 {
        c.x + self.dims.x * (c.y + self.dims.y * c.z)
    }

    /// Calls `f` with every particle index in the 27 cells around `q` (a superset of the particles
    /// within one cell size of `q`; `q` may lie outside the domain, e.g. a wall mirror image).
    #[inline]
    pub fn for_each_candidate(&self, q: Vec3, mut f: impl FnMut(u32)) {
        let c = ((q - self.origin) / self.cell).floor().as_ivec3();
        let hi = self.dims.as_ivec3() - IVec3::ONE;
        let lo_c = (c - IVec3::ONE).clamp(IVec3::ZERO, hi);
        let hi_c = (c + IVec3::ONE).clamp(IVec3::ZERO, hi);
        if (c + IVec3::ONE).cmplt(IVec3::ZERO).any() || (c - IVec3::ONE).cmpgt(hi).any() {
            return;
        }
        for z in lo_c.z..=hi_c.z {
            for y in lo_c.y..=hi_c.y {
                let row = self.linear(UVec3::new(0, y as u32, z as u32)) as usize;
                let a = self.start[row + lo_c.x as usize] as usize;
                let b = self.start[row + hi_c.x as usize + 1] as usize;
                for &i in &self.indices[a..b] {
                    f(i);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_every_neighbour_within_one_cell() {
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::new(1.0, 0.5, 0.3), cell_size: 0.01 };
        let mut s = 3u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let ps: Vec<Particle> = (0..3000)
            .map(|_| Particle::new(Vec3::new(rnd(), rnd() * 0.5, rnd() * 0.3), Vec3::ZERO, 1.0, 1.0, 0.03))
            .collect();
        let r = 0.07;
        let grid = CellGrid::build(&ps, &domain, r);
        for q in [Vec3::new(0.5, 0.25, 0.15), Vec3::new(0.0, 0.0, 0.0), Vec3::new(-0.03, 0.2, 0.31)] {
            let mut found = Vec::new();
            grid.for_each_candidate(q, |i| {
                if ps[i as usize].position.distance(q) < r {
                    found.push(i)
                }
            });
            found.sort_unstable();
            let brute: Vec<u32> =
                (0..ps.len() as u32).filter(|&i| ps[i as usize].position.distance(q) < r).collect();
            assert_eq!(found, brute, "query {q}");
            assert!(!brute.is_empty() || q.x < 0.0);
        }
    }
}
