//! Synthesis on a small in-memory dataset: equivariance under rigid motion and scale, bad input,
//! thread-count independence, and exactness on training identities.

mod common;

use common::small_dataset;
use rigsynth::mesh::procrustes::{axis_angle, Similarity};
use rigsynth::model::{train, TrainSettings};
use rigsynth::synth::{synthesize, Method, ModelContext, SynthError, SynthSettings};

fn setup() -> (rigsynth::dataset::Dataset, rigsynth::model::Model) {
    let ds = small_dataset(9, 5);
    let model = train(
        &ds,
        &TrainSettings {
            patches: 8,
            markers: 40,
            exclude: vec!["id08".into()],
            ..Default::default()
        },
    )
    .unwrap();
    (ds, model)
}

#[test]
fn synth_of_a_moved_neutral_is_the_moved_synth() {
    let (ds, model) = setup();
    let s = SynthSettings::default();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let neutral = ds.template.with_points(ds.shape_points(8, 0));
    let all: Vec<usize> = (0..model.n_expressions()).collect();
    let motion = Similarity {
        scale: 0.1,
        rotation: axis_angle([0.3, 1.0, -0.2], 2.0),
        translation: [100.0, -40.0, 7.0],
    };
    let moved = neutral.with_points(neutral.points.iter().map(|&p| motion.apply(p)).collect());
    for method in Method::all() {
        let a = synthesize(&ctx, &neutral, &all, method, &s).unwrap();
        let b = synthesize(&ctx, &moved, &all, method, &s).unwrap();
        for (sa, sb) in a.shapes.iter().zip(&b.shapes) {
            for (p, q) in sa.points.iter().zip(&sb.points) {
                let mp = motion.apply(*p);
                let d = rigsynth::mesh::norm(rigsynth::mesh::sub(mp, *q));
                // In the moved frame (scale 0.1): 5 µm in the model's mm — the iterative solves
                // start from a robustly estimated alignment, equal to ~1e-7 only.
                assert!(d < 5e-4, "{} {}: {d}", method.name(), sa.name);
            }
        }
    }
}

#[test]
fn the_neutral_comes_back_unchanged_and_results_do_not_depend_on_threads() {
    let (ds, model) = setup();
    let s = SynthSettings::default();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let neutral = ds.template.with_points(ds.shape_points(8, 0));
    let all: Vec<usize> = (0..model.n_expressions()).collect();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let a = one.install(|| synthesize(&ctx, &neutral, &all, Method::GLOBAL_LOCAL, &s).unwrap());
    let b = two.install(|| synthesize(&ctx, &neutral, &all, Method::GLOBAL_LOCAL, &s).unwrap());
    for (sa, sb) in a.shapes.iter().zip(&b.shapes) {
        assert_eq!(sa.points, sb.points, "{}", sa.name);
    }
    let n = &a.shapes[model.info.neutral];
    for (p, q) in n.points.iter().zip(&neutral.points) {
        assert!(rigsynth::mesh::norm(rigsynth::mesh::sub(*p, *q)) < 1e-9);
    }
}

#[test]
fn training_identities_are_reproduced_closely() {
    let ds = small_dataset(9, 5);
    let model = train(
        &ds,
        &TrainSettings {
            patches: 8,
            markers: 40,
            ..Default::default()
        },
    )
    .unwrap();
    let s = SynthSettings::default();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let neutral = ds.template.with_points(ds.shape_points(3, 0));
    let all: Vec<usize> = (0..model.n_expressions()).collect();
    let rig = synthesize(&ctx, &neutral, &all, Method::GLOBAL_LOCAL, &s).unwrap();
    for (e, shape) in rig.shapes.iter().enumerate() {
        let truth = ds.shape_points(3, e);
        let mean_dist = |x: &[[f64; 3]], y: &[[f64; 3]]| {
            x.iter()
                .zip(y)
                .map(|(a, b)| rigsynth::mesh::norm(rigsynth::mesh::sub(*a, *b)))
                .sum::<f64>()
                / y.len() as f64
        };
        let err = mean_dist(&shape.points, &truth);
        let motion = mean_dist(&neutral.points, &truth);
        assert!(
            err <= 0.1 * motion + 1e-9,
            "expression {}: {err} mm for {motion} mm of motion",
            shape.name
        );
    }
}

#[test]
fn bad_neutrals_are_refused() {
    let (ds, model) = setup();
    let s = SynthSettings::default();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let good = ds.template.with_points(ds.shape_points(8, 0));
    let mut nan = good.clone();
    nan.points[17][1] = f64::NAN;
    assert!(matches!(
        synthesize(&ctx, &nan, &[1], Method::GLOBAL_LOCAL, &s),
        Err(SynthError::NonFinite(17))
    ));
    let fewer = rigsynth::mesh::Mesh::from_polygons(good.points[..100].to_vec(), &[[0u32, 1, 2]]);
    assert!(matches!(
        synthesize(&ctx, &fewer, &[1], Method::GLOBAL_LOCAL, &s),
        Err(SynthError::VertexCount { .. })
    ));
    let mut degenerate = good.clone();
    let f = degenerate.face(5).to_vec();
    for &v in &f {
        degenerate.points[v as usize] = degenerate.points[f[0] as usize];
    }
    assert!(matches!(
        synthesize(&ctx, &degenerate, &[1], Method::GLOBAL_LOCAL, &s),
        Err(SynthError::DegenerateFaces { .. })
    ));
    let mut other = good.clone();
    other.face_indices.swap(0, 1);
    assert!(matches!(
        synthesize(&ctx, &other, &[1], Method::GLOBAL_LOCAL, &s),
        Err(SynthError::Topology)
    ));
}

