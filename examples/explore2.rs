use rigsynth::dataset::ict;
use rigsynth::eval::metrics::Evaluator;
use rigsynth::model::{train, TrainSettings};
use rigsynth::synth::method::{synthesize_expression, ModelContext, TargetContext};
use rigsynth::synth::{Method, SynthSettings};
use rigsynth::synth::global_fit::pose_expression;

fn main() {
    faer::set_global_parallelism(faer::Par::Seq);
    let nid = 24;
    let ds = ict::assemble(&ict::default_dir(), nid, &ict::DEFAULT_EXPRESSIONS, 7).unwrap();
    let held: Vec<String> = ds.identities[nid - 4..].to_vec();
    let model = train(&ds, &TrainSettings { exclude: held.clone(), ..Default::default() }).unwrap();
    let s = SynthSettings::default();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let ev = Evaluator::new(&ds.template, &model.eval_vertices);
    let mut sums = std::collections::BTreeMap::<String, (f64, usize, usize)>::new();
    for h in nid - 4..nid {
        let neutral = ds.shape_points(h, 0);
        let t = TargetContext::new(&ctx, &neutral, &[Method::GlobalLocal, Method::Transfer], &s).unwrap();
        for e in 1..ds.n_expressions() {
            let truth = ds.shape_points(h, e);
            let coarse = t.coarse(&pose_expression(&model, &t.fit, e));
            let mut add = |name: &str, pts: Vec<[f64; 3]>| {
                let er = ev.errors(&t.to_input_frame(&pts), &truth);
                let x = sums.entry(name.to_string()).or_default();
                x.0 += er.position_error_mm; x.1 += 1; x.2 += er.flipped_triangles;
            };
            add("coarse", coarse);
            add("global-local", synthesize_expression(&ctx, &t, e, Method::GlobalLocal, &s).unwrap().points);
            add("transfer", synthesize_expression(&ctx, &t, e, Method::Transfer, &s).unwrap().points);
            add("neutral", t.neutral.clone());
        }
    }
    for (k, (p, n, f)) in sums { println!("{k:<14} pos {:.3}  flips/shape {:.1}", p / n as f64, f as f64 / n as f64); }
}
