//! The render-world side of [`AdaptiveSphPlugin`](super::plugin::AdaptiveSphPlugin): the GPU
//! simulation as a resource, the system that records the steps into the frame's command encoder,
//! and the asynchronous statistics readback.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use bevy::prelude::*;
use bevy::render::renderer::{RenderAdapterInfo, RenderContext, RenderDevice, RenderQueue};

use super::precision::Precision;
use super::context::{GpuContext, TIMESTAMP_FEATURES};
use super::engine::{GpuSimulation, GpuStepState};
use super::pipelines::{PipelineError, SphPipelines};
use super::extract::{ActiveParams, PipelineReport, SphColliders, SphDrains, SphEmitters, SphFeedback, SphFrame, SphUpload};
use super::stats::GpuFluidStats;
use crate::gpu::AdapterSummary;
use crate::params::PressureSolver;
use crate::scene::FluidDomain;

const STATS_BYTES: u64 = std::mem::size_of::<GpuFluidStats>() as u64;
const STATE_BYTES: u64 = std::mem::size_of::<GpuStepState>() as u64;
/// Timestamps (u64 ticks): around a frame's steps, at the end of each phase of its first step, and
/// after its surface list (the `STAMP_*` indices).
const TIMER_BYTES: u64 = 8 * STAMPS as u64;
const STAMPS: u32 = 7;
/// Before the frame's steps.
const STAMP_START: u32 = 0;
/// After the frame's steps.
const STAMP_STEPS_END: u32 = 1;
/// After each phase of the first step: merge, interact, update, split (2 + `StepPhase` order).
const STAMP_PHASES: u32 = 2;
/// After the surface list.
const STAMP_SURFACE_END: u32 = 6;
const STAGING_BUFFERS: usize = 3;
/// The collider forces copied with the statistics.
const FORCES_BYTES: u64 = (super::colliders::MAX_COLLIDERS * super::colliders::FORCE_WORDS * 4) as u64;

/// Timestamp queries around a frame's steps, on devices that allow them inside an encoder: the
/// GPU time per step that frame-budget pacing spends against, and where it goes by phase.
struct StepTimer {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    /// Milliseconds per timestamp tick.
    ms_per_tick: f64,
}

impl StepTimer {
    /// The timer, or `None` where the device has no timestamp queries inside encoders.
    fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Option<Self> {
        if !device.features().contains(TIMESTAMP_FEATURES) {
            return None;
        }
        let queries = device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("sph:query:frame-steps"), ty: wgpu::QueryType::Timestamp, count: STAMPS });
        let resolve = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("sph:buffer:frame-steps-timestamps"),
            size: TIMER_BYTES,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        Some(Self { queries, resolve, ms_per_tick: queue.get_timestamp_period() as f64 * 1e-6 })
    }
}

struct Staging {
    buffer: wgpu::Buffer,
    /// Steps between the timestamps copied with the statistics (0: not timed).
    timed_steps: u32,
    /// The entities of the colliders whose forces were copied (empty: none).
    collider_entities: Vec<Entity>,
    /// Steps the copied force sums ran over.
    force_steps: u32,
    /// Copied into this frame; to be mapped after submission.
    copied: bool,
    /// `map_async` requested.
    mapping: bool,
    /// Set by the map callback.
    ready: Arc<AtomicBool>,
}

