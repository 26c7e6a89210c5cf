//! The colliders of the GPU step (`ColliderSet` in `shaders/collider.wgsl`): one storage buffer,
//! a 48-byte header ([`GpuColliderHeader`]: the count, the modes, the times the poses are at),
//! [`MAX_COLLIDERS`] [`GpuCollider`] slots, then the distance grids of the mesh colliders
//! ([`crate::collider::ColliderMesh::gpu_words`], each shared grid once). The count, modes and
//! items are rewritten whenever the colliders change or move (a `write_buffer`, no pass rebuilt);
//! the anchor by the GPU ([`GpuColliders::encode_anchor`]), the pose time on a change; the grids only when the set of meshes changes; the buffer is
//! reallocated only when the grids outgrow it, and then the engine rebuilds the bind groups that
//! hold it ([`GpuColliders::set`] says so). The DFSPH gather and
//! solves (`dfsph.wgsl`), the contacts of `dfsph_finish` and the split's children read it, as the
//! CPU reference's [`crate::reference::dfsph::step_with_colliders`] and
//! [`crate::reference::split::split`] read a `&[PosedCollider]`.
//!
//! Every pass loops over all colliders per particle: cheap for the few solids of a scene (a
//! distance is a handful of flops next to the ~75 neighbours a particle visits), not for a level
//! of thousands (that needs them binned like the particles; not built).

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::GpuSimError;
use crate::collider::{ColliderForce, GpuCollider, PoseExtrapolation, PosedCollider, FORCE_SCALE};

/// The most colliders one simulation holds (`GpuSimError::TooManyColliders` beyond).
pub const MAX_COLLIDERS: usize = 64;

/// The header of `ColliderSet` (WGSL): the live count, the force mode, the extrapolation and the
/// two times a pose can be at, padded to 48 bytes (the items' alignment is 16).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuColliderHeader {
    /// Colliders in use.
    pub count: u32,
    /// 1: the force sums run on over the steps until the host clears them
    /// ([`GpuColliders::clear_forces`]); 0: each step clears them as it begins.
    pub accumulate: u32,
    /// 1: each step uses the items moved on along their velocities by the simulated time since
    /// their pose's time ([`PosedCollider::advanced`]); 0: the items as they are.
    pub extrapolate: u32,
    /// Padding.
    pub pad1: u32,
    /// The step state's time word (`GpuStepState::time`, bits of f32) at the start of the first
    /// step after the anchor: copied there on the GPU ([`GpuColliders::encode_anchor`]), never
    /// written by the host. The time of the poses in neither mask.
    pub anchor_time: u32,
    /// ... and its compensation (`GpuStepState::time_compensation`).
    pub anchor_time_c: u32,
    /// The simulated time of the poses in `clocked`, as a time word (bits of f32) ...
    pub pose_time: u32,
    /// ... and its compensation: the time is `pose_time - pose_time_c` ([`time_words`]).
    pub pose_time_c: u32,
    /// Bit `c` (of the first word for `c < 32`, of the second above): collider `c`'s pose is at
    /// `pose_time` ([`PoseExtrapolation::FromTime`]; [`GpuColliders::set_extrapolations`]).
    pub clocked: [u32; 2],
    /// Bit `c`: collider `c` is held at its pose ([`PoseExtrapolation::Held`]).
    pub held: [u32; 2],
}

/// Byte offset of the anchor words in `ColliderSet`.
const ANCHOR_OFFSET: u64 = std::mem::offset_of!(GpuColliderHeader, anchor_time) as u64;
/// Byte offset of the pose-time words and the masks.
const POSE_TIME_OFFSET: u64 = std::mem::offset_of!(GpuColliderHeader, pose_time) as u64;

/// A simulated time (s) as the GPU's pair of time words `(sum, compensation)`, `t = sum -
/// compensation`: the `f32` nearest `t` and the rest, so that the difference with the step
/// state's time words keeps the resolution of a step however long the run.
pub fn time_words(t: f64) -> (f32, f32) {
    let sum = t as f32;
    (sum, (sum as f64 - t) as f32)
}

