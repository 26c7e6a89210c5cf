//! Where a step's GPU time goes: timestamp queries at the start and end of every compute pass of
//! one recorded step ([`profile`], [`super::engine::GpuSimulation::profile_step`]). For tools and
//! the bench (`bench` prints the passes that take the most time per configuration); the plugin's
//! per-frame figures are the whole step's and its phases' (`FluidStats::gpu_ms_per_step`,
//! `FluidStats::gpu_phase_ms`).
//!
//! Every engine pass begins through the crate's `begin_pass`: while a step is being profiled on
//! the calling thread, it adds the pass's two timestamp writes; otherwise it begins the pass as
//! before (no queries, nothing recorded).

use std::cell::RefCell;
use std::fmt;

use super::context::GpuContext;

/// Most passes one profile times (two queries each); passes after them run untimed and are
/// counted in [`StepProfile::untimed`].
pub const MAX_TIMED_PASSES: u32 = 1024;

thread_local! {
    static RECORDER: RefCell<Option<Recorder>> = const { RefCell::new(None) };
}

/// The query set of the profile being recorded on this thread, and the label of each pass timed.
struct Recorder {
    queries: wgpu::QuerySet,
    labels: Vec<String>,
    untimed: u32,
}

impl Recorder {
    /// The query set and the pass's index in it, or `None` once it is full.
    fn claim(&mut self, label: &str) -> Option<(&wgpu::QuerySet, u32)> {
        if self.labels.len() as u32 >= MAX_TIMED_PASSES {
            self.untimed += 1;
            return None;
        }
        self.labels.push(label.to_string());
        Some((&self.queries, self.labels.len() as u32 - 1))
    }
}

/// Begins a compute pass labelled `label`, with timestamps at its start and end while
/// [`profile`] records on this thread. Every compute pass of the engine begins here.
pub(crate) fn begin_pass<'e>(encoder: &'e mut wgpu::CommandEncoder, label: &str) -> wgpu::ComputePass<'e> {
    RECORDER.with_borrow_mut(|recorder| {
        let timestamp_writes = recorder.as_mut().and_then(|r| r.claim(label)).map(|(query_set, k)| wgpu::ComputePassTimestampWrites {
            query_set,
            beginning_of_pass_write_index: Some(2 * k),
            end_of_pass_write_index: Some(2 * k + 1),
        });
        encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes })
    })
}

/// The GPU time of the passes with one label in a profile (a label recorded several times, such
/// as a solver iteration's, is summed).
#[derive(Clone, Debug, PartialEq)]
pub struct PassTime {
    /// The pass's label (`"sph:pass:..."`).
    pub label: String,
    /// Milliseconds, summed over the passes with this label.
    pub ms: f64,
    /// How many passes had this label.
    pub count: u32,
}

/// The passes of what [`profile`] recorded, in the order each label was first recorded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepProfile {
    /// Per label.
    pub passes: Vec<PassTime>,
    /// Passes recorded after the first [`MAX_TIMED_PASSES`], not timed.
    pub untimed: u32,
}

impl StepProfile {
    /// The sum of the timed passes (ms): the step's time in passes, without the gaps between
    /// them.
    pub fn total_ms(&self) -> f64 {
        self.passes.iter().map(|p| p.ms).sum()
    }

    /// The passes from the most to the least time.
    pub fn by_time(&self) -> Vec<&PassTime> {
        let mut passes: Vec<&PassTime> = self.passes.iter().collect();
        passes.sort_by(|a, b| b.ms.total_cmp(&a.ms));
        passes
    }
}

/// Why a profile could not be taken.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ProfileError {
    /// The device has no timestamp queries ([`wgpu::Features::TIMESTAMP_QUERY`]).
    NoTimestamps,
    /// A profile is already being recorded on this thread.
    Nested,
}

impl fmt::Display for ProfileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoTimestamps => write!(f, "the device has no timestamp queries (wgpu::Features::TIMESTAMP_QUERY), so passes cannot be timed on it"),
            Self::Nested => write!(f, "a profile is already being recorded on this thread"),
        }
    }
}

impl std::error::Error for ProfileError {}

/// Removes this thread's recorder when dropped (also when `record` panics).
struct Installed;

impl Drop for Installed {
    fn drop(&mut self) {
        RECORDER.with_borrow_mut(|r| *r = None);
    }
}