#[test]
fn the_joint_patch_solve_recovers_an_exactly_representable_shape() {
    // A training identity's own expression lies in its local expression models (α = e_j, the
    // Procrustes frames as motions), so the energy of Eq. 13 has an exact zero there.
    use rigsynth::mesh::procrustes::{procrustes, Motion};
    use rigsynth::synth::local_identity::local_expression_models;
    use rigsynth::synth::local_solve::LocalSystem;
    use rigsynth::synth::reconstruct::blend_patches;
    let ds = small_dataset(7, 4);
    let model = train(
        &ds,
        &TrainSettings {
            patches: 8,
            markers: 40,
            ..Default::default()
        },
    )
    .unwrap();
    let s = SynthSettings::default();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let (j, e) = (4, 2);
    let truth = ds.shape_points(j, e);
    let patches = local_expression_models(&model, e);
    let ni = model.n_identities();
    let prior = vec![1.0 / ni as f64; ni];
    let init: Vec<_> = patches
        .iter()
        .zip(&model.layout.patches)
        .map(|(pm, p)| {
            procrustes(
                &pm.shape(&prior),
                &p.vertices.iter().map(|&v| truth[v as usize]).collect::<Vec<_>>(),
                None,
                Motion::Rigid,
            )
            .unwrap()
        })
        .collect();
    let system = LocalSystem::new(&ctx.cache, patches, ctx.dense.clone()).unwrap();
    let targets: Vec<Vec<[f64; 3]>> = model
        .layout
        .patches
        .iter()
        .map(|p| p.vertices.iter().map(|&v| truth[v as usize]).collect())
        .collect();
    let mut solve = s.solve.clone();
    solve.prior_weight = 1e-9;
    solve.max_iterations = 30;
    solve.tolerance = 1e-9;
    let sol = system
        .solve(&targets, &init, &vec![prior; model.layout.n_patches()], &solve)
        .unwrap();
    let blended = blend_patches(&model.layout, &system.pose_patches(&sol), model.n_vertices());
    let worst = blended
        .iter()
        .zip(&truth)
        .map(|(a, b)| rigsynth::mesh::norm(rigsynth::mesh::sub(*a, *b)))
        .fold(0.0, f64::max);
    assert!(worst < 1e-3, "worst vertex error {worst} mm");
    // (The coefficients themselves need not be e_j: this small data set's identities vary in
    // two parameters only, so its local bases are nearly collinear.)
    assert!(sol.energy.position < 1e-6, "position energy {}", sol.energy.position);
}

#[test]
fn still_skin_stays_still_with_the_motion_fade() {
    // Procedural faces: many vertices no expression moves (skull, neck). There the final shape
    // must follow the coarse shape `t + e^k − e^n` (the neutral, where the global model predicts
    // no motion), not the small spurious motions the patch fits leave (`synth::fade`).
    use rigsynth::dataset::procedural::{generate, GeneratorConfig};
    use rigsynth::model::global_fit::pose_expression;
    use rigsynth::synth::{synthesize_expression, TargetContext};
    let ds = generate(&GeneratorConfig {
        identities: 14,
        expressions: 8,
        vertices: 3000,
        seed: 5,
    })
    .unwrap();
    let held = ds.identities[13].clone();
    let model = train(
        &ds,
        &TrainSettings {
            patches: 16,
            exclude: vec![held],
            ..Default::default()
        },
    )
    .unwrap();
    let neutral = ds.shape_points(13, ds.neutral);
    let mut spurious = [0.0f64; 2];
    let mut count = 0usize;
    for (slot, fade) in [(0, 0.0), (1, SynthSettings::default().motion_fade_mm)] {
        let s = SynthSettings {
            motion_fade_mm: fade,
            ..Default::default()
        };
        let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
        let target = TargetContext::new(&ctx, &neutral, &[Method::GLOBAL_LOCAL], &s).unwrap();
        for e in (0..model.n_expressions()).filter(|&e| e != model.info.neutral) {
            let global_e = pose_expression(&model, &target.fit, e);
            let coarse = target.coarse(&global_e);
            let result = synthesize_expression(&ctx, &target, e, Method::GLOBAL_LOCAL, &s).unwrap();
            for v in 0..model.n_vertices() {
                let motion = rigsynth::mesh::norm(rigsynth::mesh::sub(global_e[v], target.global_neutral[v]));
                if motion < 1e-3 {
                    spurious[slot] += rigsynth::mesh::norm(rigsynth::mesh::sub(result.points[v], coarse[v]));
                    count += usize::from(slot == 0);
                }
            }
        }
    }
    eprintln!(
        "still vertices × expressions: {count}, spurious motion without the fade {:.2e} mm, with {:.2e} mm",
        spurious[0] / count as f64,
        spurious[1] / count as f64
    );
    assert!(count > 1000, "the test needs still vertices, found {count}");
    let (off, on) = (spurious[0] / count as f64, spurious[1] / count as f64);
    assert!(
        off > 1e-4,
        "without the fade the patch fits should leave some spurious motion ({off} mm)"
    );
    // Measured: 5.5e-3 mm without, 1.0e-3 mm with (what is left leaks in from the moving
    // skin through the gradient-domain integration).
    assert!(
        on < 0.3 * off,
        "still vertices moved {on} mm on average with the fade, {off} mm without"
    );
}
