//! Training on a small in-memory dataset, the model file round trip, and refusal of bad files.

mod common;

use common::small_dataset;
use rigsynth::model::{load_model, save_model, train, ModelFileError, TrainSettings};

fn settings() -> TrainSettings {
    TrainSettings {
        patches: 8,
        markers: 40,
        ..Default::default()
    }
}

#[test]
fn full_rank_global_model_reproduces_every_training_mesh_after_a_round_trip() {
    let ds = small_dataset(7, 5);
    let mut model = train(&ds, &settings()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.rsm");
    let hash = save_model(&mut model, &path).unwrap();
    assert_eq!(hash.len(), 64);
    let loaded = load_model(&path, true).unwrap();
    assert_eq!(loaded.info, model.info);
    // The global prior chosen by leave-one-identity-out travels with the model.
    let candidates = &model.info.settings.global_prior_candidates;
    assert_eq!(model.info.global_prior_scores.len(), candidates.len());
    assert!(model
        .info
        .global_prior_scores
        .iter()
        .all(|c| c.held_out_mm.is_finite() && c.held_out_mm > 0.0));
    let chosen = model.info.global_prior.unwrap();
    let best = model
        .info
        .global_prior_scores
        .iter()
        .min_by(|a, b| a.held_out_mm.total_cmp(&b.held_out_mm))
        .unwrap();
    assert_eq!(chosen, best.prior);
    let without = train(
        &ds,
        &TrainSettings {
            global_prior_folds: 0,
            ..settings()
        },
    )
    .unwrap();
    assert_eq!(without.info.global_prior, None);
    assert_eq!(loaded.template, model.template);
    assert_eq!(loaded.layout, model.layout);
    assert_eq!(loaded.markers, model.markers);
    assert!(
        loaded.global.tucker.core.is_shared(),
        "big arrays are used in place from the file's bytes"
    );
    // The model holds the training identities in its frame (`model::frame`).
    let mut aligned = ds.clone();
    rigsynth::model::frame::align_identities(&mut aligned, &loaded.vertex_motion);
    let ds = &aligned;
    for i in 0..ds.n_identities() {
        for e in 0..ds.n_expressions() {
            let shape = loaded.global.training_shape(i, e);
            let worst = shape
                .iter()
                .zip(ds.shape(i, e))
                .map(|(a, b)| (a - *b as f64).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-3, "identity {i} expression {e}: {worst} mm");
        }
    }
    // The local models hold each aligned training patch exactly at full rank.
    for (p, l) in loaded.local.iter().enumerate() {
        assert_eq!(l.rank_identity, 7, "patch {p}");
        assert!((l.energy - 1.0).abs() < 1e-9);
    }
}

#[test]
fn exclude_leaves_identities_out() {
    let ds = small_dataset(6, 3);
    let model = train(
        &ds,
        &TrainSettings {
            exclude: vec!["id02".into(), "id05".into()],
            ..settings()
        },
    )
    .unwrap();
    assert_eq!(model.info.identities, vec!["id00", "id01", "id03", "id04"]);
    assert_eq!(model.info.excluded_identities, vec!["id02", "id05"]);
    assert!(train(
        &ds,
        &TrainSettings {
            exclude: vec!["nobody".into()],
            ..settings()
        }
    )
    .is_err());
}

#[test]
fn truncation_reduces_ranks() {
    let ds = small_dataset(8, 5);
    let mut s = settings();
    s.global_truncation.identity_energy = 0.9;
    s.local_truncation.expression_energy = 0.9;
    let model = train(&ds, &s).unwrap();
    assert!(model.global.tucker.rank_identity() < 8);
    assert!(model.local.iter().any(|l| l.rank_expression < 5));
}

#[test]
fn bad_model_files_are_refused_with_the_file_named() {
    let ds = small_dataset(4, 3);
    let mut model = train(&ds, &settings()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.rsm");
    save_model(&mut model, &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();

    let junk = dir.path().join("junk.rsm");
    std::fs::write(&junk, b"definitely not a model").unwrap();
    let e = load_model(&junk, false).unwrap_err();
    assert!(
        matches!(e, ModelFileError::NotSafetensors { .. }) && e.to_string().contains("junk.rsm"),
        "{e}"
    );

    let truncated = dir.path().join("truncated.rsm");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert!(load_model(&truncated, false).is_err());

    // Another format version.
    let tag = b"rigsynth.model/1";
    let at = bytes.windows(tag.len()).position(|w| w == tag).expect("format tag in the header");
    let mut other_bytes = bytes.clone();
    other_bytes[at + tag.len() - 1] = b'9';
    let other = dir.path().join("other.rsm");
    std::fs::write(&other, &other_bytes).unwrap();
    let e = load_model(&other, false).unwrap_err();
    assert!(matches!(e, ModelFileError::Version { .. }), "{e}");
    assert!(e.to_string().contains("rigsynth.model/9"));

    // A flipped byte in the data is caught by --verify.
    let mut damaged = bytes.clone();
    let k = damaged.len() - 100;
    damaged[k] ^= 0x40;
    let dpath = dir.path().join("damaged.rsm");
    std::fs::write(&dpath, &damaged).unwrap();
    assert!(matches!(load_model(&dpath, true), Err(ModelFileError::Hash { .. })));

    let missing = load_model(&dir.path().join("absent.rsm"), false).unwrap_err();
    assert!(missing.to_string().contains("absent.rsm"));
}

/// Issue 17: the model id is the content's — two trainings of the same data with the same
/// settings (different training times) give the same id, and it survives save/load.
#[test]
fn the_model_id_depends_on_the_content_only() {
    let ds = small_dataset(6, 3);
    let dir = tempfile::tempdir().unwrap();
    let (pa, pb) = (dir.path().join("a.rsm"), dir.path().join("b.rsm"));
    let mut a = train(&ds, &settings()).unwrap();
    let mut b = train(&ds, &settings()).unwrap();
    b.info
        .seconds
        .insert("total".into(), a.info.seconds.get("total").copied().unwrap_or(0.0) + 123.0);
    let (ha, hb) = (save_model(&mut a, &pa).unwrap(), save_model(&mut b, &pb).unwrap());
    assert_eq!(ha, hb, "training times are not content");
    assert_eq!(load_model(&pb, true).unwrap().info.id(), a.info.id());
    // Another setting is another model.
    let mut c = train(
        &ds,
        &TrainSettings {
            patches: settings().patches + 1,
            ..settings()
        },
    )
    .unwrap();
    assert_ne!(save_model(&mut c, &dir.path().join("c.rsm")).unwrap(), ha);
}

#[test]
fn training_from_an_owned_dataset_gives_the_same_model() {
    // `rigsynth train` hands its dataset over (aligned in place, the validation's simplified
    // copy made first); the model must be the one training from a borrowed dataset gives.
    use rigsynth::eval::validate::{train_validated, train_validated_owned};
    let ds = small_dataset(7, 5);
    let mut s = settings();
    s.validation.max_vertices = ds.n_vertices() / 2;
    s.exclude = vec![ds.identities[6].clone()];
    let a = train_validated(&ds, &s).unwrap();
    let b = train_validated_owned(ds.clone(), &s).unwrap();
    let untimed = |m: &rigsynth::model::Model| {
        let mut info = m.info.clone();
        info.seconds.clear();
        if let Some(v) = &mut info.validation {
            v.seconds = 0.0;
        }
        if let Some(r) = &mut info.regression {
            r.seconds = 0.0;
        }
        info
    };
    let info = untimed(&a);
    assert!(
        info.validation.as_ref().is_some_and(|v| v.vertices.is_some()),
        "validated on a simplified copy"
    );
    assert_eq!(info, untimed(&b));
    assert_eq!(a.global.tucker.core[..], b.global.tucker.core[..]);
    assert_eq!(a.local.len(), b.local.len());
    for (x, y) in a.local.iter().zip(&b.local) {
        assert_eq!(x.tensor[..], y.tensor[..]);
        assert_eq!(x.mean[..], y.mean[..]);
    }
}

#[test]
fn a_name_that_imitates_the_hash_field_does_not_confuse_the_saved_hash() {
    // The file is written with a placeholder hash patched afterwards: a name holding the
    // placeholder's own text (quotes and all) must neither be patched nor stop the save.
    let mut ds = small_dataset(5, 3);
    ds.identities[1] = format!("x\",\"content_hash\":\"{}\"", "0".repeat(64));
    let mut model = train(&ds, &settings()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.rsm");
    let hash = save_model(&mut model, &path).unwrap();
    let loaded = load_model(&path, true).unwrap();
    assert_eq!(loaded.info.content_hash, hash);
    assert_eq!(loaded.info.identities[1], ds.identities[1]);
    // Saved again over itself: nothing but the model is left in the folder (no temporary of
    // ours nor of safetensors').
    save_model(&mut model, &path).unwrap();
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["m.rsm".to_string()]);
}
