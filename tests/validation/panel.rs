//! The panel's logic without a window (issue 5): the field table covers every parameter, edits
//! are validated before they are applied, resets restore defaults, the history feeds the plots,
//! presets round-trip through RON.

use bevy::reflect::structs::Struct;
use bevy_adaptive_sph::panel::{list_presets, save_preset, FluidHistory, Group, ParamDraft, FIELDS};
use bevy_adaptive_sph::prelude::*;
use super::common::wcsph;

#[test]
fn the_panel_lists_every_parameter_with_a_widget() {
    let mut draft = ParamDraft::new(&SphParams::default(), &AdaptiveParams::default(), &MetaballParams::default());
    for (group, fields) in [
        (Group::Sph, SphParams::default().field_len()),
        (Group::Adaptive, AdaptiveParams::default().field_len()),
        (Group::Metaball, MetaballParams::default().field_len()),
    ] {
        let listed = FIELDS.iter().filter(|s| s.group == group).count();
        assert_eq!(listed, fields, "{}: {listed} of {fields} fields in the panel", group.name());
    }
    for spec in FIELDS {
        assert!(draft.field_mut(spec).is_some(), "{}.{} is not a field", spec.group.name(), spec.field);
        assert!(!spec.unit.is_empty());
    }
}

#[test]
fn an_invalid_edit_is_shown_and_not_applied() {
    let (mut sph, mut adaptive, mut metaball) = (SphParams::default(), AdaptiveParams::default(), MetaballParams::default());
    let mut draft = ParamDraft::new(&sph, &adaptive, &metaball);
    let cell = 0.002;

    // Valid: applied.
    draft.sph.speed_of_sound = 35.0;
    assert!(draft.commit(cell, &mut sph, &mut adaptive, &mut metaball));
    assert_eq!(sph.speed_of_sound, 35.0);
    assert_eq!(draft.error, None);

    // Invalid: the message names the field, the resources keep the last valid value.
    draft.metaball.c2 = 1.2;
    assert!(!draft.commit(cell, &mut sph, &mut adaptive, &mut metaball));
    let error = draft.error.clone().expect("a validation message");
    println!("invalid edit: {error}");
    assert!(error.contains("c2"), "{error}");
    assert_eq!(metaball.c2, MetaballParams::default().c2);

    // Reset to the default fixes it and applies the draft again.
    let spec = FIELDS.iter().find(|s| s.field == "c2").expect("c2 in the panel");
    draft.reset_field(spec);
    assert_eq!(draft.metaball.c2, MetaballParams::default().c2);
    draft.metaball.debug_view = true;
    assert!(draft.commit(cell, &mut sph, &mut adaptive, &mut metaball));
    assert!(metaball.debug_view);
    assert_eq!(draft.error, None);

    // A contradiction between fields is refused too.
    draft.adaptive.inner_threshold = draft.adaptive.surface_threshold + 0.1;
    assert!(!draft.commit(cell, &mut sph, &mut adaptive, &mut metaball));
    assert!(draft.error.as_deref().is_some_and(|e| e.contains("inner_threshold")), "{:?}", draft.error);
    assert_eq!(adaptive, AdaptiveParams::default());
}

#[test]
fn the_history_keeps_one_sample_per_step_and_restarts_on_reset() {
    let mut history = FluidHistory::with_capacity(3);
    let mut stats = FluidStats { particles: 100, surface: 30, inner: 50, rho_avg: 1000.0, ..Default::default() };
    for step in 1..=5 {
        stats.step = step;
        stats.time = step as f64 * 1e-3;
        stats.splits = step as u32;
        assert!(history.record(&stats));
        assert!(!history.record(&stats), "the same step twice");
    }
    assert_eq!(history.len(), 3, "capacity");
    assert_eq!(history.series(|s| s.splits as f64), vec![[0.003, 3.0], [0.004, 4.0], [0.005, 5.0]]);
    stats.step = 1;
    assert!(history.record(&stats));
    assert_eq!(history.len(), 1, "a reset starts the plots again");
}

#[test]
fn presets_round_trip_through_ron() {
    let dir = std::env::temp_dir().join(format!("sph-presets-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scene = wcsph(SceneDescription::dam_break(Some(2000)));
    let mut draft = ParamDraft::new(&scene.sph, &scene.adaptive, &MetaballParams::default());
    draft.sph.viscosity = 0.08;
    draft.adaptive.delta = 12.0;
    let path = dir.join("tuned.ron");
    save_preset(&scene, &draft, &path).unwrap();
    assert_eq!(list_presets(&dir), vec![path.clone()]);
    let loaded = SceneDescription::load(&path).unwrap();
    assert_eq!(loaded.sph, draft.sph);
    assert_eq!(loaded.adaptive, draft.adaptive);
    assert_eq!(loaded.domain, scene.domain);
    assert_eq!(loaded.blocks, scene.blocks);
    loaded.validate().unwrap();
    // The shipped presets load too.
    let shipped = list_presets(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets").as_path());
    assert!(shipped.len() >= 3, "{shipped:?}");
    for p in shipped {
        SceneDescription::load(&p).and_then(|s| s.validate()).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
