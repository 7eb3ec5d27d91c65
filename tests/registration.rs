//! Registration (issue 6): scans in any pose, scale, units and topology onto the template.
//!
//! The model is trained on procedural faces at ~4 000 vertices, 40 identities, five more held
//! out (the size of model the synthesis is evaluated with); the "scans" are identities generated
//! at ~12 000 vertices (a genuinely different grid: the
//! generator evaluates the same surface function of design space at every vertex count), then
//! triangulated, shuffled, jittered, holed and surrounded by extra geometry, and compared with
//! the same identity's true template-topology mesh.

mod common;

use std::collections::BTreeMap;
use std::sync::OnceLock;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use rigsynth::dataset::procedural::{generate, GeneratorConfig};
use rigsynth::dataset::{Dataset, Units};
use rigsynth::mesh::procrustes::{axis_angle, Similarity};
use rigsynth::mesh::{norm, sub, Mesh};
use rigsynth::model::{train, Model, TrainSettings};
use rigsynth::register::simulate;
use rigsynth::register::surface::Surface;
use rigsynth::register::{register, to_template, InitError, LandmarkError, Landmarks, RegisterError, RegisterSettings};

/// Identities generated; the last [`N_HELD`] are left out of training.
const N_IDENTITIES: usize = 45;
const N_HELD: usize = 5;
/// A held-out identity (for the tests that need one).
const HELD: usize = N_IDENTITIES - N_HELD;

struct Fixture {
    ds: Dataset,
    model: Model,
    /// Every identity at another resolution.
    fine: Dataset,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let ds = generate(&GeneratorConfig {
            identities: N_IDENTITIES,
            expressions: 4,
            vertices: 4000,
            seed: 3,
        })
        .unwrap();
        let exclude = (HELD..N_IDENTITIES).map(|i| ds.identities[i].clone()).collect();
        let model = train(
            &ds,
            &TrainSettings {
                patches: 12,
                exclude,
                ..Default::default()
            },
        )
        .unwrap();
        let fine = generate(&GeneratorConfig {
            identities: N_IDENTITIES,
            expressions: 2,
            vertices: 12000,
            seed: 3,
        })
        .unwrap();
        Fixture { ds, model, fine }
    })
}

/// What to do to the fine identity to make a "raw scan".
#[derive(Clone, Copy)]
struct Damage {
    noise_mm: f64,
    hole_mm: f64,
    extra: bool,
}

/// A raw scan of identity `id` at the fine resolution (scan frame = dataset frame, mm):
/// triangulated, shuffled, noisy, a hole in the left cheek, optionally a neck and a plate.
fn raw_scan(fine: &Dataset, id: usize, damage: Damage, seed: u64) -> Mesh {
    let mesh = fine.template.with_points(fine.shape_points(id, 0));
    let c = mesh.points[fine.landmarks["cheek_L"] as usize];
    let hole = (damage.hole_mm > 0.0).then_some(([c[0] + 12.0, c[1] - 18.0, c[2]], damage.hole_mm));
    simulate::raw_scan(
        &mesh,
        &simulate::RawScan {
            noise: damage.noise_mm,
            hole,
            extra_geometry: damage.extra,
            shuffle: true,
            seed,
        },
    )
}

/// The model's landmarks on the held-out identity as a user would click them: the true
/// anatomical points (the template landmark vertices on the identity's true surface) plus
/// `sigma_mm` of clicking noise.
fn clicked_landmarks(f: &Fixture, id: usize, sigma_mm: f64, seed: u64) -> BTreeMap<String, [f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma_mm.max(1e-12)).unwrap();
    let truth = f.ds.shape_points(id, 0);
    f.model
        .info
        .landmarks
        .iter()
        .map(|(k, &v)| (k.clone(), truth[v as usize].map(|c| c + noise.sample(&mut rng))))
        .collect()
}

fn moved(mesh: &Mesh, t: &Similarity) -> Mesh {
    mesh.with_points(mesh.points.iter().map(|&p| t.apply(p)).collect())
}

/// A sidecar of `points` (mm, dataset frame) for a scan moved by `to_scan` (dataset mm →
/// scan units `scan_units`), written in `units`.
fn sidecar(points: &BTreeMap<String, [f64; 3]>, to_scan: &Similarity, scan_units: Units, units: Units) -> Landmarks {
    let f = scan_units.to_mm() / units.to_mm();
    Landmarks {
        file: None,
        units,
        points: points.iter().map(|(k, &p)| (k.clone(), to_scan.apply(p).map(|c| c * f))).collect(),
    }
}

/// Errors (mm) over the model's face region of `result` (scan frame, mapped back into the
/// dataset frame by `back`) against identity `id`'s true template-topology mesh: mean vertex
/// distance (correspondence error), worst vertex distance, and mean distance to the true
/// mesh's surface.
fn face_error(f: &Fixture, id: usize, result: &Mesh, back: &Similarity) -> (f64, f64, f64) {
    let truth = f.ds.shape_points(id, 0);
    let truth_mesh = f.ds.template.with_points(truth.clone());
    let surface = Surface::new(&truth_mesh, &Similarity::identity()).unwrap();
    let face = &f.model.eval_vertices;
    let p: Vec<[f64; 3]> = face.iter().map(|&v| back.apply(result.points[v as usize])).collect();
    let d: Vec<f64> = face.iter().zip(&p).map(|(&v, q)| norm(sub(*q, truth[v as usize]))).collect();
    let on: f64 = p.iter().map(|&q| surface.closest(q).distance).sum::<f64>() / p.len() as f64;
    (d.iter().sum::<f64>() / d.len() as f64, d.iter().cloned().fold(0.0, f64::max), on)
}

fn registered(model: &Model, scan: &Mesh, lm: Option<&Landmarks>, s: &RegisterSettings) -> rigsynth::register::Registration {
    match register(model, scan, lm, s) {
        Ok(r) => r,
        Err(e) => panic!(
            "{e}\n{}",
            e.report().map(|r| serde_json::to_string_pretty(r).unwrap()).unwrap_or_default()
        ),
    }
}

