//! The colliders' part of [`GpuSimulation`]'s API: setting them (validated, the DFSPH and split
//! bind groups rebuilt when the mesh grids outgrow the buffer), the force sums, and how they move
//! between posings (`docs/architecture.md`, "Moving colliders"). The buffers are
//! [`GpuColliders`](super::super::colliders::GpuColliders)'.

use super::super::context::GpuContext;
use super::super::error::GpuSimError;
use super::super::split::GpuSplit;
use super::{GpuSimulation, PressureSolver};
use crate::collider::{PoseExtrapolation, PosedCollider};

impl GpuSimulation {
    /// Replaces the colliders for the following steps (each validated here; on an error nothing
    /// changes). They need the DFSPH solver ([`GpuSimError::CollidersNeedDfsph`]); at most
    /// [`MAX_COLLIDERS`](super::MAX_COLLIDERS). Moving colliders are set again each frame with their
    /// new pose and velocity (one buffer write; a mesh's grid is uploaded when the set of meshes
    /// changes, and when the grids outgrow the collider buffer the DFSPH and split bind groups
    /// are rebuilt around the new one: no pipeline is compiled). The new poses are the poses at
    /// the start of the next recorded step (the anchor); the modes of
    /// [`GpuSimulation::set_collider_extrapolations`] stay by index: set them again for a list
    /// in another order.
    pub fn set_colliders(&mut self, ctx: &GpuContext, colliders: &[PosedCollider]) -> Result<(), GpuSimError> {
        if !colliders.is_empty() && self.solver != PressureSolver::Dfsph {
            return Err(GpuSimError::CollidersNeedDfsph);
        }
        // On a growth the old buffer is left as it was, still bound by the old passes: if a
        // rebuild fails, everything goes back to it.
        let previous = self.colliders.clone();
        if self.colliders.set(ctx, colliders)? {
            let rebuilt = self.new_dfsph(ctx, self.dfsph.max_iterations, self.dfsph.list_slots(), self.dfsph.is_active()).and_then(|dfsph| {
                let split = GpuSplit::new(
                    ctx,
                    &self.params_buffer,
                    &self.adaptive_buffer,
                    &self.state,
                    &self.particles[1],
                    &self.interactions,
                    &self.particles[0],
                    &self.colliders.buffer,
                    self.merge.compaction.clone(),
                )?;
                Ok((dfsph, split))
            });
            match rebuilt {
                Ok((dfsph, mut split)) => {
                    split.set_drains(ctx, self.split.drains());
                    (self.dfsph, self.split) = (dfsph, split);
                }
                Err(e) => {
                    self.colliders = previous;
                    return Err(e);
                }
            }
        }
        // The new poses are the poses at the time the next recorded step starts.
        self.anchor_colliders();
        Ok(())
    }

    /// Sums the collider forces over the steps until [`GpuSimulation::clear_collider_forces`]
    /// (`true`; the plugin's mode: the mean over a frame's steps, the added-mass impulses of the
    /// frame's first step included), or over each step alone (`false`, the default; the contract
    /// tests'). Writes the colliders' header only on a change.
    pub fn set_collider_force_accumulation(&mut self, ctx: &GpuContext, accumulate: bool) {
        self.colliders.set_accumulate(ctx, accumulate);
    }

    /// Moves the colliders on along their own velocities between two posings (`true`; the
    /// plugin's mode, which poses them once a frame), or keeps each where it was posed (`false`,
    /// the default: the runner and the tests pose them before every step). While on, each step
    /// takes every collider as [`PosedCollider::advanced`] by the simulated time since its pose's
    /// time: by default the start of the first step recorded after [`GpuSimulation::set_colliders`]
    /// or [`GpuSimulation::anchor_colliders`] (per collider otherwise:
    /// [`GpuSimulation::set_collider_extrapolations`]). A paddle posed once a frame sweeps through
    /// the frame's steps instead of jumping at each frame. The time is read on the GPU (the anchor
    /// is a copy of the state's time words), so nothing is read back.
    pub fn set_collider_extrapolation(&mut self, ctx: &GpuContext, extrapolate: bool) {
        self.colliders.set_extrapolate(ctx, extrapolate);
    }

    /// Whether the steps extrapolate the colliders' poses.
    pub fn collider_extrapolation(&self) -> bool {
        self.colliders.extrapolates()
    }

    /// Takes the colliders as set as the poses at the start of the next recorded step (the
    /// plugin calls it each frame, before the frame's steps, whether or not the poses changed:
    /// a collider whose pose stays while it has a velocity is extrapolated over one frame at
    /// most). [`GpuSimulation::set_colliders`] does it too. For the
    /// [`PoseExtrapolation::FromFirstStep`] colliders ([`GpuSimulation::set_collider_extrapolations`]).
    pub fn anchor_colliders(&self) {
        self.anchor_pending.store(true, std::sync::atomic::Ordering::Relaxed);
    }

    /// How each collider (by index, as set) moves between posings while extrapolating (missing
    /// entries: [`PoseExtrapolation::FromFirstStep`]): from the first step after the anchor, from
    /// simulated time `time` (s; [`PoseExtrapolation::FromTime`]: a pose computed for a time the
    /// host knows, such as the latest readback's, which lags the GPU by the frames in flight, so
    /// the extrapolation covers that lag and a pose that stays while the host's time stands is
    /// carried on instead of put back), or held ([`PoseExtrapolation::Held`]). Kept until
    /// called again (written on a change); a non-finite `time` holds the `FromTime` ones.
    pub fn set_collider_extrapolations(&mut self, ctx: &GpuContext, modes: &[PoseExtrapolation], time: f64) {
        self.colliders.set_extrapolations(ctx, modes, time);
    }

    /// Zeroes the collider force sums (recorded into `encoder`).
    pub fn clear_collider_forces(&self, encoder: &mut wgpu::CommandEncoder) {
        self.colliders.clear_forces(encoder);
    }

    /// The colliders the steps use.
    pub fn colliders(&self) -> &[PosedCollider] {
        self.colliders.colliders()
    }

    /// The fluid's force and torque on each collider over the last step, or their sums since the
    /// last clear while accumulating (blocking readback: tests and tools).
    pub fn read_collider_forces(&self, ctx: &GpuContext) -> Vec<crate::collider::ColliderForce> {
        self.colliders.read_forces(ctx)
    }

    /// The buffer of the collider forces ([`FORCE_WORDS`](super::FORCE_WORDS) words per collider,
    /// [`decode_forces`](super::decode_forces)), for an asynchronous copy.
    pub fn collider_forces_buffer(&self) -> &wgpu::Buffer {
        &self.colliders.forces
    }
}
