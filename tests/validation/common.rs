//! Helpers shared by the validation scenarios.

use bevy_adaptive_sph::prelude::*;

/// Runs the solver until the simulated time reaches `t_end`, calling `each` after every step.
pub fn run_until(solver: &mut ReferenceSolver, t_end: f64, mut each: impl FnMut(&ReferenceSolver, &FluidStats)) {
    while solver.time() < t_end {
        let stats = solver.step().unwrap_or_else(|e| panic!("step {} failed: {e}", solver.step_count() + 1));
        each(solver, &stats);
    }
}

/// The scene with the paper's weakly compressible solver (the tests written for it pin it: the
/// crate's default is DFSPH, which has its own tests in `dfsph`).
pub fn wcsph(mut scene: SceneDescription) -> SceneDescription {
    scene.sph.solver = PressureSolver::Wcsph;
    scene
}
