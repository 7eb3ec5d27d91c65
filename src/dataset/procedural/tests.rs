//! Tests of the procedural face generator (run with `cargo test --release`).

use super::*;
use crate::mesh::{cross, dot, norm, sub};

fn cfg(identities: usize, expressions: usize, vertices: usize, seed: u64) -> GeneratorConfig {
    GeneratorConfig {
        identities,
        expressions,
        vertices,
        seed,
    }
}

fn point(ds: &Dataset, i: usize, e: usize, v: usize) -> [f64; 3] {
    let s = ds.shape(i, e);
    [s[3 * v] as f64, s[3 * v + 1] as f64, s[3 * v + 2] as f64]
}

/// Quad normal from the diagonals (not normalised).
fn quad_normal(p: &[[f64; 3]], f: &[u32]) -> [f64; 3] {
    cross(sub(p[f[2] as usize], p[f[0] as usize]), sub(p[f[3] as usize], p[f[1] as usize]))
}

/// Elevation angle of `p` seen from the centre of the radial parameterisation.
fn elevation(p: [f64; 3]) -> f64 {
    let d = sub(p, ORIGIN);
    d[1].atan2(d[0].hypot(d[2]))
}

fn expr(ds: &Dataset, name: &str) -> usize {
    ds.expressions
        .iter()
        .position(|e| e == name)
        .unwrap_or_else(|| panic!("no expression {name}"))
}

fn lm(ds: &Dataset, name: &str) -> usize {
    ds.landmarks[name] as usize
}

#[test]
fn expression_list() {
    let names = expression_names();
    assert_eq!(names[0], "neutral");
    assert!(names.len() >= 25, "{} names", names.len());
    let head = [
        "neutral",
        "jawOpen",
        "mouthSmile_L",
        "mouthSmile_R",
        "mouthPucker",
        "mouthFunnel",
        "browInnerUp",
        "browDown_L",
        "browDown_R",
        "eyeBlink_L",
        "eyeBlink_R",
        "cheekPuff",
        "noseSneer_L",
        "noseSneer_R",
        "mouthFrown_L",
        "mouthFrown_R",
        "mouthStretch_L",
        "mouthStretch_R",
        "jawLeft",
        "jawRight",
        "browOuterUp_L",
        "browOuterUp_R",
        "eyeSquint_L",
        "eyeSquint_R",
        "mouthPress_L",
        "mouthPress_R",
        "mouthUpperUp_L",
        "mouthUpperUp_R",
        "mouthLowerDown_L",
        "mouthLowerDown_R",
    ];
    assert_eq!(&names[..head.len()], &head);
    let mut sorted = names.to_vec();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), names.len(), "duplicate names");
}

#[test]
fn config_errors() {
    let n = expression_names().len();
    assert!(matches!(generate(&cfg(2, 3, 100, 1)), Err(GeneratorError::TooFewVertices { .. })));
    assert!(matches!(
        generate(&cfg(2, 3, MAX_VERTICES + 1, 1)),
        Err(GeneratorError::TooManyVertices { .. })
    ));
    assert!(matches!(
        generate(&cfg(2, 1, 2000, 1)),
        Err(GeneratorError::TooFewExpressions { .. })
    ));
    assert!(matches!(
        generate(&cfg(2, n + 1, 2000, 1)),
        Err(GeneratorError::TooManyExpressions { .. })
    ));
    assert!(matches!(
        generate(&cfg(0, 3, 2000, 1)),
        Err(GeneratorError::TooFewIdentities { .. })
    ));
    assert!(matches!(
        generate(&cfg(MAX_IDENTITIES + 1, 3, 2000, 1)),
        Err(GeneratorError::TooManyIdentities { .. })
    ));
    assert!(matches!(
        validate_config(&cfg(50_000, n, 1_000_000, 1)),
        Err(GeneratorError::TooLarge { .. })
    ));
    assert!(validate_config(&GeneratorConfig::default()).is_ok());
    let d = GeneratorConfig::default();
    assert_eq!((d.identities, d.expressions, d.vertices, d.seed), (40, 21, 10_000, 1));
}