/// 32-bit words of one collider's force sums: force and torque, each component a 64-bit
/// fixed-point sum ([`FORCE_SCALE`] per N or N m) in two words, low first.
pub const FORCE_WORDS: usize = 12;

/// The collider buffer and what it holds (a clone shares the buffers: the engine keeps one to
/// roll back to).
#[derive(Clone)]
pub struct GpuColliders {
    /// `ColliderSet`: the header, [`MAX_COLLIDERS`] slots, then the mesh grids (at least four words).
    pub buffer: wgpu::Buffer,
    /// The fluid's force and torque on each collider ([`FORCE_WORDS`] words per collider, summed
    /// by `dfsph_predict` and `dfsph_finish`): over the last step, or summed over the steps since
    /// the last [`GpuColliders::clear_forces`] while accumulating.
    pub forces: wgpu::Buffer,
    specs: Vec<PosedCollider>,
    accumulate: bool,
    extrapolate: bool,
    /// Each collider's [`PoseExtrapolation`] and the `FromTime` poses' time, as last set.
    modes: (Vec<PoseExtrapolation>, f64),
    /// The pose time and masks in the buffer (`None`: none written since it was made).
    written_modes: Option<(f64, [u32; 4])>,
    /// The meshes whose grids the buffer holds, in order, with their first word in `sdf`.
    meshes: Vec<(crate::collider::ColliderMesh, u32)>,
    /// Words the buffer holds for grids.
    sdf_words: usize,
}

/// Bytes of `ColliderSet` before its `sdf` words.
const ITEMS_END: usize = std::mem::size_of::<GpuColliderHeader>() + MAX_COLLIDERS * std::mem::size_of::<GpuCollider>();

impl GpuColliders {
    /// An empty set (count 0).
    pub fn new(ctx: &GpuContext) -> Self {
        // Four words of grid at least: the runtime-sized `sdf` needs an element, and `ColliderSet`
        // rounds up to its 16-byte alignment.
        let sdf_words = 4;
        Self {
            buffer: Self::allocate(ctx, sdf_words),
            forces: ctx.storage("sph:buffer:collider-forces", (MAX_COLLIDERS * FORCE_WORDS * 4) as u64, wgpu::BufferUsages::empty()),
            specs: Vec::new(),
            accumulate: false,
            extrapolate: false,
            modes: (Vec::new(), f64::NAN),
            written_modes: None,
            meshes: Vec::new(),
            sdf_words,
        }
    }

    fn allocate(ctx: &GpuContext, sdf_words: usize) -> wgpu::Buffer {
        ctx.storage("sph:buffer:colliders", (ITEMS_END + 4 * sdf_words) as u64, wgpu::BufferUsages::empty())
    }

    /// Sums the forces over the steps until [`GpuColliders::clear_forces`] (`true`; the plugin's
    /// mode: the mean over a frame's steps, the added-mass impulses of the frame's first step
    /// included), or over each step alone (`false`, the default; the contract tests').
    /// Writes the header only on a change (the plugin asks each time it poses the colliders).
    pub fn set_accumulate(&mut self, ctx: &GpuContext, accumulate: bool) {
        if self.accumulate != accumulate {
            self.accumulate = accumulate;
            self.write_modes(ctx);
        }
    }

    /// Whether the forces are summed over steps.
    pub fn accumulates(&self) -> bool {
        self.accumulate
    }

    /// Moves the colliders on along their velocities between two posings (`true`; the plugin's
    /// mode), or keeps them where they were posed (`false`, the default; the runner poses them
    /// before every step). Writes the count and mode words only on a change (not the anchor).
    pub fn set_extrapolate(&mut self, ctx: &GpuContext, extrapolate: bool) {
        if self.extrapolate != extrapolate {
            self.extrapolate = extrapolate;
            self.write_modes(ctx);
        }
    }

    /// Whether the steps extrapolate the poses.
    pub fn extrapolates(&self) -> bool {
        self.extrapolate
    }

