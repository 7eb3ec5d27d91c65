//! The held-out machinery: `copy-delta` and `local-regression` exact where they must be, the
//! selections pick the optimum of cases whose optimum is known, what training chose survives
//! save/load, every cache manifest carries `quality.expected_error`, an extrapolating neutral
//! raises the warning.

mod common;

use common::cli::{model_and_scans, ok, s};
use common::small_dataset;
use rigsynth::dataset::Dataset;
use rigsynth::eval::validate::train_validated;
use rigsynth::model::validation::{Tuned, ValidationSettings};
use rigsynth::model::{load_model, save_model, train, TrainSettings};
use rigsynth::synth::{synthesize, Method, ModelContext, SynthSettings};

/// `small_dataset`'s neutrals, every identity given identity 0's motion into every expression
/// (or, with `linear`, that motion scaled per vertex by the identity's own neutral bump height:
/// a motion the neutral predicts exactly, region by region).
fn shared_or_linear(ni: usize, ne: usize, linear: bool) -> Dataset {
    let mut ds = small_dataset(ni, ne);
    let nv = ds.n_vertices();
    let base: Vec<f32> = ds.shape(0, 0).to_vec();
    let deltas: Vec<Vec<f32>> = (0..ne)
        .map(|e| ds.shape(0, e).iter().zip(&base).map(|(a, b)| a - b).collect())
        .collect();
    for i in 0..ni {
        let n: Vec<f32> = ds.shape(i, 0).to_vec();
        for e in 1..ne {
            let o = (i * ne + e) * 3 * nv;
            for v in 0..nv {
                let f = if linear {
                    1.0 + 0.15 * (n[3 * v + 2] - base[3 * v + 2])
                } else {
                    1.0
                };
                for k in 0..3 {
                    ds.shapes[o + 3 * v + k] = n[3 * v + k] + f * deltas[e][3 * v + k];
                }
            }
        }
    }
    ds
}

fn quick(exclude: &str) -> TrainSettings {
    let mut t = TrainSettings {
        patches: 8,
        markers: 40,
        exclude: vec![exclude.into()],
        ..Default::default()
    };
    t.validation.folds = 0;
    t.regression.max_identities = 0;
    t
}

/// A validation of 3 folds × 2 expressions over one value per setting (the tests' grids
/// override what they vary).
fn small_grid() -> ValidationSettings {
    ValidationSettings {
        folds: 3,
        max_expressions: 2,
        global_prior: vec![3.0],
        vt02_prior: vec![1.0],
        identity_prior: vec![0.3],
        motion_fade_mm: vec![1.0],
        coarse_weight: vec![1.0],
        lambda_overlap: vec![0.1],
        lambda_consistency: vec![0.3],
        ..Default::default()
    }
}

fn max_distance(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| rigsynth::mesh::norm(rigsynth::mesh::sub(*p, *q)))
        .fold(0.0, f64::max)
}

/// `local-regression` predicts held-out identity `id` of `ds` in every expression at least twice
/// as close to the truth as `copy-delta` (maximum vertex distance).
fn regression_beats_the_copy(ds: &Dataset, model: &rigsynth::model::Model, id: usize) {
    let s = SynthSettings::for_model(model);
    let ctx = ModelContext::new(model, &s.solve, s.coarse_weight);
    let neutral = ds.template.with_points(ds.shape_points(id, 0));
    let all: Vec<usize> = (1..model.n_expressions()).collect();
    let lr = synthesize(&ctx, &neutral, &all, Method::LOCAL_REGRESSION, &s).unwrap();
    let copy = synthesize(&ctx, &neutral, &all, Method::COPY_DELTA, &s).unwrap();
    for ((a, b), &e) in lr.shapes.iter().zip(&copy.shapes).zip(&all) {
        let truth = ds.shape_points(id, e);
        assert!(
            max_distance(&a.points, &truth) < 0.5 * max_distance(&b.points, &truth),
            "{}",
            a.name
        );
    }
}

#[test]
fn copy_delta_and_local_regression_are_exact_when_identities_share_one_delta() {
    let ds = shared_or_linear(9, 5, false);
    let model = train(&ds, &quick("id08")).unwrap();
    let s = SynthSettings::for_model(&model);
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let neutral = ds.template.with_points(ds.shape_points(8, 0));
    let all: Vec<usize> = (1..model.n_expressions()).collect();
    for method in [Method::COPY_DELTA, Method::LOCAL_REGRESSION] {
        let rig = synthesize(&ctx, &neutral, &all, method, &s).unwrap();
        for (shape, &e) in rig.shapes.iter().zip(&all) {
            let truth = ds.shape_points(8, e);
            let d = max_distance(&shape.points, &truth);
            // f32 storage of the model's core, shapes of ~100 mm.
            assert!(d < 2e-3, "{} {}: {d} mm from the truth", method.name(), shape.name);
        }
    }
    // Its own held-out scores agree: every candidate, the copy included, is exact.
    let r = model.info.regression.as_ref().unwrap();
    assert!(r.candidates.iter().all(|c| c.position_error_mm < 2e-3), "{:?}", r.candidates);
}

