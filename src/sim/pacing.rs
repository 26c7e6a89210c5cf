//! Frame-budget pacing: how many steps a frame takes under [`StepPacing::RealTime`].
//!
//! Each frame owes the simulation the wall-clock time since the last one (`lag`, seconds). The
//! steps that pay it off at the last step's `dt` are taken, bounded by what the budget allows:
//! `frame_budget_ms / gpu_ms_per_step` where the device measured its steps with timestamp
//! queries, else a step cap that falls by a quarter on each frame slower than `min_frame_rate`
//! and rises by one (an eighth when large) on each frame well within it. A frame that cannot pay
//! its debt drops it: the water moves in slow motion instead of the frames piling up behind a
//! debt that only grows.

use crate::control::{SimulationControl, StepPacing};

/// Longest frame (s) counted as owed simulated time: a hitch (loading, a debugger) does not turn
/// into a burst of steps.
pub const MAX_FRAME_DELTA: f32 = 0.1;

/// The planner's state, kept from frame to frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Pacer {
    /// Simulated time owed to the wall clock (s).
    lag: f64,
    /// Step cap without timestamp queries.
    cap: u32,
    /// Steps of the last frame.
    last: u32,
}

impl Default for Pacer {
    fn default() -> Self {
        Self { lag: 0.0, cap: 1, last: 0 }
    }
}

impl Pacer {
    /// Steps for this frame under `control`'s pacing. `dt` is the last step's time step (s; 0 when
    /// not known yet), `delta` the wall-clock time since the last frame (s), `gpu_ms_per_step`
    /// the measured GPU time of one step (ms; 0 where the device has no timestamp queries).
    pub fn plan(&mut self, control: &SimulationControl, dt: f32, delta: f32, gpu_ms_per_step: f32) -> u32 {
        if control.pacing == StepPacing::Fixed {
            self.lag = 0.0;
            return control.steps_per_frame;
        }
        let max = control.max_steps_per_frame.max(1);
        let delta = if delta.is_finite() { delta.clamp(0.0, MAX_FRAME_DELTA) } else { 0.0 };
        let timed = gpu_ms_per_step > 0.0 && gpu_ms_per_step.is_finite();
        if !timed {
            // No GPU timing: keep the frame rate from the frame time. The cap falls from what the
            // last frame took, and rises only while it is what held the steps back.
            let rate = control.min_frame_rate;
            if rate > 0.0 && delta > 1.0 / rate {
                self.cap = (self.cap.min(self.last.max(1)) * 3 / 4).max(1);
            } else if self.last >= self.cap && (rate <= 0.0 || delta < 0.8 / rate) {
                self.cap += (self.cap / 8).max(1);
            }
            self.cap = self.cap.min(max);
        }
        if !(dt > 0.0 && dt.is_finite()) {
            // The first frames: one step, to learn dt.
            self.last = 1;
            return 1;
        }
        let budget = if timed {
            let b = control.frame_budget_ms.max(0.0) / gpu_ms_per_step;
            (b.floor() as u32).max(1)
        } else {
            self.cap
        };
        self.lag += delta as f64;
        let owed = (self.lag / dt as f64).floor().min(u32::MAX as f64) as u32;
        let steps = owed.min(budget).min(max);
        self.lag -= steps as f64 * dt as f64;
        if steps < owed {
            // Cannot keep up: drop the debt (slow motion), keep less than a step of it.
            self.lag = self.lag.min(dt as f64);
        }
        self.last = steps;
        steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn real_time(budget_ms: f32) -> SimulationControl {
        SimulationControl { frame_budget_ms: budget_ms, ..SimulationControl::default() }
    }

    #[test]
    fn a_fast_device_steps_at_real_speed() {
        // 1 ms steps costing 0.1 ms each, 60 Hz frames: 16-17 steps a frame, 1 s simulated per
        // second (to within a step).
        let control = real_time(4.0);
        let mut pacer = Pacer::default();
        let frames = 600;
        let total: u32 = (0..frames).map(|_| pacer.plan(&control, 1e-3, 1.0 / 60.0, 0.1)).sum();
        let simulated = total as f64 * 1e-3;
        assert!((simulated - 10.0).abs() <= 1e-3 + 1e-9, "simulated {simulated} s in 10 s of frames");
    }

    #[test]
    fn a_slow_device_keeps_its_budget_and_drops_the_debt() {
        // 2 ms of GPU per step, a 4 ms budget: 2 steps a frame however long the frames are, and
        // the debt does not build up (a faster step later does not burst).
        let control = real_time(4.0);
        let mut pacer = Pacer::default();
        for _ in 0..100 {
            assert_eq!(pacer.plan(&control, 1e-4, 1.0 / 30.0, 2.0), 2);
        }
        let after = pacer.plan(&control, 2e-4, 1.0 / 60.0, 0.01);
        assert!((83..=84).contains(&after), "{after} steps after a slow stretch (0.0167 s / 2e-4 s = 83): the debt was kept");
    }

    #[test]
    fn without_timestamps_the_frame_rate_sets_the_cap() {
        let control = real_time(4.0);
        let mut pacer = Pacer::default();
        // Fast frames: the cap grows until the real-time need (0.0167 s / 2e-4 s = 83) is met.
        let mut steps = 0;
        for _ in 0..200 {
            steps = pacer.plan(&control, 2e-4, 1.0 / 60.0, 0.0);
        }
        assert!((83..=84).contains(&steps), "{steps}");
        // Slow frames (20 Hz, below 30 Hz): the cap falls by a quarter each frame, down to 1.
        let first = pacer.plan(&control, 2e-4, 0.05, 0.0);
        assert!(first < steps, "{first}");
        for _ in 0..40 {
            steps = pacer.plan(&control, 2e-4, 0.05, 0.0);
        }
        assert_eq!(steps, 1);
    }

    #[test]
    fn fixed_pacing_and_bad_inputs() {
        let mut pacer = Pacer::default();
        assert_eq!(pacer.plan(&SimulationControl::fixed(7), 1e-3, 1.0, 5.0), 7);
        let control = real_time(4.0);
        // No dt yet: one step.
        assert_eq!(pacer.plan(&control, 0.0, 1.0 / 60.0, 0.0), 1);
        // NaN or infinite inputs never give more than the cap, nor panic.
        assert!(pacer.plan(&control, f32::NAN, f32::NAN, f32::NAN) <= 1);
        assert!(pacer.plan(&control, 1e-3, f32::INFINITY, f32::INFINITY) <= control.max_steps_per_frame);
        // A hitch counts as at most MAX_FRAME_DELTA.
        let mut pacer = Pacer::default();
        let burst = pacer.plan(&control, 1e-3, 5.0, 1e-4);
        assert!((99..=100).contains(&burst), "{burst}");
        // A zero budget still steps (one a frame).
        assert_eq!(Pacer::default().plan(&real_time(0.0), 1e-3, 0.05, 1.0), 1);
    }
}