    /// Records the anchor: the step state's time words (in `state`, a `GpuStepState`) copied
    /// into the header, so that the steps recorded after it take the items as the poses at that
    /// time. A copy on the GPU: the host never needs to know the time.
    pub fn encode_anchor(&self, encoder: &mut wgpu::CommandEncoder, state: &wgpu::Buffer) {
        let time = std::mem::offset_of!(super::engine::GpuStepState, time) as u64;
        debug_assert_eq!(std::mem::offset_of!(super::engine::GpuStepState, time_compensation) as u64, time + 4);
        encoder.copy_buffer_to_buffer(state, time, &self.buffer, ANCHOR_OFFSET, 8);
    }

    /// How each collider (by index, as set; the entries past [`MAX_COLLIDERS`] ignored, missing
    /// ones [`PoseExtrapolation::FromFirstStep`]) moves between posings, with the simulated time
    /// (s) the [`PoseExtrapolation::FromTime`] poses are at; a non-finite `time` holds those.
    /// Written only on a change (24 bytes).
    pub fn set_extrapolations(&mut self, ctx: &GpuContext, modes: &[PoseExtrapolation], time: f64) {
        if self.modes.0 != modes || self.modes.1.to_bits() != time.to_bits() {
            self.modes = (modes.to_vec(), time);
        }
        self.write_extrapolations(ctx);
    }

    /// Each collider's [`PoseExtrapolation`] and the time of the `FromTime` poses, as last set.
    pub fn extrapolations(&self) -> (&[PoseExtrapolation], f64) {
        (&self.modes.0, self.modes.1)
    }

    /// The masks and time of `modes` into the header, when they differ from what it holds.
    fn write_extrapolations(&mut self, ctx: &GpuContext) {
        let (modes, time) = (&self.modes.0, self.modes.1);
        // [clocked lo, clocked hi, held lo, held hi].
        let mut masks = [0u32; 4];
        for (c, mode) in modes.iter().enumerate().take(MAX_COLLIDERS) {
            let held = match mode {
                PoseExtrapolation::FromFirstStep => continue,
                PoseExtrapolation::FromTime => !time.is_finite(),
                PoseExtrapolation::Held => true,
            };
            masks[c / 32 + if held { 2 } else { 0 }] |= 1 << (c % 32);
        }
        let time = if time.is_finite() { time } else { 0.0 };
        if self.written_modes == Some((time, masks)) {
            return;
        }
        self.written_modes = Some((time, masks));
        let (sum, compensation) = time_words(time);
        let words = [sum.to_bits(), compensation.to_bits(), masks[0], masks[1], masks[2], masks[3]];
        ctx.queue.write_buffer(&self.buffer, POSE_TIME_OFFSET, bytemuck::cast_slice(&words));
    }

    /// The header's first four words (count and modes), leaving the anchor as the GPU wrote it.
    fn write_modes(&self, ctx: &GpuContext) {
        ctx.queue.write_buffer(&self.buffer, 0, &bytemuck::bytes_of(&self.header())[..ANCHOR_OFFSET as usize]);
    }

    /// Zeroes the force sums (recorded into `encoder`, ahead of the steps that sum into them).
    pub fn clear_forces(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.clear_buffer(&self.forces, 0, None);
    }

    fn header(&self) -> GpuColliderHeader {
        GpuColliderHeader { count: self.specs.len() as u32, accumulate: self.accumulate as u32, extrapolate: self.extrapolate as u32, ..Default::default() }
    }