#[test]
fn the_regression_selection_picks_the_best_candidate_and_a_neutral_predicted_motion_wants_little_ridge() {
    let ds = shared_or_linear(12, 4, true);
    let model = train(&ds, &quick("id11")).unwrap();
    let r = model.info.regression.as_ref().unwrap();
    let chosen = r
        .candidates
        .iter()
        .find(|c| c.regions == r.regions && c.ridge == Some(r.ridge))
        .unwrap();
    assert!(r.candidates.iter().all(|c| c.score >= chosen.score), "{:?}", r.candidates);
    // The motion is a per-vertex linear function of the neutral: the smallest ridge wins, far
    // below the copy's score.
    let smallest = TrainSettings::default()
        .regression
        .ridge_candidates
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    assert_eq!(r.ridge, smallest, "{:?}", r.candidates);
    assert!(chosen.score < 1.0, "{:?}", r.candidates);
    // And the held-out identity is predicted better than by the copy.
    regression_beats_the_copy(&ds, &model, 11);
}

#[test]
fn validation_chooses_by_the_result_and_its_choice_survives_save_and_load() {
    let ds = shared_or_linear(12, 4, true);
    let mut settings = quick("id11");
    settings.validation = ValidationSettings {
        global_prior: vec![3.0, 30.0],
        ..small_grid()
    };
    let mut model = train_validated(&ds, &settings).unwrap();
    let v = model.info.validation.clone().unwrap();
    assert_eq!(v.identities.len(), 3);
    // On a motion the neutral predicts linearly the regression wins, and is the default.
    assert_eq!(v.method, "local-regression", "{:?}", v.candidates);
    assert_eq!(Method::default_for(&model), Method::LOCAL_REGRESSION);
    // The chosen global-local settings are the best global-local candidate's.
    let best_gl = v
        .candidates
        .iter()
        .filter(|c| c.method == "global-local")
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .unwrap();
    assert_eq!(
        best_gl.settings,
        Tuned {
            vt02_prior: None,
            ..v.tuned.clone()
        }
    );
    assert!(v
        .candidates
        .iter()
        .any(|c| c.method == "global" && c.settings.vt02_prior == v.tuned.vt02_prior));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.rsm");
    save_model(&mut model, &path).unwrap();
    let back = load_model(&path, true).unwrap();
    assert_eq!(back.info.validation, model.info.validation);
    assert_eq!(back.info.regression, model.info.regression);
    assert_eq!(back.info.default_method.as_deref(), Some("local-regression"));
    assert_eq!(back.regression_labels, model.regression_labels);
    assert!(!back.info.regression.as_ref().unwrap().expected_error.is_empty());
    let s = SynthSettings::for_model(&back);
    assert_eq!(s.global_prior, v.tuned.global_prior);
    // What the daemon does at a model switch: the command line's values kept, the rest the
    // new model's.
    let mut given = SynthSettings::default();
    given.solve.max_iterations = 3;
    given.global_prior = Some(1234.0);
    let over = Tuned {
        identity_prior: Some(0.77),
        ..Tuned::default()
    };
    let r = given.retuned_for(&back, &over);
    assert_eq!(r.global_prior, v.tuned.global_prior);
    assert_eq!(r.identity_prior, 0.77);
    assert_eq!(r.solve.max_iterations, 3);
}

#[test]
fn above_the_vertex_limit_the_validation_runs_on_a_simplified_copy_and_the_model_is_full() {
    let ds = shared_or_linear(12, 4, true);
    let nv = ds.n_vertices();
    let mut settings = quick("id11");
    settings.validation = ValidationSettings {
        max_vertices: nv / 2,
        ..small_grid()
    };
    let model = train_validated(&ds, &settings).unwrap();
    assert_eq!(model.n_vertices(), nv);
    let v = model.info.validation.clone().unwrap();
    let small = v.vertices.expect("validated on the simplified copy");
    assert!(small < nv && small > nv / 4, "{small} of {nv}");
    // The full model's own regression, chosen at full resolution (the known optimum).
    let r = model.info.regression.as_ref().unwrap();
    let chosen = r
        .candidates
        .iter()
        .find(|c| c.regions == r.regions && c.ridge == Some(r.ridge))
        .unwrap();
    assert!(r.candidates.iter().all(|c| c.score >= chosen.score), "{:?}", r.candidates);
    let smallest = TrainSettings::default()
        .regression
        .ridge_candidates
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    assert_eq!(r.ridge, smallest);
    assert_eq!(r.expected_error.len(), 3);
    assert_eq!(v.method, "local-regression", "{:?}", v.candidates);
    assert_eq!(model.regression_labels[0].len(), nv);
    // And the full-resolution rig is as good as the selection promised.
    regression_beats_the_copy(&ds, &model, 11);
}