#[test]
fn deterministic_per_seed_and_thread_count() {
    let c = cfg(3, 8, 1500, 5);
    let a = generate(&c).unwrap();
    let b = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| generate(&c).unwrap());
    assert_eq!(a.shapes, b.shapes);
    assert_eq!(a.template, b.template);
    assert_eq!(a.landmarks, b.landmarks);
    let other = generate(&cfg(3, 8, 1500, 6)).unwrap();
    assert_eq!(other.template, a.template, "the template does not depend on the seed");
    assert_ne!(other.shapes, a.shapes);
    // Identities and expressions are prefixes: fewer of either gives the same faces.
    let small = generate(&cfg(2, 5, 1500, 5)).unwrap();
    for i in 0..2 {
        for e in 0..5 {
            assert_eq!(small.shape(i, e), a.shape(i, e));
        }
    }
}

#[test]
fn vertex_counts_near_target() {
    for &n in &[1000usize, 10_000] {
        let ds = generate(&cfg(2, 3, n, 1)).unwrap();
        let got = ds.n_vertices() as f64;
        assert!((got / n as f64 - 1.0).abs() < 0.1, "target {n}, got {got}");
        assert_eq!(ds.shapes.len(), 2 * 3 * 3 * ds.n_vertices());
    }
    let ds = generate(&cfg(2, 2, 200_000, 1)).unwrap();
    let got = ds.n_vertices() as f64;
    assert!((got / 200_000.0 - 1.0).abs() < 0.05, "got {got}");
    assert!(ds.shapes.iter().all(|x| x.is_finite()));
}

#[test]
fn topology_quads_uvs_dimensions() {
    for &n in &[1000usize, 12_000] {
        let ds = generate(&cfg(3, 6, n, 3)).unwrap();
        let t = &ds.template;
        t.validate(std::path::Path::new("synth")).unwrap();
        assert!(t.faces().all(|f| f.len() == 4), "quads only");
        let nv = t.n_vertices() as u32;
        assert!(t.face_indices.iter().all(|&i| i < nv));
        let uv = t.uvs.as_ref().expect("uvs");
        assert!(uv.coords.iter().all(|c| (0.0..=1.0).contains(&c[0]) && (0.0..=1.0).contains(&c[1])));
        assert!(ds.shapes.iter().all(|x| x.is_finite()));
        // Every vertex is used by a face.
        let mut used = vec![false; t.n_vertices()];
        for &i in &t.face_indices {
            used[i as usize] = true;
        }
        assert!(used.iter().all(|&u| u));
        // No degenerate quads and outward (+z on the face) orientation.
        for (f, face) in t.faces().enumerate() {
            let nrm = quad_normal(&t.points, face);
            assert!(norm(nrm) > 1e-3, "degenerate quad {f}");
        }
        let tip = lm(&ds, "noseTip");
        let face_z: f64 = t
            .faces()
            .filter(|f| f.contains(&(tip as u32)))
            .map(|f| quad_normal(&t.points, f)[2])
            .sum();
        assert!(face_z > 0.0, "normals point towards the viewer on the face");
        // Head about 140–160 mm wide and 190–230 mm tall.
        let (lo, hi) = t.bounding_box().unwrap();
        let (w, h) = (hi[0] - lo[0], hi[1] - lo[1]);
        assert!((140.0..=160.0).contains(&w), "width {w}");
        assert!((190.0..=230.0).contains(&h), "height {h}");
        // Metadata.
        assert_eq!(ds.identities[0], "id000");
        assert_eq!(ds.units, Units::Mm);
        assert_eq!(ds.neutral, 0);
        assert!(ds.root.is_none() && ds.patches.is_none() && ds.markers.is_none());
        let ev = ds.eval_vertices.as_ref().unwrap();
        assert!(ev.len() > t.n_vertices() / 3 && ev.len() < t.n_vertices());
        for name in [
            "noseTip",
            "chin",
            "mouthCorner_L",
            "mouthCorner_R",
            "upperLipCenter",
            "lowerLipCenter",
            "eyeOuter_L",
            "eyeOuter_R",
            "eyeInner_L",
            "eyeInner_R",
            "browInner_L",
            "browInner_R",
            "browOuter_L",
            "browOuter_R",
            "jawAngle_L",
            "jawAngle_R",
            "foreheadCenter",
        ] {
            let v = *ds.landmarks.get(name).unwrap_or_else(|| panic!("landmark {name}"));
            assert!(v < nv);
        }
        // Anatomical sanity: left is +x, nose tip is the most forward landmark.
        let p = |n: &str| t.points[lm(&ds, n)];
        assert!(p("mouthCorner_L")[0] > 15.0 && p("mouthCorner_R")[0] < -15.0);
        assert!(p("eyeOuter_L")[0] > p("eyeInner_L")[0]);
        assert!(p("noseTip")[2] > p("upperLipCenter")[2] && p("noseTip")[2] > p("chin")[2]);
        assert!(p("foreheadCenter")[1] > p("noseTip")[1] && p("noseTip")[1] > p("chin")[1]);
    }
}