#[test]
fn a_known_identity_in_any_pose_is_recovered_within_five_hundredths_of_a_millimetre() {
    // Through the path synthesis uses (`to_template` on a template-topology mesh): the report's
    // similarity, model → scan, is the one of the unmoved scan composed with the motion.
    let f = fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let neutral = f.ds.template.with_points(f.ds.shape_points(3, 0));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("id003.obj");
    let s = RegisterSettings::default();
    let (_, base) = to_template(&f.model, &neutral, &path, &s).unwrap();
    let base = base.unwrap();
    assert_eq!(base.method, "similarity");
    let to_base = similarity(&base.transform).inverse();
    for _ in 0..5 {
        let axis = [rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5];
        // In any of the units scanners write (within 1.5× of the template's size the alignment
        // is rigid — size is identity — and units are undone exactly, `model::frame`).
        let units = rigsynth::model::frame::UNIT_FACTORS;
        let scale = if rng.random_range(0..4) == 0 {
            1.0
        } else {
            1.0 / units[rng.random_range(0..units.len())]
        };
        let motion = Similarity {
            scale,
            rotation: axis_angle(axis, rng.random_range(-3.1..3.1)),
            translation: [
                rng.random_range(-1e3..1e3),
                rng.random_range(-1e3..1e3),
                rng.random_range(-1e3..1e3),
            ],
        };
        let scan = moved(&neutral, &motion);
        let (mesh, report) = to_template(&f.model, &scan, &path, &s).unwrap();
        assert_eq!(mesh, scan, "a template-topology scan is used as it is");
        let report = report.unwrap();
        assert_eq!(report.method, "similarity");
        // Into the model frame through the recovered pose: the same points as without motion.
        let to_model = similarity(&report.transform).inverse();
        let worst = scan
            .points
            .iter()
            .zip(&neutral.points)
            .map(|(p, q)| norm(sub(to_model.apply(*p), to_base.apply(*q))))
            .fold(0.0, f64::max);
        assert!(worst < 0.05, "worst {worst} mm (scale {})", motion.scale);
    }
}

fn similarity(t: &rigsynth::register::TransformReport) -> Similarity {
    Similarity {
        scale: t.scale,
        rotation: t.rotation,
        translation: t.translation,
    }
}

/// Registers a damaged, remeshed scan of identity `id` (in cm, moved; a sidecar in mm) and
/// returns (mean vertex error, worst, mean surface error), in mm.
fn remeshed_case(id: usize, seed: u64) -> (f64, f64, f64) {
    let f = fixture();
    let scan_mm = raw_scan(
        &f.fine,
        id,
        Damage {
            noise_mm: 0.05,
            hole_mm: 14.0,
            extra: true,
        },
        seed,
    );
    let to_scan = Similarity {
        scale: 0.1,
        rotation: axis_angle([0.2, 1.0, 0.3], 0.9),
        translation: [3.0, -7.0, 12.0],
    };
    let scan = moved(&scan_mm, &to_scan);
    let lm = sidecar(&clicked_landmarks(f, id, 0.3, seed + 1), &to_scan, Units::Cm, Units::Mm);
    let reg = registered(
        &f.model,
        &scan,
        Some(&lm),
        &RegisterSettings {
            scan_units: Units::Cm,
            ..Default::default()
        },
    );
    assert!(reg.mesh.same_topology(&f.model.template));
    assert!(reg.mesh.uvs.is_some() == f.model.template.uvs.is_some());
    let q = reg.report.quality.as_ref().unwrap();
    let (mean, worst, surface) = face_error(f, id, &reg.mesh, &to_scan.inverse());
    let oracle = oracle_fit_error(&f.model, &f.ds.shape_points(id, 0));
    eprintln!("identity {id}: the identity space's own best fit, with the true correspondences, is {oracle:.3} mm off; prior {:?}, identity z {:?}", reg.report.model_prior, reg.report.quality.as_ref().unwrap().identity_z);
    eprintln!(
        "identity {id}, {} scan vertices → {}: vertex error mean {mean:.3} mm, worst {worst:.3} mm; distance to the true surface {surface:.3} mm; \
         result→scan {:.3}/{:.3} mm (mean/p95), landmarks {:.3} mm, coverage {:.3}, {:.2} s",
        scan.n_vertices(), reg.mesh.n_vertices(), q.result_to_scan_mean_mm, q.result_to_scan_p95_mm, q.landmark_mean_mm.unwrap(), q.coverage, reg.report.seconds_total
    );
    (mean, worst, surface)
}

/// Mean face-region error of the identity space's fit to `truth` with the true
/// correspondences (what the model alone could do at best).
fn oracle_fit_error(model: &Model, truth: &[[f64; 3]]) -> f64 {
    let space = rigsynth::register::identity::IdentitySpace::new(model);
    let fit =
        rigsynth::register::identity::fit_to_points(&space, truth, &vec![1.0; truth.len()], RegisterSettings::default().model_prior, 3);
    model
        .eval_vertices
        .iter()
        .map(|&v| norm(sub(fit[v as usize], truth[v as usize])))
        .sum::<f64>()
        / model.eval_vertices.len() as f64
}

#[test]
fn training_identities_in_another_topology_are_recovered() {
    let cases = [remeshed_case(2, 1), remeshed_case(5, 2)];
    for (mean, _, surface) in cases {
        assert!(surface < 0.5, "mean distance to the true surface {surface} mm");
        assert!(mean < 0.5, "mean vertex error {mean} mm");
    }
    // Vertex by vertex, correspondence included: 0.28 mm at the time of writing (0.33, 0.23).
    let mean = cases.iter().map(|c| c.0).sum::<f64>() / cases.len() as f64;
    eprintln!("training identities: mean vertex error {mean:.3} mm");
    assert!(mean < 0.3, "mean vertex error {mean} mm");
}

#[test]
fn held_out_identities_in_another_topology_are_recovered() {
    // Five faces the model has never seen, each its own scan.
    let cases: Vec<(f64, f64, f64)> = (HELD..N_IDENTITIES).map(|id| remeshed_case(id, 10 + id as u64)).collect();
    for &(mean, _, surface) in &cases {
        assert!(surface < 0.5, "mean distance to the true surface {surface} mm");
        assert!(mean < 0.8, "mean vertex error {mean} mm");
    }
    // 0.50 mm at the time of writing (0.42–0.66 per face; 0.46 with other noise draws); the
    // identity space alone, given the true correspondences, is 0.45 mm off on average for
    // these faces. Between the landmarks the correspondence is the identity space's guess
    // (docs/method.md).
    let mean = cases.iter().map(|c| c.0).sum::<f64>() / cases.len() as f64;
    eprintln!("held-out identities: mean vertex error {mean:.3} mm");
    assert!(mean < 0.55, "mean vertex error over the held-out faces {mean} mm");
}