    /// Replaces the colliders for the following steps. Each is validated
    /// ([`PosedCollider::validate`]); on an error nothing changes. Returns `true` when the mesh
    /// grids outgrew the buffer and it was reallocated: the bind groups that hold
    /// [`GpuColliders::buffer`] must be rebuilt ([`super::engine::GpuSimulation::set_colliders`]
    /// does).
    pub fn set(&mut self, ctx: &GpuContext, colliders: &[PosedCollider]) -> Result<bool, GpuSimError> {
        use crate::collider::ColliderShape;
        if colliders.len() > MAX_COLLIDERS {
            return Err(GpuSimError::TooManyColliders { colliders: colliders.len(), max: MAX_COLLIDERS });
        }
        for (index, c) in colliders.iter().enumerate() {
            c.validate().map_err(|error| GpuSimError::Collider { index, error })?;
        }
        // The distinct grids in order of first use (a grid shared by several colliders once).
        let mut meshes: Vec<(crate::collider::ColliderMesh, u32)> = Vec::new();
        let mut words = 0usize;
        let mut items: Vec<GpuCollider> = Vec::with_capacity(colliders.len());
        for c in colliders {
            let mut item = GpuCollider::from(c);
            if let ColliderShape::Mesh(mesh) = &c.shape {
                item.sdf_offset = match meshes.iter().find(|(m, _)| m.same_grid(mesh)) {
                    Some(&(_, offset)) => offset,
                    None => {
                        let offset = words as u32;
                        words += crate::collider::mesh::MESH_HEADER_WORDS + mesh.grid().values.len();
                        meshes.push((mesh.clone(), offset));
                        offset
                    }
                };
            }
            items.push(item);
        }
        let bytes_needed = (ITEMS_END + 4 * words.next_multiple_of(4)) as u64;
        let limit = ctx.device.limits().max_storage_buffer_binding_size;
        if bytes_needed > limit {
            return Err(GpuSimError::BufferTooLarge { what: "collider mesh grids", bytes: bytes_needed, limit });
        }
        let same_meshes = meshes.len() == self.meshes.len() && meshes.iter().zip(&self.meshes).all(|((a, oa), (b, ob))| a.same_grid(b) && oa == ob);
        let grown = words > self.sdf_words;
        if grown {
            self.sdf_words = words.next_multiple_of(4);
            self.buffer = Self::allocate(ctx, self.sdf_words);
            // A new buffer holds no pose time or masks yet.
            self.written_modes = None;
        }
        if grown || !same_meshes {
            let grids: Vec<u32> = meshes.iter().flat_map(|(m, _)| m.gpu_words()).collect();
            if !grids.is_empty() {
                ctx.queue.write_buffer(&self.buffer, ITEMS_END as u64, bytemuck::cast_slice(&grids));
            }
            self.meshes = meshes;
        }
        self.specs = colliders.to_vec();
        // The count and modes, then the items; the anchor words between them are the GPU's (a
        // reallocated buffer starts at time 0: the caller anchors it, GpuSimulation::set_colliders).
        self.write_modes(ctx);
        self.write_extrapolations(ctx);
        if !items.is_empty() {
            ctx.queue.write_buffer(&self.buffer, std::mem::size_of::<GpuColliderHeader>() as u64, bytemuck::cast_slice(&items));
        }
        Ok(grown)
    }

    /// The colliders the steps use.
    pub fn colliders(&self) -> &[PosedCollider] {
        &self.specs
    }

    /// Reads the forces back (blocking: tests and tools; the plugin maps a copy
    /// asynchronously).
    pub fn read_forces(&self, ctx: &GpuContext) -> Vec<ColliderForce> {
        if self.specs.is_empty() {
            return Vec::new();
        }
        decode_forces(&ctx.read_back::<u32>(&self.forces, self.specs.len() * FORCE_WORDS))
    }
}