/// The simulation in the render world.
#[derive(Resource)]
pub struct RenderSph {
    ctx: Option<GpuContext>,
    /// The precision the context is made with (from the `Precision` resource in `finish`).
    precision: Precision,
    sim: Option<GpuSimulation>,
    domain: Option<FluidDomain>,
    active: ActiveParams,
    upload_generation: u64,
    staging: Vec<Staging>,
    feedback: SphFeedback,
    /// Splits were suppressed at the current capacity (seen in the last readback).
    wants_growth: bool,
    /// Incremented whenever `sim` is replaced (new scene, growth, error), so users of its buffers
    /// (the render grid) rebind.
    generation: u64,
    /// `(simulation generation, emitter generation, drain generation)` last applied.
    emitters_applied: (u64, u64, u64),
    /// `(simulation generation, collider generation)` last applied, and the colliders' entities.
    colliders_applied: (u64, u64),
    collider_entities: Vec<Entity>,
    /// The last refusal of the colliders (logged once, not every frame a collider moves).
    collider_error: Option<String>,
    /// The pipeline set compiling on its own thread (see [`RenderSph::start`]).
    compiling: Option<std::thread::JoinHandle<Compiled>>,
    /// Timestamps around the steps (devices with timestamp queries).
    timer: Option<StepTimer>,
    /// Measured GPU ms per step, smoothed over readbacks (0: not measured).
    gpu_ms_per_step: f32,
    /// Measured GPU ms per phase, smoothed the same way.
    gpu_phase_ms: crate::stats::GpuPhaseTimes,
    /// `GpuStepState::truncated_solves` at the last readback.
    truncated_seen: u32,
    /// `SimulationControl::adaptive_recording` of the last frame.
    adaptive_recording: bool,
    /// The loop-limit warning was logged (once per app).
    loop_limit_warned: bool,
    /// Why stepping stopped: a readback found a fault (`FluidStats::fault`); cleared by a new
    /// simulation (a scene or a reset).
    halted: Option<String>,
    /// The next frame puts the checkpoint back (after a fault), whatever its statistics say.
    restore_pending: bool,
}

/// What the compiling thread hands back: the set (or the failed pipeline), the pipelines it
/// created and the time it took.
type Compiled = (Result<SphPipelines, PipelineError>, u64, std::time::Duration);

impl RenderSph {
    /// Nothing simulated yet.
    pub fn new(feedback: SphFeedback) -> Self {
        Self {
            ctx: None,
            sim: None,
            domain: None,
            active: ActiveParams::default(),
            upload_generation: 0,
            staging: Vec::new(),
            feedback,
            wants_growth: false,
            generation: 0,
            emitters_applied: (0, 0, 0),
            colliders_applied: (0, 0),
            collider_entities: Vec::new(),
            collider_error: None,
            compiling: None,
            timer: None,
            gpu_ms_per_step: 0.0,
            gpu_phase_ms: Default::default(),
            truncated_seen: 0,
            adaptive_recording: true,
            loop_limit_warned: false,
            precision: Precision::default(),
            halted: None,
            restore_pending: false,
        }
    }

    /// The precision the context will be made with (before [`RenderSph::start`]).
    pub fn set_precision(&mut self, precision: Precision) {
        self.precision = precision;
    }

