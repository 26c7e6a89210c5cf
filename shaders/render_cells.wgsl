// The render grid's layout, shared by its build (render_grid.wgsl) and the metaball material
// (metaball.wgsl); Rust: src/render/grid.rs. The grid is a box of cubic cells, but nothing is
// stored per cell: cell (x, y, z) lists its metaballs in bucket (x + row_hash(y, z)) mod buckets
// of a table that follows the particle capacity, not the box (a row of cells is a run of buckets,
// so a ray along x reads neighbouring words). Cells that share a bucket share its list; an item
// is listed once per bucket, so a lookup may see the items of another cell of the same bucket but
// never one item twice.

// Mirror of `GpuRenderGrid` (src/render/grid.rs): 80 bytes.
struct RenderGrid {
    // Lower corner of the grid (m).
    origin: vec3<f32>,
    // Edge of a cell (m).
    cell: f32,
    // Cells per axis (the box; at most RENDER_MAX_CELLS_PER_AXIS each).
    dims: vec3<u32>,
    // Buckets of the table (a power of two).
    buckets: u32,
    // Item radius = radius_scale * h: c1 for metaballs (r_s = c1 h), the debug sphere size otherwise.
    radius_scale: f32,
    // 0: surface metaballs; 1: every particle (debug view, paper Fig. 9).
    debug: u32,
    // Capacity of `entries`.
    max_entries: u32,
    // 1: add the particles within wall_band h of a wall (MetaballParams::draw_wall_contact).
    wall_contact: u32,
    // The domain box (m) and the band (in units of h).
    wall_lo: vec3<f32>,
    wall_band: f32,
    wall_hi: vec3<f32>,
    pad: u32,
}

// render::grid::bucket: the bucket of cell c (inside the box).
fn render_bucket(c: vec3<i32>) -> u32 {
    let u = vec3<u32>(c);
    return (u.x + row_hash(RENDER_ROW_SEED, u.y, u.z)) & (grid.buckets - 1u);
}

// Words of the build's render_state (src/render/grid.rs: RENDER_BOUNDS_LO, RENDER_BOUNDS_HI).
const RENDER_BOUNDS_LO: u32 = 4u;
const RENDER_BOUNDS_HI: u32 = 7u;

// The inverse of render_grid.wgsl's ordered_bits.
fn from_ordered_bits(u: u32) -> f32 {
    return bitcast<f32>(select(~u, u & 0x7fffffffu, (u & 0x80000000u) != 0u));
}