/// Worst cosine between each quad's normal in every expression and in that identity's neutral,
/// and between each identity's neutral and the template.
fn worst_cosines(ds: &Dataset) -> (f64, f64, String) {
    let t = &ds.template;
    let faces: Vec<&[u32]> = t.faces().collect();
    let tn: Vec<[f64; 3]> = faces.iter().map(|f| quad_normal(&t.points, f)).collect();
    let (mut worst_e, mut worst_id, mut where_) = (1.0f64, 1.0f64, String::new());
    for i in 0..ds.n_identities() {
        let p0 = ds.shape_points(i, 0);
        let n0: Vec<[f64; 3]> = faces.iter().map(|f| quad_normal(&p0, f)).collect();
        for (a, b) in n0.iter().zip(&tn) {
            worst_id = worst_id.min(dot(*a, *b) / (norm(*a) * norm(*b)));
        }
        for e in 1..ds.n_expressions() {
            let pe = ds.shape_points(i, e);
            for (f, face) in faces.iter().enumerate() {
                let ne = quad_normal(&pe, face);
                let c = dot(ne, n0[f]) / (norm(ne) * norm(n0[f]));
                if c < worst_e {
                    worst_e = c;
                    where_ = format!("identity {i} {} quad {f}", ds.expressions[e]);
                }
            }
        }
    }
    (worst_e, worst_id, where_)
}

#[test]
fn no_flipped_quads_in_any_expression() {
    let n = expression_names().len();
    for &(seed, verts, ids) in &[(1u64, 1000usize, 8usize), (7, 4000, 8), (23, 15_000, 4), (99, 40_000, 2)] {
        let ds = generate(&cfg(ids, n, verts, seed)).unwrap();
        let (we, wi, at) = worst_cosines(&ds);
        assert!(
            we > 0.0,
            "seed {seed}, {verts} vertices: a quad turned by more than 90° ({we:.3}) at {at}"
        );
        assert!(
            wi > 0.0,
            "seed {seed}, {verts} vertices: an identity's neutral flips a template quad ({wi:.3})"
        );
    }
}

#[test]
fn lips_and_lids_separate_but_never_cross() {
    let n = expression_names().len();
    let ds = generate(&cfg(6, n, 6000, 11)).unwrap();
    let grid = topology::Grid::new(6000);
    assert_eq!(grid.n_vertices(), ds.n_vertices());
    let pairs = |s: topology::Slit| -> Vec<(usize, usize)> {
        ((s.i0 + 1)..s.i1)
            .map(|i| (grid.vertex(i, s.row + 1) as usize, grid.vertex(i, s.row) as usize))
            .collect()
    };
    let mouth = pairs(grid.mouth);
    let eyes = [pairs(grid.eyes[0]), pairs(grid.eyes[1])];
    let centre = |v: &[(usize, usize)]| v[v.len() / 2];
    let (jaw, blink) = (expr(&ds, "jawOpen"), [expr(&ds, "eyeBlink_L"), expr(&ds, "eyeBlink_R")]);
    for i in 0..ds.n_identities() {
        for e in 0..ds.n_expressions() {
            // Seen from the centre of the radial parameterisation, the upper edge of each slit
            // stays above the lower one: the lips and lids never pass through each other.
            for &(u, l) in mouth.iter().chain(&eyes[0]).chain(&eyes[1]) {
                let d = elevation(point(&ds, i, e, u)) - elevation(point(&ds, i, e, l));
                assert!(d > -1e-3, "identity {i} {}: slit edges crossed ({d} rad)", ds.expressions[e]);
            }
        }
        // Lips closed at rest, open with the jaw.
        let (u, l) = centre(&mouth);
        let gap = |e| norm(sub(point(&ds, i, e, u), point(&ds, i, e, l)));
        assert!(gap(0) < 1.0, "lips closed at rest: {}", gap(0));
        assert!(gap(jaw) > 10.0, "jawOpen opens the lips: {}", gap(jaw));
        // Eyes open at rest, closed on a blink, on every column of the eye.
        for k in 0..2 {
            let (u, l) = centre(&eyes[k]);
            let open = point(&ds, i, 0, u)[1] - point(&ds, i, 0, l)[1];
            assert!(open > 6.0, "eye open at rest: {open}");
            for &(u, l) in &eyes[k] {
                let g = norm(sub(point(&ds, i, blink[k], u), point(&ds, i, blink[k], l)));
                assert!(g < 1.0, "identity {i}: blink leaves a gap of {g} mm");
            }
            // The other eye stays open.
            let (u, l) = centre(&eyes[1 - k]);
            assert!(point(&ds, i, blink[k], u)[1] - point(&ds, i, blink[k], l)[1] > 5.0);
        }
    }
}