    /// Creates the device context and starts compiling the pipeline set on a background thread
    /// (called from the plugin's `finish`, before the first frame): frames go on meanwhile, and the
    /// first scene waits only for what is left of the compilation.
    pub fn start(&mut self, device: &RenderDevice, queue: &RenderQueue, info: &RenderAdapterInfo) {
        let precision = self.precision;
        let info = &info.0;
        let adapter = AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: format!("{} {}", info.driver, info.driver_info),
        };
        let (wgpu_device, wgpu_queue) = (device.wgpu_device().clone(), wgpu::Queue::clone(&queue.0));
        self.staging = (0..STAGING_BUFFERS)
            .map(|_| Staging {
                buffer: wgpu_device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("sph:buffer:stats-staging"),
                    size: STATS_BYTES + STATE_BYTES + TIMER_BYTES + FORCES_BYTES,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }),
                timed_steps: 0,
                collider_entities: Vec::new(),
                force_steps: 0,
                copied: false,
                mapping: false,
                ready: Arc::new(AtomicBool::new(false)),
            })
            .collect();
        self.timer = StepTimer::new(&wgpu_device, &wgpu_queue);
        let compiler = GpuContext::from_device(wgpu_device.clone(), wgpu_queue.clone(), adapter.clone()).with_precision(precision);
        self.ctx = Some(GpuContext::from_device(wgpu_device, wgpu_queue, adapter).with_precision(precision));
        let spawned = std::thread::Builder::new().name("sph:pipelines".into()).spawn(move || {
            let start = std::time::Instant::now();
            let set = SphPipelines::new(&compiler);
            (set, compiler.pipelines_created(), start.elapsed())
        });
        match spawned {
            Ok(handle) => self.compiling = Some(handle),
            // No thread: the first scene compiles the set in the render world.
            Err(e) => warn!("AdaptiveSphPlugin: cannot start the pipeline compilation thread ({e}); compiling at the first scene"),
        }
    }

    /// Takes the compiled set in once its thread is done (or, with `wait`, waits for it) and tells
    /// the main world.
    fn poll_pipelines(&mut self, wait: bool) {
        let Some(ctx) = &self.ctx else { return };
        if let Some(handle) = self.compiling.take_if(|h| wait || h.is_finished()) {
            let (set, created, took) = handle.join().unwrap_or_else(|_| {
                (Err(PipelineError { label: "sph:pipelines".into(), message: "the compiling thread panicked".into() }), 0, Default::default())
            });
            let report = match &set {
                Ok(set) => Ok(PipelineReport { pipelines: set.kernels().len(), created, seconds: took.as_secs_f64() }),
                Err(e) => Err(e.to_string()),
            };
            ctx.install_pipelines(set.map(Arc::new), created);
            self.feedback.0.lock().expect("feedback lock").pipelines = Some(report);
        }
    }

    /// The device context (once the first frame was prepared).
    pub fn context(&self) -> Option<&GpuContext> {
        self.ctx.as_ref()
    }

    /// The simulation, when a scene is running.
    pub fn simulation(&self) -> Option<&GpuSimulation> {
        self.sim.as_ref()
    }

    /// The channel back to the main world.
    pub fn feedback(&self) -> &SphFeedback {
        &self.feedback
    }

    /// Changes whenever [`RenderSph::simulation`] is replaced.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    fn report_error(&self, error: String) {
        self.feedback.0.lock().expect("feedback lock").error = Some(error);
    }
}