#[test]
fn bad_sidecars_are_errors_naming_the_file() {
    let f = fixture();
    let scan = raw_scan(
        &f.fine,
        5,
        Damage {
            noise_mm: 0.0,
            hole_mm: 0.0,
            extra: false,
        },
        7,
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("anna.obj");
    let side = rigsynth::register::sidecar_path(&path);
    assert_eq!(side, dir.path().join("anna.obj.landmarks.json"));
    let good = clicked_landmarks(f, 5, 0.0, 1);
    let write = |points: &BTreeMap<String, [f64; 3]>| {
        rigsynth::register::landmarks::write_landmarks(
            &side,
            &Landmarks {
                file: None,
                units: Units::Mm,
                points: points.clone(),
            },
        )
        .unwrap()
    };
    let s = RegisterSettings::default();
    let mut unknown = good.clone();
    unknown.insert("earlobe_L".into(), [1.0, 2.0, 3.0]);
    write(&unknown);
    let e = to_template(&f.model, &scan, &path, &s).unwrap_err();
    assert!(matches!(e, RegisterError::Landmarks(LandmarkError::Unknown { .. })), "{e}");
    assert!(
        e.to_string().contains("anna.obj.landmarks.json") && e.to_string().contains("earlobe_L"),
        "{e}"
    );
    let few: BTreeMap<String, [f64; 3]> = good.iter().take(3).map(|(k, v)| (k.clone(), *v)).collect();
    write(&few);
    let e = to_template(&f.model, &scan, &path, &s).unwrap_err();
    assert!(
        matches!(e, RegisterError::Landmarks(LandmarkError::TooFew { got: 3, .. })) && e.to_string().contains("anna.obj.landmarks.json"),
        "{e}"
    );
    std::fs::write(&side, r#"{"format": "rigsynth.landmarks/1", "units": "mm", "points": {"noseTip": ["NaN", 0, 0], "chin": [0, 1, 0], "nasion": [1, 0, 0], "menton": [0, 0, 1], "glabella": [1, 1, 1]}}"#).unwrap();
    let e = to_template(&f.model, &scan, &path, &s).unwrap_err();
    assert!(
        matches!(e, RegisterError::Landmarks(LandmarkError::NonFinite { ref name, .. }) if name == "noseTip")
            && e.to_string().contains("anna.obj.landmarks.json"),
        "{e}"
    );
    std::fs::write(&side, "not json").unwrap();
    let e = to_template(&f.model, &scan, &path, &s).unwrap_err();
    assert!(matches!(e, RegisterError::Landmarks(LandmarkError::Parse { .. })), "{e}");
    // A link in the sidecar's place is refused (it could point anywhere).
    std::fs::remove_file(&side).unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let target = elsewhere.path().join("x.json");
    rigsynth::register::landmarks::write_landmarks(
        &target,
        &Landmarks {
            file: None,
            units: Units::Mm,
            points: good.clone(),
        },
    )
    .unwrap();
    std::os::unix::fs::symlink(&target, &side).unwrap();
    let e = to_template(&f.model, &scan, &path, &s).unwrap_err();
    assert!(matches!(e, RegisterError::Landmarks(LandmarkError::NotRegular { .. })), "{e}");
    std::fs::remove_file(&side).unwrap();
    // A good sidecar registers.
    write(&good);
    let (mesh, report) = to_template(&f.model, &scan, &path, &s).unwrap();
    assert!(mesh.same_topology(&f.model.template));
    assert_eq!(report.unwrap().init.unwrap().method, "landmarks");
}

/// A closed UV sphere (quads and triangle fans at the poles) of radius `r` mm.
fn sphere(r: f64, rings: usize, seg: usize) -> Mesh {
    let mut pts = vec![[0.0, r, 0.0]];
    for j in 1..rings {
        let th = std::f64::consts::PI * j as f64 / rings as f64;
        for i in 0..seg {
            let ph = std::f64::consts::TAU * i as f64 / seg as f64;
            pts.push([r * th.sin() * ph.cos(), r * th.cos(), r * th.sin() * ph.sin()]);
        }
    }
    pts.push([0.0, -r, 0.0]);
    let last = pts.len() as u32 - 1;
    let idx = |j: usize, i: usize| (1 + (j - 1) * seg + i % seg) as u32;
    let mut faces: Vec<Vec<u32>> = Vec::new();
    for i in 0..seg {
        faces.push(vec![0, idx(1, i + 1), idx(1, i)]);
        faces.push(vec![last, idx(rings - 1, i), idx(rings - 1, i + 1)]);
    }
    for j in 1..rings - 1 {
        for i in 0..seg {
            faces.push(vec![idx(j, i), idx(j, i + 1), idx(j + 1, i + 1), idx(j + 1, i)]);
        }
    }
    Mesh::from_polygons(pts, &faces)
}

/// A closed box `w × h × d` mm, each side a `k × k` quad grid.
fn box_mesh(w: f64, h: f64, d: f64, k: usize) -> Mesh {
    let mut pts: Vec<[f64; 3]> = Vec::new();
    let mut faces: Vec<Vec<u32>> = Vec::new();
    let mut key = BTreeMap::new();
    let mut vid = |p: [i64; 3], pts: &mut Vec<[f64; 3]>| -> u32 {
        *key.entry(p).or_insert_with(|| {
            pts.push([
                w * (p[0] as f64 / k as f64 - 0.5),
                h * (p[1] as f64 / k as f64 - 0.5),
                d * (p[2] as f64 / k as f64 - 0.5),
            ]);
            pts.len() as u32 - 1
        })
    };
    let k = k as i64;
    // Six faces: axis a fixed at 0 or k, the other two run over the grid.
    for a in 0..3 {
        for side in [0, k] {
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            for i in 0..k {
                for j in 0..k {
                    let mut q = Vec::new();
                    for (di, dj) in [(0, 0), (1, 0), (1, 1), (0, 1)] {
                        let mut p = [0i64; 3];
                        p[a] = side;
                        p[b] = i + di;
                        p[c] = j + dj;
                        q.push(vid(p, &mut pts));
                    }
                    if side == 0 {
                        q.reverse();
                    }
                    faces.push(q);
                }
            }
        }
    }
    Mesh::from_polygons(pts, &faces)
}

#[test]
fn a_sphere_and_a_box_are_refused() {
    let f = fixture();
    let s = RegisterSettings::default();
    for (name, mesh) in [("sphere", sphere(95.0, 40, 80)), ("box", box_mesh(160.0, 220.0, 170.0, 30))] {
        match register(&f.model, &mesh, None, &s) {
            Ok(r) => panic!("{name} was registered: {}", serde_json::to_string_pretty(&r.report).unwrap()),
            Err(e) => eprintln!("{name} refused: {e}"),
        }
        // With face landmarks placed on it, it is refused too.
        let lms: BTreeMap<String, [f64; 3]> = clicked_landmarks(f, 5, 0.0, 1);
        let on: BTreeMap<String, [f64; 3]> = {
            let surf = Surface::new(&mesh, &Similarity::identity()).unwrap();
            lms.iter()
                .map(|(k, &p)| (k.clone(), surf.closest([p[0], p[1] + 30.0, p[2] + 40.0]).point))
                .collect()
        };
        let lm = Landmarks {
            file: None,
            units: Units::Mm,
            points: on,
        };
        match register(&f.model, &mesh, Some(&lm), &s) {
            Ok(r) => panic!(
                "{name} with landmarks was registered: {}",
                serde_json::to_string_pretty(&r.report).unwrap()
            ),
            Err(e) => eprintln!("{name} with landmarks refused: {e}"),
        }
    }
}

#[test]
fn landmarks_that_contradict_the_surface_are_refused() {
    let f = fixture();
    let scan = raw_scan(
        &f.fine,
        5,
        Damage {
            noise_mm: 0.05,
            hole_mm: 0.0,
            extra: false,
        },
        3,
    );
    let good = clicked_landmarks(f, 5, 0.3, 4);
    let s = RegisterSettings::default();
    assert!(register(
        &f.model,
        &scan,
        Some(&Landmarks {
            file: None,
            units: Units::Mm,
            points: good.clone()
        }),
        &s
    )
    .is_ok());
    // Names shuffled among the points.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut pts: Vec<[f64; 3]> = good.values().copied().collect();
    pts.shuffle(&mut rng);
    let shuffled = good.keys().cloned().zip(pts).collect();
    let e = register(
        &f.model,
        &scan,
        Some(&Landmarks {
            file: None,
            units: Units::Mm,
            points: shuffled,
        }),
        &s,
    )
    .unwrap_err();
    eprintln!("shuffled: {e}");
    // Left and right swapped.
    let swapped = good
        .iter()
        .map(|(k, &p)| {
            let other = if k.ends_with("_L") {
                k.replace("_L", "_R")
            } else if k.ends_with("_R") {
                k.replace("_R", "_L")
            } else {
                k.clone()
            };
            (other, p)
        })
        .collect();
    let e = register(
        &f.model,
        &scan,
        Some(&Landmarks {
            file: None,
            units: Units::Mm,
            points: swapped,
        }),
        &s,
    )
    .unwrap_err();
    eprintln!("swapped: {e}");
    // Consistent with a face, but floating 20 mm in front of the surface.
    let floating = good.iter().map(|(k, &p)| (k.clone(), [p[0], p[1], p[2] + 20.0])).collect();
    let e = register(
        &f.model,
        &scan,
        Some(&Landmarks {
            file: None,
            units: Units::Mm,
            points: floating,
        }),
        &s,
    )
    .unwrap_err();
    eprintln!("floating: {e}");
    // One landmark moved 25 mm along the surface (the nose tip onto the cheek).
    let mut moved_one = good.clone();
    moved_one.insert("noseTip".into(), good["cheek_L"]);
    let e = register(
        &f.model,
        &scan,
        Some(&Landmarks {
            file: None,
            units: Units::Mm,
            points: moved_one,
        }),
        &s,
    )
    .unwrap_err();
    eprintln!("nose tip on the cheek: {e}");
}

#[test]
fn without_landmarks_the_automatic_initialisation_finds_the_face() {
    let f = fixture();
    for (extra, seed) in [(false, 5), (true, 6)] {
        let scan_mm = raw_scan(
            &f.fine,
            5,
            Damage {
                noise_mm: 0.05,
                hole_mm: 0.0,
                extra,
            },
            seed,
        );
        let to_scan = Similarity {
            scale: 1.0,
            rotation: axis_angle([1.0, -0.4, 0.7], 2.4),
            translation: [250.0, 40.0, -900.0],
        };
        let scan = moved(&scan_mm, &to_scan);
        match register(&f.model, &scan, None, &RegisterSettings::default()) {
            Ok(reg) => {
                let (mean, worst, surface) = face_error(f, 5, &reg.mesh, &to_scan.inverse());
                let init = reg.report.init.as_ref().unwrap();

                eprintln!("automatic (extra geometry: {extra}): confidence {:?} (the mean face: {:?}), margin {:?}, vertex error mean {mean:.3} mm, worst {worst:.3} mm, distance to the true surface {surface:.3} mm", init.confidence, init.mean_face_confidence, init.margin);
                // On the surface; the correspondence without landmarks is the identity space's
                // (several mm off: see docs/method.md).
                assert!(surface < 1.0, "{surface}");
                assert!(mean < 10.0, "{mean}");
                // The confidence is the identity-space fit's: it lands on the scan at least
                // as well as the mean face it started from.
                let (fitted, mean_face) = (init.confidence.unwrap(), init.mean_face_confidence.unwrap());
                assert!(fitted >= mean_face && fitted >= 0.85, "{fitted} vs the mean face's {mean_face}");
            }
            // With a neck and a plate around it, refusing for low confidence is the right answer
            // too; anything else is not.
            Err(RegisterError::Init(InitError::LowConfidence { confidence, .. })) if extra => {
                eprintln!("automatic with extra geometry refused: confidence {confidence:.2}")
            }
            Err(e) => panic!(
                "extra {extra}: {e}\n{}",
                e.report()
                    .map(|r| serde_json::to_string_pretty(&(&r.init, &r.quality, &r.nicp_levels)).unwrap())
                    .unwrap_or_default()
            ),
        }
    }
}

fn dir_report(out: &std::path::Path) -> std::path::PathBuf {
    out.with_file_name(format!("{}.report.json", out.file_name().unwrap().to_string_lossy()))
}

#[test]
fn the_register_command_and_synth_take_a_raw_scan() {
    use common::cli::{ok, rigsynth, s};
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let model_path = dir.path().join("faces.rsm");
    rigsynth::model::save_model(&mut f.model.clone(), &model_path).unwrap();
    let scan = raw_scan(
        &f.fine,
        5,
        Damage {
            noise_mm: 0.05,
            hole_mm: 10.0,
            extra: true,
        },
        21,
    );
    let scan_path = dir.path().join("anna.obj");
    rigsynth::mesh::io::obj::write_obj(&scan_path, &scan).unwrap();
    let lm = sidecar(&clicked_landmarks(f, 5, 0.3, 22), &Similarity::identity(), Units::Mm, Units::Mm);
    rigsynth::register::landmarks::write_landmarks(&rigsynth::register::sidecar_path(&scan_path), &lm).unwrap();

    // register: the sidecar is found beside the scan; mesh and report are written.
    let out = dir.path().join("anna.registered.obj");
    let stdout = ok(&["register", "--model", s(&model_path), "--scan", s(&scan_path), "--out", s(&out)]);
    assert!(stdout.contains("init landmarks"), "{stdout}");
    let mesh = rigsynth::mesh::io::read_mesh(&out).unwrap();
    assert_eq!(mesh.n_vertices(), f.model.n_vertices());
    assert_eq!(mesh.face_indices, f.model.template.face_indices);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("anna.registered.obj.report.json")).unwrap()).unwrap();
    assert_eq!(report["format"], "rigsynth.registration/1");
    assert_eq!(report["method"], "nicp");
    assert_eq!(report["accepted"], true);
    assert!(report["quality"]["result_to_scan_mean_mm"].as_f64().unwrap() < 0.5, "{report}");
    // For the schema check of the Python suite (tests/python/test_schemas.py).
    if let Ok(dir) = std::env::var("RIGSYNTH_CACHE_TEST_OUT") {
        if std::path::Path::new(&dir).is_dir() {
            std::fs::copy(dir_report(&out), std::path::Path::new(&dir).join("registration.report.json")).unwrap();
        }
    }
    let (mean, _, _) = face_error(f, 5, &mesh, &Similarity::identity());
    assert!(mean < 1.5, "{mean}");

    // synth registers the raw scan itself and records the report in the manifest.
    let caches = dir.path().join("out");
    ok(&[
        "-q",
        "synth",
        "--model",
        s(&model_path),
        "--neutral",
        s(&scan_path),
        "--out",
        s(&caches),
        "--formats",
        "obj",
        "--expressions",
        "jawOpen",
    ]);
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(caches.join("anna").join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["registration"]["method"], "nicp", "{}", manifest["registration"]);
    assert_eq!(manifest["vertices"].as_u64(), Some(f.model.n_vertices() as u64));

    // A sphere is refused (exit 1, the reason on stderr); a bad output name is a usage error.
    let ball = dir.path().join("ball.obj");
    rigsynth::mesh::io::obj::write_obj(&ball, &sphere(95.0, 30, 60)).unwrap();
    let e = rigsynth(&[
        "-q",
        "register",
        "--model",
        s(&model_path),
        "--scan",
        s(&ball),
        "--out",
        s(&dir.path().join("ball.reg.obj")),
    ]);
    assert_eq!(e.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&e.stderr).contains("ball.obj"),
        "{}",
        String::from_utf8_lossy(&e.stderr)
    );
    assert!(!dir.path().join("ball.reg.obj").exists());
    let e = rigsynth(&[
        "-q",
        "register",
        "--model",
        s(&model_path),
        "--scan",
        s(&scan_path),
        "--out",
        s(&dir.path().join("x.glb")),
    ]);
    assert_eq!(e.status.code(), Some(2));
    // An explicit landmarks file that is broken is an error naming it.
    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"format": "rigsynth.landmarks/1", "units": "mm", "points": {"noseTip": [0, 0, 0]}}"#,
    )
    .unwrap();
    let e = rigsynth(&[
        "-q",
        "register",
        "--model",
        s(&model_path),
        "--scan",
        s(&scan_path),
        "--landmarks",
        s(&bad),
        "--out",
        s(&out),
    ]);
    assert_eq!(e.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&e.stderr).contains("bad.json"),
        "{}",
        String::from_utf8_lossy(&e.stderr)
    );
}