#[test]
fn expression_magnitudes_are_realistic() {
    let ds = generate(&cfg(12, 24, 5000, 2)).unwrap();
    let moved = |i: usize, e: usize, l: &str| {
        let v = lm(&ds, l);
        norm(sub(point(&ds, i, e, v), point(&ds, i, 0, v)))
    };
    let (jaw, brow, smile, outer) = (
        expr(&ds, "jawOpen"),
        expr(&ds, "browInnerUp"),
        expr(&ds, "mouthSmile_L"),
        expr(&ds, "browOuterUp_L"),
    );
    for i in 0..ds.n_identities() {
        let chin = moved(i, jaw, "chin");
        assert!((15.0..=40.0).contains(&chin), "jawOpen moves the chin {chin} mm");
        assert!(moved(i, jaw, "foreheadCenter") < 0.01, "jawOpen leaves the forehead");
        let b = moved(i, brow, "browInner_L");
        assert!((2.0..=15.0).contains(&b), "browInnerUp moves the inner brow {b} mm");
        let b = moved(i, outer, "browOuter_L");
        assert!((2.0..=15.0).contains(&b), "browOuterUp moves the outer brow {b} mm");
        let c = moved(i, smile, "mouthCorner_L");
        assert!((5.0..=20.0).contains(&c), "smile moves the mouth corner {c} mm");
        assert!(moved(i, smile, "mouthCorner_R") < c / 3.0, "smile_L is mostly one-sided");
    }
    // Identities differ by several millimetres.
    let t = &ds.template.points;
    let ev = ds.eval_vertices.as_ref().unwrap();
    for i in 0..ds.n_identities() {
        let p = ds.shape_points(i, 0);
        let d: Vec<f64> = ev.iter().map(|&v| norm(sub(p[v as usize], t[v as usize]))).collect();
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        let max = d.iter().cloned().fold(0.0, f64::max);
        assert!(
            rms > 1.5 && max > 5.0 && max < 40.0,
            "identity {i}: rms {rms:.2} max {max:.2} mm from the mean face"
        );
    }
}

/// The documented identity-variation floor (see `docs/generator.md`).
#[test]
fn identity_variation_floor() {
    let ds = generate(&cfg(16, 21, 4000, 1)).unwrap();
    let var = expression_variation_mm(&ds);
    assert_eq!(var[0], 0.0);
    let stats = expression_stats(&ds);
    let get = |n: &str| stats.iter().find(|s| s.name == n).unwrap();
    assert!(
        get("jawOpen").variation_mm > 1.0,
        "jawOpen variation {:.2} mm",
        get("jawOpen").variation_mm
    );
    assert!(get("jawOpen").active_variation_mm > 1.5);
    assert!(
        get("mouthSmile_L").active_variation_mm > 1.0,
        "smile variation {:.2}",
        get("mouthSmile_L").active_variation_mm
    );
    let mean_active: f64 = stats[1..].iter().map(|s| s.active_variation_mm).sum::<f64>() / (stats.len() - 1) as f64;
    assert!(mean_active > 0.6, "mean active variation {mean_active:.2} mm");
    for s in &stats[1..] {
        assert!(s.motion_rms_mm > 0.05, "{} barely moves", s.name);
        assert!((s.variation_mm - var[expr(&ds, &s.name)]).abs() < 1e-9);
        // A linear map from the neutral face does not explain the identity-specific motion.
        assert!(s.linear_residual_mm > 0.3 * s.linear_baseline_mm, "{}: {:?}", s.name, s);
    }
}