/// Applies new scenes, parameter changes, emitters and buffer growth.
#[allow(clippy::too_many_arguments, reason = "a Bevy system: one parameter per resource it reads")]
pub fn prepare_simulation(
    mut sph: ResMut<RenderSph>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    info: Res<RenderAdapterInfo>,
    upload: Option<Res<SphUpload>>,
    active: Option<Res<ActiveParams>>,
    frame: Option<Res<SphFrame>>,
    emitters: Option<Res<SphEmitters>>,
    drains: Option<Res<SphDrains>>,
    colliders: Option<Res<SphColliders>>,
) {
    let sph = &mut *sph;
    if sph.ctx.is_none() {
        // The plugin's `finish` starts this; here for a render app set up without it.
        sph.start(&device, &queue, &info);
    }
    let new_scene = upload.as_ref().is_some_and(|u| u.generation != sph.upload_generation && u.domain.is_some());
    // A new scene needs the set: it waits for what is left of the compilation (frames without a
    // scene never wait).
    sph.poll_pipelines(new_scene);
    let ctx = sph.ctx.as_ref().expect("context created above");
    if let Some(active) = &active
        && active.generation != sph.active.generation
    {
        sph.active = (**active).clone();
        if let (Some(sim), Some(domain)) = (&mut sph.sim, &sph.domain) {
            sim.set_params(ctx, domain, &sph.active.sph, &sph.active.adaptive);
        }
    }
    if let Some(upload) = &upload
        && upload.generation != sph.upload_generation
        && upload.domain.is_none()
    {
        // The scene was removed: drop the simulation (its buffers go with it).
        sph.upload_generation = upload.generation;
        if sph.sim.take().is_some() {
            sph.generation += 1;
        }
        sph.domain = None;
    }
    if let Some(upload) = &upload
        && upload.generation != sph.upload_generation
        && let Some(domain) = upload.domain
    {
        sph.upload_generation = upload.generation;
        if ctx.pipelines().is_err() {
            // Reported once at start-up (`SimulationStatus::GpuError` names the pipeline).
            return;
        }
        let n = upload.particles.len() as u32;
        let limit = frame.as_ref().map_or(u32::MAX, |f| f.max_capacity).min(sph.active.adaptive.particle_capacity);
        let requested = frame.as_ref().map_or(0, |f| f.initial_capacity);
        let automatic = if requested == 0 { (4 * n).max(65_536) } else { requested };
        let capacity = automatic.min(limit).max(n);
        sph.generation += 1;
        sph.halted = None;
        sph.restore_pending = false;
        match GpuSimulation::new(ctx, &domain, &sph.active.sph, &sph.active.adaptive, &upload.particles, capacity) {
            Ok(mut sim) => {
                // The last good state, put back when a readback finds a fault.
                if let Err(e) = sim.enable_checkpoint(ctx, &sph.active.sph) {
                    warn!("AdaptiveSphPlugin: no checkpoint of the last good state: {e}");
                }
                sph.sim = Some(sim);
                sph.domain = Some(domain);
            }
            Err(e) => {
                sph.sim = None;
                let msg = e.to_string();
                sph.report_error(msg);
            }
        }
    }
    // Emitters and drains go with each new simulation (growth carries them over) and with every
    // change, together: the drains are cleared first, so that a new emitter is never checked
    // against a drain that is on its way out.
    let drain_generation = drains.as_ref().map_or(0, |d| d.generation);
    if let (Some(emitters), Some(sim), Some(domain)) = (&emitters, &mut sph.sim, &sph.domain)
        && sph.emitters_applied != (sph.generation, emitters.generation, drain_generation)
    {
        sph.emitters_applied = (sph.generation, emitters.generation, drain_generation);
        let _ = sim.set_drains(ctx, domain, &[]);
        if let Err(e) = sim.set_emitters(ctx, &emitters.list, &sph.active.sph) {
            error!("AdaptiveSphPlugin: {e}");
        }
        if let Some(drains) = &drains
            && let Err(e) = sim.set_drains(ctx, domain, &drains.list)
        {
            error!("AdaptiveSphPlugin: FluidDrains refused: {e}");
        }
    }
    // Colliders likewise (a moving one changes every frame: one buffer write).
    if let (Some(colliders), Some(sim)) = (&colliders, &mut sph.sim)
        && sph.colliders_applied != (sph.generation, colliders.generation)
    {
        sph.colliders_applied = (sph.generation, colliders.generation);
        // The forces read back are the mean over a frame's steps: a body's velocity changes once a
        // frame, and the water's reaction to it (the added mass) comes in the frame's first step.
        sim.set_collider_force_accumulation(ctx, true);
        // Posed once a frame: the frame's steps move each collider on along its velocity, from
        // the frame's first step or from the time of the readback it was posed at, or hold it
        // (PoseExtrapolation).
        sim.set_collider_extrapolation(ctx, true);
        match sim.set_colliders(ctx, &colliders.list) {
            Ok(()) => {
                sph.collider_entities = colliders.entities.clone();
                sph.collider_error = None;
            }
            Err(e) => {
                let msg = e.to_string();
                if sph.collider_error.as_ref() != Some(&msg) {
                    error!("AdaptiveSphPlugin: FluidColliders refused: {msg}");
                    sph.collider_error = Some(msg);
                }
                sph.collider_entities.clear();
            }
        }
    }
    // How each collider moves through the frame's steps, and the fluid time the FromTime ones
    // are posed at (written on a change), for the set that was accepted. After a refusal the
    // last accepted colliders stay on the GPU, no longer posed: held where they are (the
    // extrapolation off until a set is accepted again).
    if let Some(sim) = &mut sph.sim
        && !sim.colliders().is_empty()
    {
        match &colliders {
            Some(colliders) if sph.collider_entities == colliders.entities => {
                sim.set_collider_extrapolations(ctx, &colliders.extrapolations, colliders.pose_time.unwrap_or(f64::NAN));
            }
            _ => sim.set_collider_extrapolation(ctx, false),
        }
    }
    if sph.wants_growth {
        sph.wants_growth = false;
        let limit = frame.as_ref().map_or(u32::MAX, |f| f.max_capacity).min(sph.active.adaptive.particle_capacity);
        if let (Some(sim), Some(domain)) = (&sph.sim, &sph.domain)
            && sim.capacity < limit
        {
            let target = sim.capacity.saturating_mul(2).min(limit);
            match sim.grow(ctx, domain, &sph.active.sph, &sph.active.adaptive, target) {
                Ok(mut grown) => {
                    if let Err(e) = grown.enable_checkpoint(ctx, &sph.active.sph) {
                        warn!("AdaptiveSphPlugin: no checkpoint of the last good state: {e}");
                    }
                    info!("AdaptiveSphPlugin: particle buffers grown from {} to {target}", sim.capacity);
                    sph.sim = Some(grown);
                    sph.generation += 1;
                    // The grown simulation carries the emitters, their state and the colliders over.
                    sph.emitters_applied.0 = sph.generation;
                    sph.colliders_applied.0 = sph.generation;
                }
                Err(e) => warn!("AdaptiveSphPlugin: cannot grow the particle buffers to {target}: {e}"),
            }
        }
    }
    // The checkpoint's speed limit, and after a fault one frame that puts the last good state back.
    let (max_speed, restore) = (sph.active.sph.max_speed, sph.restore_pending);
    if let Some(sim) = &mut sph.sim {
        sim.set_checkpoint_control(ctx, max_speed, restore);
    }
}