/// Linear subdivision: every polygon split into quads at its edge midpoints and centroid (the
/// surface is unchanged, the topology is new), then triangulated.
fn subdivide(mesh: &Mesh) -> Mesh {
    let mut points = mesh.points.clone();
    let mut mid = BTreeMap::new();
    let mut faces: Vec<Vec<u32>> = Vec::new();
    for f in mesh.faces() {
        let n = f.len();
        let c = points.len() as u32;
        let mut centre = [0.0; 3];
        for &v in f {
            for k in 0..3 {
                centre[k] += mesh.points[v as usize][k] / n as f64;
            }
        }
        points.push(centre);
        let mut m = |a: u32, b: u32, points: &mut Vec<[f64; 3]>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (mesh.points[a as usize], mesh.points[b as usize]);
                points.push([(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0, (p[2] + q[2]) / 2.0]);
                points.len() as u32 - 1
            })
        };
        for i in 0..n {
            let (prev, v, next) = (f[(i + n - 1) % n], f[i], f[(i + 1) % n]);
            let a = m(prev, v, &mut points);
            let b = m(v, next, &mut points);
            faces.push(vec![v, b, c]);
            faces.push(vec![v, c, a]);
        }
    }
    Mesh::from_polygons(points, &faces)
}

#[test]
fn ict_face_in_another_topology_with_landmarks() {
    use rigsynth::dataset::ict;
    let dir = std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/ict-facekit"));
    if !ict::available(&dir) {
        eprintln!("skipping: ICT-FaceKit data not found at {}", dir.display());
        return;
    }
    // 40 training identities (the model size of the synthesis evaluation), 3 held out.
    let (n, n_held) = (43, 3);
    let ds = ict::assemble(&dir, n, &ict::DEFAULT_EXPRESSIONS[..3], 7).unwrap();
    let model = train(
        &ds,
        &TrainSettings {
            patches: 12,
            exclude: (n - n_held..n).map(|i| ds.identities[i].clone()).collect(),
            ..Default::default()
        },
    )
    .unwrap();
    // ICT's own face mask (`narrow_face_vertices`, the face without the sides of the head, the
    // ears and the neck, which the model's evaluation region [face_region_vertices] includes).
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("meta.json")).unwrap()).unwrap();
    let narrow_end = meta["narrow_face_vertices"][1].as_u64().unwrap() as usize;
    let (mut faces, mut regions) = (Vec::new(), Vec::new());
    for id in n - n_held..n {
        let truth = ds.shape_points(id, 0);
        let truth_mesh = ds.template.with_points(truth.clone());
        let (scan, landmarks) = ict_scan(&ds, &model, id, id as u64);
        let reg = registered(&model, &scan, Some(&landmarks), &RegisterSettings::default());
        let surface = Surface::new(&truth_mesh, &Similarity::identity()).unwrap();
        let error = |vs: &mut dyn Iterator<Item = usize>| {
            let d: Vec<f64> = vs.map(|v| norm(sub(reg.mesh.points[v], truth[v]))).collect();
            d.iter().sum::<f64>() / d.len() as f64
        };
        let region = error(&mut model.eval_vertices.iter().map(|&v| v as usize));
        let face = error(&mut (0..=narrow_end.min(truth.len() - 1)));
        let on = model
            .eval_vertices
            .iter()
            .map(|&v| surface.closest(reg.mesh.points[v as usize]).distance)
            .sum::<f64>()
            / model.eval_vertices.len() as f64;
        let q = reg.report.quality.as_ref().unwrap();
        eprintln!(
            "ICT {}: {} scan vertices → {}: vertex error over the face {face:.3} mm, over the evaluation region {region:.3} mm (the identity space alone, with the true correspondences: {:.3}), \
             distance to the true surface {on:.3} mm, result→scan {:.3}/{:.3} mm, landmarks {:.3} mm, prior {:?}, identity z {:?}, {:.2} s",
            ds.identities[id], scan.n_vertices(), reg.mesh.n_vertices(), oracle_fit_error(&model, &truth), q.result_to_scan_mean_mm, q.result_to_scan_p95_mm, q.landmark_mean_mm.unwrap(), reg.report.model_prior, q.identity_z, reg.report.seconds_total
        );
        assert!(on < 0.5, "distance to the true surface {on} mm");
        assert!(face < 0.8, "vertex error over the face {face} mm");
        faces.push(face);
        regions.push(region);
    }
    let face = faces.iter().sum::<f64>() / faces.len() as f64;
    let region = regions.iter().sum::<f64>() / regions.len() as f64;
    eprintln!("ICT held-out faces: vertex error {face:.3} mm over the face, {region:.3} mm over the evaluation region");
    // 0.40 / 0.60 mm at the time of writing.
    assert!(face < 0.5, "vertex error over the face {face} mm");
    assert!(region < 0.8, "vertex error over the evaluation region {region} mm");
}