/// Records what `record` encodes with a timestamp pair around every pass begun by
/// `begin_pass`, submits it, waits for the device and returns each label's GPU time. The work
/// is real: a recorded step advances the simulation. Blocking; tools and tests only. Every pass
/// begun on this thread meanwhile takes a query pair, also one recorded into another encoder
/// (whose times mean nothing unless that encoder runs first).
pub fn profile(ctx: &GpuContext, record: impl FnOnce(&mut wgpu::CommandEncoder)) -> Result<StepProfile, ProfileError> {
    if !ctx.device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
        return Err(ProfileError::NoTimestamps);
    }
    if RECORDER.with_borrow(|r| r.is_some()) {
        return Err(ProfileError::Nested);
    }
    let queries = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
        label: Some("sph:query:pass-profile"),
        ty: wgpu::QueryType::Timestamp,
        count: 2 * MAX_TIMED_PASSES,
    });
    RECORDER.with_borrow_mut(|r| *r = Some(Recorder { queries, labels: Vec::new(), untimed: 0 }));
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:profile") });
    let recorder = {
        let _installed = Installed;
        record(&mut encoder);
        RECORDER.with_borrow_mut(Option::take).expect("the recorder installed above")
    };
    let timed = recorder.labels.len() as u32;
    if timed == 0 {
        ctx.queue.submit([encoder.finish()]);
        return Ok(StepProfile { passes: Vec::new(), untimed: recorder.untimed });
    }
    let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("sph:buffer:pass-profile"),
        size: 2 * timed as u64 * 8,
        usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    encoder.resolve_query_set(&recorder.queries, 0..2 * timed, &resolve, 0);
    ctx.queue.submit([encoder.finish()]);
    let ticks: Vec<u64> = ctx.read_back(&resolve, 2 * timed as usize);
    let ms_per_tick = ctx.queue.get_timestamp_period() as f64 * 1e-6;
    let mut passes: Vec<PassTime> = Vec::new();
    for (label, pair) in recorder.labels.into_iter().zip(ticks.chunks_exact(2)) {
        let ms = pair[1].saturating_sub(pair[0]) as f64 * ms_per_tick;
        match passes.iter_mut().find(|p| p.label == label) {
            Some(p) => {
                p.ms += ms;
                p.count += 1;
            }
            None => passes.push(PassTime { label, ms, count: 1 }),
        }
    }
    Ok(StepProfile { passes, untimed: recorder.untimed })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scan::{GpuScan, ScanLength};

    #[test]
    fn every_pass_is_timed_under_its_label_and_the_work_is_done() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let input: Vec<u32> = (0..300_000u32).map(|i| i % 3).collect();
        let scan = GpuScan::new(&ctx, "test", input.len() as u32, ScanLength::Static(input.len() as u32)).unwrap();
        let data = ctx.storage_init("sph:buffer:test-data", &input);
        let bindings = scan.bind(&ctx, &data, None).unwrap();
        let profile = profile(&ctx, |encoder| {
            scan.encode(encoder, &bindings);
            scan.encode(encoder, &bindings);
        })
        .unwrap_or_else(|e| panic!("lavapipe has timestamp queries: {e}"));
        let labels: Vec<(&str, u32)> = profile.passes.iter().map(|p| (p.label.as_str(), p.count)).collect();
        assert_eq!(labels, [("sph:pass:scan-args", 2), ("sph:pass:scan", 2)]);
        assert_eq!(profile.untimed, 0);
        assert!(profile.passes.iter().all(|p| p.ms.is_finite() && p.ms >= 0.0));
        assert!(profile.passes[1].ms > 0.0, "a scan of 300,000 elements takes time: {profile:?}");
        assert!((profile.total_ms() - profile.passes.iter().map(|p| p.ms).sum::<f64>()).abs() < 1e-12);
        assert_eq!(profile.by_time()[0].label, "sph:pass:scan");
        // Scanned twice: the exclusive scan of the exclusive scan.
        let once = crate::reference::scan::exclusive_scan(&input).0;
        let twice = crate::reference::scan::exclusive_scan(&once).0;
        assert_eq!(ctx.read_back::<u32>(&data, input.len()), twice);
        // Passes begun outside a profile carry no queries and are not recorded anywhere.
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        scan.encode(&mut encoder, &bindings);
        ctx.queue.submit([encoder.finish()]);
        assert!(RECORDER.with_borrow(|r| r.is_none()));
    }

    #[test]
    fn passes_past_the_query_set_are_counted_and_profiles_do_not_nest() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let mut nested = None;
        let profile = profile(&ctx, |encoder| {
            for _ in 0..MAX_TIMED_PASSES + 5 {
                drop(begin_pass(encoder, "sph:pass:test-empty"));
            }
            nested = Some(super::profile(&ctx, |_| {}));
        })
        .unwrap();
        assert_eq!(nested, Some(Err(ProfileError::Nested)));
        assert_eq!(profile.passes.len(), 1);
        assert_eq!(profile.passes[0].count, MAX_TIMED_PASSES);
        assert_eq!(profile.untimed, 5);
        // The recorder is gone after a profile, so the next one starts empty.
        let empty = super::profile(&ctx, |_| {}).unwrap();
        assert_eq!(empty, StepProfile::default());
    }
}