/// Records this frame's steps (and the statistics copy) into the frame's command encoder.
pub fn run_simulation(mut render_context: RenderContext, mut sph: ResMut<RenderSph>, frame: Option<Res<SphFrame>>) {
    let Some(frame) = frame else { return };
    let sph = &mut *sph;
    let Some(sim) = &sph.sim else { return };
    sph.adaptive_recording = frame.adaptive_recording;
    if !frame.adaptive_recording {
        sim.dfsph().set_recorded_iterations(u32::MAX);
    }
    let encoder = render_context.command_encoder();
    // After a readback found a fault: no more steps, and once the last good state put back
    // (steps ran on the state since; the statistics of this frame are then those put back).
    let steps = if sph.halted.is_some() { 0 } else { frame.steps };
    if sph.restore_pending {
        sim.encode_stats(encoder);
        sim.encode_checkpoint(encoder);
        sph.restore_pending = false;
    }
    // The statistics (and, where the device has them, timestamps around the steps) go to a free
    // staging buffer on readback frames.
    let staging = if frame.read_stats { sph.staging.iter_mut().find(|s| !s.copied && !s.mapping) } else { None };
    let timer = sph.timer.as_ref().filter(|_| staging.is_some() && steps > 0);
    if let Some(timer) = timer {
        encoder.write_timestamp(&timer.queries, STAMP_START);
    }
    let forces = !sph.collider_entities.is_empty() && steps > 0;
    if forces {
        sim.clear_collider_forces(encoder);
    }
    if !sim.colliders().is_empty() && steps > 0 {
        // The FromFirstStep colliders' poses are this frame's: their extrapolation starts again
        // at its first step.
        sim.anchor_colliders();
    }
    for i in 0..steps {
        match timer.filter(|_| i == 0) {
            // The first step's phases are timed too: where the time goes.
            Some(timer) => sim.encode_step_marked(encoder, &mut |encoder, phase| encoder.write_timestamp(&timer.queries, STAMP_PHASES + phase as u32)),
            None => sim.encode_step(encoder),
        }
    }
    if let Some(timer) = timer {
        encoder.write_timestamp(&timer.queries, STAMP_STEPS_END);
    }
    // Once per frame, after its last step (also with none: a new or paused simulation): the
    // render grid, recorded next, reads the list; the next step's merge overwrites it.
    sim.encode_surface_phase(encoder);
    if let Some(timer) = timer {
        encoder.write_timestamp(&timer.queries, STAMP_SURFACE_END);
        encoder.resolve_query_set(&timer.queries, 0..STAMPS, &timer.resolve, 0);
    }
    if let Some(staging) = staging {
        sim.encode_stats(encoder);
        encoder.copy_buffer_to_buffer(sim.stats_buffer(), 0, &staging.buffer, 0, STATS_BYTES);
        encoder.copy_buffer_to_buffer(&sim.state, 0, &staging.buffer, STATS_BYTES, STATE_BYTES);
        // Kept as the last good state, or (the statistics found a fault) put back at once; the
        // readback holds the state the statistics were taken of.
        sim.encode_checkpoint(encoder);
        staging.timed_steps = 0;
        if let Some(timer) = timer {
            encoder.copy_buffer_to_buffer(&timer.resolve, 0, &staging.buffer, STATS_BYTES + STATE_BYTES, TIMER_BYTES);
            staging.timed_steps = steps;
        }
        staging.collider_entities.clear();
        if forces {
            encoder.copy_buffer_to_buffer(sim.collider_forces_buffer(), 0, &staging.buffer, STATS_BYTES + STATE_BYTES + TIMER_BYTES, FORCES_BYTES);
            staging.collider_entities = sph.collider_entities.clone();
            staging.force_steps = steps;
        }
        staging.copied = true;
    }
}