/// An ICT identity's raw scan: its template-topology mesh subdivided, jittered (0.05 mm), holed
/// (12 mm around the left cheek) and shuffled, with the model's landmarks clicked with 0.3 mm
/// of noise.
fn ict_scan(ds: &Dataset, model: &Model, id: usize, seed: u64) -> (Mesh, Landmarks) {
    let truth = ds.shape_points(id, 0);
    let truth_mesh = ds.template.with_points(truth.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let fine = subdivide(&truth_mesh);
    let noise = Normal::new(0.0, 0.05).unwrap();
    let pts: Vec<[f64; 3]> = fine.points.iter().map(|p| p.map(|c| c + noise.sample(&mut rng))).collect();
    let hole = truth[ds.landmarks["multipie02"] as usize];
    let hole = [hole[0] * 0.8, hole[1], hole[2] + 10.0];
    let mut faces: Vec<Vec<u32>> = fine
        .faces()
        .filter(|f| f.iter().all(|&v| norm(sub(pts[v as usize], hole)) > 12.0))
        .map(|f| f.to_vec())
        .collect();
    let mut order: Vec<u32> = (0..pts.len() as u32).collect();
    order.shuffle(&mut rng);
    let mut inv = vec![0u32; pts.len()];
    for (k, &v) in order.iter().enumerate() {
        inv[v as usize] = k as u32;
    }
    faces.shuffle(&mut rng);
    let faces: Vec<Vec<u32>> = faces.iter().map(|f| f.iter().map(|&v| inv[v as usize]).collect()).collect();
    let scan = Mesh::from_polygons(order.iter().map(|&v| pts[v as usize]).collect(), &faces);
    let landmarks = Landmarks {
        file: None,
        units: Units::Mm,
        points: model
            .info
            .landmarks
            .iter()
            .map(|(k, &v)| {
                (
                    k.clone(),
                    truth[v as usize].map(|c| c + Normal::new(0.0, 0.3).unwrap().sample(&mut rng)),
                )
            })
            .collect(),
    };
    (scan, landmarks)
}

/// `eval --raw-scans` (issue 14): a raw scan made from a training identity comes back close to
/// what its clean neutral gives, the report carries the same keys plus `registration`, and a
/// held-out identity's registered neutral is measured against its own truth.
#[test]
fn end_to_end_evaluation_starts_from_raw_scans() {
    use rigsynth::eval::raw::RawScanSettings;
    use rigsynth::eval::{evaluate_from, NeutralInput};
    use rigsynth::synth::{Method, SynthSettings};
    let f = fixture();
    let methods = [Method::default_for(&f.model)];
    let settings = SynthSettings::default().retuned_for(&f.model, &Default::default());
    let raw = NeutralInput::RawScans(RawScanSettings::default());
    let run = |id: usize, input: &NeutralInput| {
        evaluate_from(&f.model, &f.ds, &[f.ds.identities[id].clone()], &methods, &settings, &[], input)
            .unwrap()
            .0
    };
    let (clean, scanned) = (run(0, &NeutralInput::Clean), run(0, &raw));
    let reg = scanned.registration.as_ref().expect("a registration block");
    assert_eq!(reg.identities.len(), 1);
    let e = &reg.identities[0];
    eprintln!("training identity: registration {e:?}");
    assert!(
        e.scan_vertices > 2 * f.ds.n_vertices(),
        "another, finer topology: {} vertices",
        e.scan_vertices
    );
    assert!(e.landmarks >= 5 && e.accepted);
    assert!(e.vertex_error_mm < 0.3 && e.surface_error_mm < 0.1, "{e:?}");
    let (c, r) = (&clean.methods[methods[0].name()], &scanned.methods[methods[0].name()]);
    eprintln!(
        "rig from the clean neutral {:.3} mm / {:.2}°, from the raw scan {:.3} mm / {:.2}°",
        c.position_error_mm, c.normal_error_deg, r.position_error_mm, r.normal_error_deg
    );
    assert!(
        r.position_error_mm < c.position_error_mm + 0.25,
        "the raw scan costs the rig too much"
    );
    // The same keys as a clean report, plus `registration` (absent from the clean one).
    let keys =
        |r: &rigsynth::eval::EvalReport| -> Vec<String> { serde_json::to_value(r).unwrap().as_object().unwrap().keys().cloned().collect() };
    let (kc, kr) = (keys(&clean), keys(&scanned));
    assert!(!kc.contains(&"registration".to_string()));
    assert_eq!(
        kr.iter().filter(|k| *k != "registration").collect::<Vec<_>>(),
        kc.iter().collect::<Vec<_>>()
    );
    // A held-out identity: registered, measured against its own truth, deterministic.
    let held = run(HELD, &raw);
    let h = &held.registration.as_ref().unwrap().identities[0];
    eprintln!("held-out identity: registration {h:?}");
    assert!(
        h.vertex_error_mm.is_finite() && h.vertex_error_mm < 1.5 && h.surface_error_mm < 0.2,
        "{h:?}"
    );
    assert_eq!(run(HELD, &raw).methods, held.methods, "the same seed gives the same result");
    assert_eq!((h.init.as_str(), h.init_confidence), ("landmarks", None));
    // Fewer clicks, and none: the report says what was used.
    let few: Vec<String> = f.model.info.landmarks.keys().take(6).cloned().collect();
    let subset = NeutralInput::RawScans(RawScanSettings {
        landmark_names: Some(few.clone()),
        ..RawScanSettings::default()
    });
    let r = run(HELD, &subset).registration.unwrap();
    assert_eq!((r.identities[0].landmarks, r.identities[0].init.as_str()), (few.len(), "landmarks"));
    assert_eq!(r.simulated.as_ref().unwrap().landmark_names.as_ref(), Some(&few));
    let none = NeutralInput::RawScans(RawScanSettings {
        landmark_names: Some(Vec::new()),
        ..RawScanSettings::default()
    });
    // Without landmarks an unsure automatic alignment is refused: that identity's failure,
    // reported (block and warnings) and left out, while the others are evaluated.
    let ids = [f.ds.identities[0].clone(), f.ds.identities[HELD].clone()];
    let (r, _) = evaluate_from(&f.model, &f.ds, &ids, &methods, &settings, &[], &none).unwrap();
    let reg = r.registration.as_ref().unwrap();
    eprintln!("without landmarks: registered {:?}, refused {:?}", reg.identities, reg.failures);
    assert_eq!(reg.identities.len() + reg.failures.len(), 2);
    for e in &reg.identities {
        assert_eq!((e.landmarks, e.init.as_str()), (0, "automatic"));
        assert!(e.init_confidence.is_some_and(|c| c > 0.0 && c <= 1.0), "{e:?}");
    }
    let evaluated: Vec<&String> = reg.identities.iter().map(|e| &e.identity).collect();
    assert_eq!(
        r.identities.iter().collect::<Vec<_>>(),
        evaluated,
        "the report's identities are the registered ones"
    );
    for fail in &reg.failures {
        assert!(fail.error.contains(&fail.identity), "{fail:?}");
        assert!(!r.identities.contains(&fail.identity));
        assert!(
            r.warnings.iter().any(|w| w.contains(&fail.identity) && w.contains("left out")),
            "{:?}",
            r.warnings
        );
    }
    // All refused: the evaluation has nothing to report and fails, naming the identity.
    let hopeless = NeutralInput::RawScans(RawScanSettings {
        landmark_names: Some(Vec::new()),
        noise_mm: 40.0,
        ..RawScanSettings::default()
    });
    match evaluate_from(
        &f.model,
        &f.ds,
        &[f.ds.identities[HELD].clone()],
        &methods,
        &settings,
        &[],
        &hopeless,
    ) {
        Err(e) => assert!(e.to_string().contains(&f.ds.identities[HELD]), "{e}"),
        Ok((r, _)) => panic!("a 40 mm-noise scan without landmarks was registered: {:?}", r.registration),
    }
}

/// `eval --scans DIR` (issue 14): scans given as files — `<identity>.obj` with its landmark
/// sidecar, in the frame of the truth — are registered and evaluated as simulated ones are; the
/// report names the folder and each file and splits the vertex error near and far from the
/// landmarks; a missing or doubled scan is an error naming the folder and the identity.
#[test]
fn end_to_end_evaluation_reads_a_folder_of_scans_with_their_truth() {
    use rigsynth::eval::raw::{simulate_scan, RawScanSettings};
    use rigsynth::eval::{evaluate_from, EvalError, NeutralInput};
    use rigsynth::synth::{Method, SynthSettings};
    let f = fixture();
    let methods = [Method::default_for(&f.model)];
    let settings = SynthSettings::default().retuned_for(&f.model, &Default::default());
    let dir = tempfile::tempdir().unwrap();
    let ids = [f.ds.identities[0].clone(), f.ds.identities[HELD].clone()];
    // Each scan as a studio would hand it over: in the truth's frame, in cm, its clicks in mm.
    for (k, id) in ids.iter().enumerate() {
        let i = f.ds.identities.iter().position(|x| x == id).unwrap();
        let sim = simulate_scan(
            &f.model,
            &f.ds.template,
            &f.ds.shape_points(i, f.ds.neutral),
            k as u64,
            &RawScanSettings::default(),
        );
        let scan = sim
            .scan
            .with_points(sim.scan.points.iter().map(|&p| sim.to_dataset.apply(p).map(|c| c / 10.0)).collect());
        let path = dir.path().join(format!("{id}.obj"));
        rigsynth::mesh::io::obj::write_obj(&path, &scan).unwrap();
        let clicks = sim.landmarks.unwrap();
        let lm = Landmarks {
            file: None,
            units: Units::Mm,
            points: clicks.points.iter().map(|(n, &p)| (n.clone(), sim.to_dataset.apply(p))).collect(),
        };
        rigsynth::register::landmarks::write_landmarks(&rigsynth::register::sidecar_path(&path), &lm).unwrap();
    }
    let input = NeutralInput::ScanFolder {
        folder: dir.path().to_path_buf(),
        units: Units::Cm,
    };
    let (r, _) = evaluate_from(&f.model, &f.ds, &ids, &methods, &settings, &[], &input).unwrap();
    let reg = r.registration.as_ref().expect("a registration block");
    eprintln!("{:?}", reg.identities);
    assert_eq!(reg.scan_folder.as_deref(), Some(dir.path()));
    assert!(reg.simulated.is_none() && reg.failures.is_empty());
    assert_eq!(reg.identities.len(), 2);
    for (e, id) in reg.identities.iter().zip(&ids) {
        assert_eq!(e.scan_file.as_deref(), Some(dir.path().join(format!("{id}.obj")).as_path()));
        assert!(e.accepted && e.init == "landmarks" && e.landmarks >= 5, "{e:?}");
        let (near, far, frac) = (
            e.vertex_error_near_landmarks_mm.unwrap(),
            e.vertex_error_far_from_landmarks_mm.unwrap(),
            e.near_landmarks_fraction.unwrap(),
        );
        assert!(frac > 0.0 && frac < 1.0, "{e:?}");
        let mixed = frac * near + (1.0 - frac) * far;
        assert!(
            (mixed - e.vertex_error_mm).abs() < 1e-9,
            "the split adds up: {mixed} vs {}",
            e.vertex_error_mm
        );
    }
    // The training identity comes back as its clean neutral does, the held-out one near its truth.
    assert!(reg.identities[0].vertex_error_mm < 0.3, "{:?}", reg.identities[0]);
    assert!(reg.identities[1].vertex_error_mm < 1.5 && reg.identities[1].surface_error_mm < 0.2);
    // The same scans simulated (another frame and units): the same registration, to rounding.
    let simulated = NeutralInput::RawScans(RawScanSettings::default());
    let (s, _) = evaluate_from(&f.model, &f.ds, &ids, &methods, &settings, &[], &simulated).unwrap();
    for (a, b) in reg.identities.iter().zip(&s.registration.as_ref().unwrap().identities) {
        assert!(
            (a.vertex_error_mm - b.vertex_error_mm).abs() < 0.02,
            "file {a:?} vs simulated {b:?}"
        );
    }
    // A scan missing, or two of one identity: errors naming the folder and the identity.
    let other = [f.ds.identities[1].clone()];
    let e = evaluate_from(&f.model, &f.ds, &other, &methods, &settings, &[], &input).unwrap_err();
    assert!(matches!(e, EvalError::Scan { .. }), "{e}");
    assert!(
        e.to_string().contains(&other[0]) && e.to_string().contains(&dir.path().display().to_string()),
        "{e}"
    );
    std::fs::write(dir.path().join(format!("{}.ply", ids[0])), b"").unwrap();
    let e = evaluate_from(&f.model, &f.ds, &ids[..1], &methods, &settings, &[], &input).unwrap_err();
    assert!(e.to_string().contains("several scans") && e.to_string().contains(".ply"), "{e}");
}

/// The regional identity fit (issue 14) represents what the global identity space cannot: a
/// face that is one training identity on its left and another on its right. Fitted to that
/// surface (point-to-plane, so sliding along it is free, and the true landmarks), the regional
/// fit's vertices come much closer to the truth than the best global fit given every true
/// correspondence; with no rounds it is the global shape itself.
#[test]
fn the_regional_fit_represents_a_face_the_global_space_cannot() {
    use rigsynth::register::identity::IdentitySpace;
    use rigsynth::register::regional::{fit, RegionalSettings};
    use rigsynth::register::surface::{Rejection, Target};
    let f = fixture();
    let space = IdentitySpace::new(&f.model);
    let t = &f.model.global.tucker;
    let row = |i: usize| -> Vec<f64> { (0..t.rank_identity()).map(|c| t.u_identity[(i, c)]).collect() };
    let (left, right) = (space.shape(&row(0)), space.shape(&row(1)));
    let n = left.len();
    let cx = left.iter().map(|p| p[0]).sum::<f64>() / n as f64;
    let chimera: Vec<[f64; 3]> = (0..n)
        .map(|v| {
            let s = ((left[v][0] - cx) / 15.0).clamp(-1.0, 1.0) * 0.5 + 0.5;
            let s = s * s * (3.0 - 2.0 * s);
            [0, 1, 2].map(|k| (1.0 - s) * left[v][k] + s * right[v][k])
        })
        .collect();
    let error = |p: &[[f64; 3]]| p.iter().zip(&chimera).map(|(a, b)| norm(sub(*a, *b))).sum::<f64>() / n as f64;
    let u = space.fit(&chimera, &vec![1.0; n], 1e-4);
    let global = space.shape(&u);
    let surface = Surface::new(&f.model.template.with_points(chimera.clone()), &Similarity::identity()).unwrap();
    let target = Target::new(&surface, Similarity::identity());
    let landmarks: Vec<(u32, [f64; 3])> = f.model.info.landmarks.values().map(|&v| (v, chimera[v as usize])).collect();
    let settings = RegionalSettings::default();
    let regional = fit(&space, &f.model, &u, &target, &landmarks, &Rejection::default(), &settings);
    eprintln!(
        "chimera: global fit (true correspondences) {:.3} mm, regional fit {:.3} mm after {} rounds",
        error(&global),
        error(&regional.points),
        regional.rounds
    );
    assert_eq!(regional.rounds, settings.rounds);
    assert!(error(&regional.points) < 0.6 * error(&global), "the regional fit does not help");
    let off = RegionalSettings { rounds: 0, ..settings };
    assert_eq!(
        fit(&space, &f.model, &u, &target, &landmarks, &Rejection::default(), &off).points,
        global
    );
}

/// `points` (dataset frame, mm) with everything below `y0` bent about the horizontal axis
/// through `(·, y0, z0)`: the angle grows smoothly from 0 at `y0` to `max_deg` at `y0 − depth`
/// and stays there below — a chin and jaw held at another angle than any training face's.
fn bent(points: &[[f64; 3]], y0: f64, z0: f64, depth: f64, max_deg: f64) -> Vec<[f64; 3]> {
    points
        .iter()
        .map(|&[x, y, z]| {
            let s = ((y0 - y) / depth).clamp(0.0, 1.0);
            let a = max_deg.to_radians() * s * s * (3.0 - 2.0 * s);
            let (dy, dz) = (y - y0, z - z0);
            [x, y0 + dy * a.cos() - dz * a.sin(), z0 + dy * a.sin() + dz * a.cos()]
        })
        .collect()
}

#[test]
fn a_region_turned_away_from_the_mean_face_is_still_captured() {
    // The identity fit accepts correspondences up to `model_capture_mm` in every round
    // (docs/method.md step 2): with the range shrinking to the rejection floor (3 mm) after
    // two rounds, as before, the bent part of the face was left to the non-rigid ICP.
    let f = fixture();
    let id = 3;
    let chin = f.ds.shape_points(id, 0)[f.ds.landmarks["chin"] as usize];
    let bend = |p: &[[f64; 3]]| bent(p, chin[1] + 30.0, chin[2] - 40.0, 30.0, 14.0);
    let truth = bend(&f.ds.shape_points(id, 0));
    let fine = f.fine.template.with_points(bend(&f.fine.shape_points(id, 0)));
    let scan = simulate::raw_scan(
        &fine,
        &simulate::RawScan {
            noise: 0.05,
            hole: None,
            extra_geometry: false,
            shuffle: true,
            seed: 17,
        },
    );
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let noise = Normal::new(0.0, 0.3).unwrap();
    let clicks: BTreeMap<String, [f64; 3]> = f
        .model
        .info
        .landmarks
        .iter()
        .map(|(k, &v)| (k.clone(), truth[v as usize].map(|c| c + noise.sample(&mut rng))))
        .collect();
    let lm = sidecar(&clicks, &Similarity::identity(), Units::Mm, Units::Mm);
    // Error over the bent part of the face region.
    let region: Vec<u32> = f
        .model
        .eval_vertices
        .iter()
        .copied()
        .filter(|&v| truth[v as usize][1] < chin[1] + 20.0)
        .collect();
    assert!(region.len() > 50, "{} bent vertices", region.len());
    let error = |s: &RegisterSettings| {
        // The scan is in the dataset frame: the result is compared as it is.
        let reg = registered(&f.model, &scan, Some(&lm), s);
        region
            .iter()
            .map(|&v| norm(sub(reg.mesh.points[v as usize], truth[v as usize])))
            .sum::<f64>()
            / region.len() as f64
    };
    let now = error(&RegisterSettings::default());
    let shrinking = error(&RegisterSettings {
        model_capture_decay: 0.6,
        ..Default::default()
    });
    eprintln!(
        "bent chin and jaw ({} vertices): {now:.3} mm with the capture range kept, {shrinking:.3} mm with it shrinking",
        region.len()
    );
    // 1.44 against 1.60 mm at the time of writing (8°: 0.83 / 0.86, 20°: 2.22 / 2.29; the bent
    // chin is outside the identity space, so neither is small).
    assert!(now < 0.95 * shrinking, "{now} vs {shrinking}");
}