#[test]
fn an_extrapolating_neutral_raises_the_warning_and_a_typical_one_does_not() {
    let ds = small_dataset(9, 5);
    let model = train(&ds, &quick("id08")).unwrap();
    let s = SynthSettings::for_model(&model);
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let all: Vec<usize> = (1..model.n_expressions()).collect();
    let typical = ds.template.with_points(ds.shape_points(8, 0));
    let rig = synthesize(&ctx, &typical, &all, Method::default_for(&model), &s).unwrap();
    assert!(rig.quality.warning.is_none(), "{:?}", rig.quality);
    assert_eq!(rig.quality.expected_error.len(), all.len());
    // The held-out identity's difference from the mean neutral, five times over.
    let n = model.n_identities();
    let mean: Vec<[f64; 3]> = (0..ds.n_vertices())
        .map(|v| {
            let mut m = [0.0; 3];
            for i in 0..n {
                let p = ds.shape_points(i, 0)[v];
                for k in 0..3 {
                    m[k] += p[k] / n as f64;
                }
            }
            m
        })
        .collect();
    let far: Vec<[f64; 3]> = typical
        .points
        .iter()
        .zip(&mean)
        .map(|(p, m)| [0, 1, 2].map(|k| m[k] + 5.0 * (p[k] - m[k])))
        .collect();
    let rig = synthesize(&ctx, &typical.with_points(far), &all, Method::default_for(&model), &s).unwrap();
    let w = rig.quality.warning.clone().unwrap_or_default();
    assert!(w.contains("outside the faces the model was trained on"), "{:?}", rig.quality);
}

#[test]
fn the_training_identities_closed_form_z_scores_equal_the_scores_of_their_own_neutrals() {
    let ds = small_dataset(9, 5);
    let model = train(&ds, &quick("id08")).unwrap();
    let s = SynthSettings::for_model(&model);
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let (ids, sys) = (&ctx.identities, ctx.regression.as_ref().unwrap());
    for ridge in [0.001, 0.1, 1.0] {
        let closed = sys.training_z_scores(ids, ridge);
        assert_eq!(closed.len(), ids.n());
        for (i, &z) in closed.iter().enumerate() {
            // Identity i's neutral `x̄ + B_n a_i`, scored through its shape.
            let mut x = ids.xbar.clone();
            for c in 0..ids.rank() {
                for (xf, b) in x.iter_mut().zip(ids.bn.col_as_slice(c)) {
                    *xf += ids.a[(i, c)] * b;
                }
            }
            let direct = sys.z_score(ids, &x, ridge);
            assert!(
                z > 0.0 && (z - direct).abs() <= 1e-12 * direct,
                "identity {i}, ridge {ridge}: {z} vs {direct}"
            );
        }
    }
}

#[test]
fn every_cache_manifest_carries_the_expected_error() {
    let dir = tempfile::tempdir().unwrap();
    let (model, scans) = model_and_scans(dir.path(), 6);
    let info = ok(&["model", "info", s(&model)]);
    assert!(info.contains("default method:"), "{info}");
    let out = dir.path().join("out");
    ok(&[
        "-q",
        "synth",
        "--model",
        s(&model),
        "--neutral",
        s(&scans[0]),
        "--out",
        s(&out),
        "--formats",
        "glb",
    ]);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("id000").join("manifest.json")).unwrap()).unwrap();
    let q = &manifest["quality"];
    let e = q["expected_error"]
        .as_object()
        .unwrap_or_else(|| panic!("no quality.expected_error in {manifest}"));
    assert_eq!(e.len(), manifest["expressions"].as_array().unwrap().len());
    for (_, x) in e {
        assert!(x["position_mean_mm"].as_f64().unwrap() > 0.0);
        assert!(x["position_p95_mm"].as_f64().unwrap() >= x["position_mean_mm"].as_f64().unwrap() * 0.5);
    }
    assert!(q["identity_z"].as_f64().is_some() && q["warning"].is_null(), "{q}");
}

#[test]
fn a_validated_training_is_the_same_model_on_one_thread_and_on_two() {
    // Every stage run side by side (the validation's folds and their scoring, the prior's
    // folds, the HOSVD's row blocks, the identities' alignment) sums in a fixed order: the
    // model's content hash does not depend on the threads.
    let ds = shared_or_linear(12, 4, true);
    let mut settings = quick("id11");
    settings.validation = ValidationSettings {
        global_prior: vec![3.0, 30.0],
        max_vertices: 0,
        ..small_grid()
    };
    let dir = tempfile::tempdir().unwrap();
    let hash = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut model = pool.install(|| train_validated(&ds, &settings).unwrap());
        assert!(model.info.validation.is_some() && !model.info.global_prior_scores.is_empty());
        save_model(&mut model, &dir.path().join(format!("{threads}.rsm"))).unwrap()
    };
    assert_eq!(hash(1), hash(2));
}