/// After submission: maps the buffers copied this frame, and hands finished readbacks to the main
/// world.
pub fn finish_readback(mut sph: ResMut<RenderSph>) {
    let sph = &mut *sph;
    let Some(ctx) = &sph.ctx else { return };
    for staging in &mut sph.staging {
        if staging.copied {
            staging.copied = false;
            staging.mapping = true;
            let ready = staging.ready.clone();
            staging.buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                if r.is_ok() {
                    ready.store(true, Ordering::Release);
                }
            });
        }
    }
    let _ = ctx.device.poll(wgpu::PollType::Poll);
    let mut latest: Option<(GpuFluidStats, GpuStepState)> = None;
    // The first fault among the readbacks (a later one may show the state put back).
    let mut fault: Option<(GpuFluidStats, GpuStepState)> = None;
    let mut latest_forces: Option<(u32, Vec<Entity>, Vec<crate::collider::ColliderForce>)> = None;
    let ms_per_tick = sph.timer.as_ref().map_or(0.0, |t| t.ms_per_tick);
    for staging in &mut sph.staging {
        if staging.mapping && staging.ready.swap(false, Ordering::Acquire) {
            {
                let data = staging.buffer.slice(..).get_mapped_range();
                let stats: GpuFluidStats = bytemuck::pod_read_unaligned(&data[..STATS_BYTES as usize]);
                let state_end = (STATS_BYTES + STATE_BYTES) as usize;
                let state: GpuStepState = bytemuck::pod_read_unaligned(&data[STATS_BYTES as usize..state_end]);
                let faulty = stats.to_fluid_stats().fault(sph.active.sph.max_speed).is_some();
                // Once halted, a late faulty readback is not published: the state was put back.
                if latest.is_none_or(|(_, s)| state.step >= s.step) && !(faulty && sph.halted.is_some()) {
                    latest = Some((stats, state));
                }
                if faulty && fault.is_none_or(|(_, s)| state.step < s.step) {
                    fault = Some((stats, state));
                }
                if !staging.collider_entities.is_empty() && latest_forces.as_ref().is_none_or(|(step, _, _)| state.step >= *step) {
                    let at = (STATS_BYTES + STATE_BYTES + TIMER_BYTES) as usize;
                    let n = staging.collider_entities.len() * super::colliders::FORCE_WORDS;
                    let words: Vec<u32> = bytemuck::pod_collect_to_vec(&data[at..at + 4 * n]);
                    // Summed over the frame's steps: their mean.
                    let per_step = 1.0 / staging.force_steps.max(1) as f32;
                    let mean = super::colliders::decode_forces(&words)
                        .into_iter()
                        .map(|f| crate::collider::ColliderForce { force: f.force * per_step, torque: f.torque * per_step })
                        .collect();
                    latest_forces = Some((state.step, std::mem::take(&mut staging.collider_entities), mean));
                }
                if staging.timed_steps > 0 {
                    let ticks: [u64; STAMPS as usize] = bytemuck::pod_read_unaligned(&data[state_end..state_end + TIMER_BYTES as usize]);
                    let span = |from: u32, to: u32| (ticks[to as usize].saturating_sub(ticks[from as usize]) as f64 * ms_per_tick) as f32;
                    let ms = span(STAMP_START, STAMP_STEPS_END) / staging.timed_steps as f32;
                    if ms > 0.0 && ms.is_finite() {
                        // Smoothed: one frame's timing is noisy, the pacing should not jitter.
                        let smooth = |old: f32, new: f32| if old > 0.0 { 0.5 * (old + new) } else { new };
                        sph.gpu_ms_per_step = smooth(sph.gpu_ms_per_step, ms);
                        let p = &mut sph.gpu_phase_ms;
                        let phase = |k: u32| span(if k == 0 { STAMP_START } else { STAMP_PHASES + k - 1 }, STAMP_PHASES + k);
                        p.merge = smooth(p.merge, phase(0));
                        p.interact = smooth(p.interact, phase(1));
                        p.update = smooth(p.update, phase(2));
                        p.split = smooth(p.split, phase(3));
                        p.surface = smooth(p.surface, span(STAMP_STEPS_END, STAMP_SURFACE_END));
                    }
                }
            }
            staging.buffer.unmap();
            staging.mapping = false;
        }
    }
    if sph.halted.is_none()
        && let Some(found) = fault
    {
        // The first faulty readback is the one reported.
        latest = Some(found);
    }
    if let Some((stats, state)) = latest {
        if let Some(sim) = &sph.sim
            && sim.solver() == PressureSolver::Dfsph
            && sph.adaptive_recording
        {
            // About twice the iterations the solves took; twice as many after a truncation.
            let truncated = state.truncated_solves > sph.truncated_seen;
            sim.dfsph().adapt_recording(state.solver_iterations.max(state.divergence_iterations), truncated);
        }
        sph.truncated_seen = state.truncated_solves;
        if !sph.loop_limit_warned
            && let Some(warning) = state.loop_limit_warning(ctx)
        {
            warn!("AdaptiveSphPlugin: {warning}");
            sph.loop_limit_warned = true;
        }
        let mut fluid = stats.to_fluid_stats();
        fluid.step = state.step as u64;
        fluid.time = state.time();
        state.write_solver_stats(&mut fluid);
        fluid.gpu_ms_per_step = sph.gpu_ms_per_step;
        fluid.gpu_phase_ms = sph.gpu_phase_ms;
        if sph.halted.is_none()
            && let Some(reason) = fluid.fault(sph.active.sph.max_speed)
        {
            // The GPU put the last good state back in the frame of these statistics; no more
            // steps, and once more now (steps ran on it since).
            sph.feedback.0.lock().expect("feedback lock").diverged = Some(reason.clone());
            sph.halted = Some(reason);
            sph.restore_pending = true;
        }
        if stats.suppressed > 0 {
            sph.wants_growth = true;
        }
        let mut feedback = sph.feedback.0.lock().expect("feedback lock");
        feedback.stats = Some(fluid);
        if let Some((_, entities, forces)) = latest_forces {
            feedback.forces = Some((entities, forces));
        }
    }
}