/// The forces in `words` ([`FORCE_WORDS`] per collider, as the GPU sums them).
pub fn decode_forces(words: &[u32]) -> Vec<ColliderForce> {
    let value = |k: usize| (((words[2 * k + 1] as u64) << 32 | words[2 * k] as u64) as i64) as f64 / FORCE_SCALE as f64;
    words
        .chunks_exact(FORCE_WORDS)
        .enumerate()
        .map(|(c, _)| {
            let v = |j: usize| value(c * FORCE_WORDS / 2 + j) as f32;
            ColliderForce { force: bevy::math::Vec3::new(v(0), v(1), v(2)), torque: bevy::math::Vec3::new(v(3), v(4), v(5)) }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collider::{ColliderShape, PoseExtrapolation::*};
    use bevy::math::Vec3;

    /// Each collider's age (`collider_age`, 41 of them: both words of the masks) against the time
    /// its mode counts from: the anchor copied from a step state on the GPU, the host's pose time,
    /// none when held or while not extrapolating; the modes kept when a mesh's grid reallocates
    /// the buffer, and a `FromTime` collider held when the host has no time.
    #[test]
    fn collider_ages_follow_each_mode_over_both_mask_words() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let mut colliders: Vec<PosedCollider> = (0..40).map(|k| PosedCollider::fixed(ColliderShape::Sphere { radius: 0.01 }, Vec3::new(0.01 * k as f32, 0.0, 0.0))).collect();
        let modes: Vec<PoseExtrapolation> = (0..41).map(|k| [FromFirstStep, FromTime, Held][k % 3]).collect();
        let mut set = GpuColliders::new(&ctx);
        set.set(&ctx, &colliders).unwrap();
        let state_at = |t: f64| {
            let (sum, c) = time_words(t);
            super::super::engine::GpuStepState { time: sum.to_bits(), time_compensation: c.to_bits(), ..Default::default() }
        };
        let (anchor, pose, now) = (1.25, 0.75, 2.0);
        let state = ctx.storage_init("sph:test:state", &[state_at(anchor)]);
        let (sum, c) = time_words(now);
        let now_buffer = ctx.storage_init("sph:test:now", &[sum, c]);
        let probe = r#"
@group(0) @binding(0) var<storage, read> colliders: ColliderSet;
@group(0) @binding(1) var<storage, read> now: vec2<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@compute @workgroup_size(1)
fn main() {
for (var c = 0u; c < colliders.count; c++) {
    out[c] = collider_age(c, now);
}
}
"#;
        let pipeline = ctx.compute_pipeline("sph:test:collider-age", &crate::sim::shader::with_colliders(probe, ctx.precision()), "main").unwrap_or_else(|e| panic!("{e}"));
        let out = ctx.storage("sph:test:ages", 4 * MAX_COLLIDERS as u64, wgpu::BufferUsages::empty());
        let ages = |set: &GpuColliders, anchor_it: bool| -> Vec<f32> {
            let group = ctx.bind_group("sph:test:collider-age", &pipeline.get_bind_group_layout(0), &[(0, &set.buffer), (1, &now_buffer), (2, &out)]);
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            if anchor_it {
                set.encode_anchor(&mut encoder, &state);
            }
            GpuContext::pass(&mut encoder, "sph:test:collider-age", &pipeline, &group, None);
            ctx.queue.submit([encoder.finish()]);
            ctx.read_back(&out, set.colliders().len())
        };
        let check = |got: &[f32], want: &dyn Fn(usize) -> f64, what: &str| {
            for (k, &age) in got.iter().enumerate() {
                assert!((age as f64 - want(k)).abs() < 1e-6, "{what}: collider {k} ({:?}) age {age}, want {}", modes[k], want(k));
            }
        };
        // Not extrapolating: every age 0, whatever the modes.
        set.set_extrapolations(&ctx, &modes, pose);
        check(&ages(&set, true), &|_| 0.0, "off");
        set.set_extrapolate(&ctx, true);
        let expected = |k: usize| match modes[k] {
            FromFirstStep => now - anchor,
            FromTime => now - pose,
            Held => 0.0,
        };
        check(&ages(&set, false), &expected, "on");
        // A mesh collider outgrows the buffer: a new one, with the modes and the pose time (the
        // anchor is the GPU's: copied again before the next step).
        colliders.push(PosedCollider::fixed(ColliderShape::Mesh(crate::collider::ColliderMesh::new(crate::sdf::TriangleMesh::cuboid(Vec3::new(0.05, 0.1, 0.07)), 0.015).unwrap()), Vec3::ZERO));
        assert!(set.set(&ctx, &colliders).unwrap(), "the grid reallocates the buffer");
        check(&ages(&set, true), &expected, "after the reallocation");
        assert_eq!(ages(&set, false).len(), 41);
        // Without a host time the FromTime colliders are held.
        set.set_extrapolations(&ctx, &modes, f64::NAN);
        check(&ages(&set, false), &|k| if modes[k] == FromFirstStep { now - anchor } else { 0.0 }, "no host time");
    }
}
