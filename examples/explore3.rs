use rigsynth::eval::metrics::Evaluator;
use rigsynth::model::{train, TrainSettings};
use rigsynth::synth::method::{synthesize_expression, ModelContext, TargetContext};
use rigsynth::synth::{Method, SynthSettings};
use rigsynth::synth::reconstruct::blend_patches;

fn main() {
    faer::set_global_parallelism(faer::Par::Seq);
    let nid = 40;
    let gp: f64 = std::env::args().nth(1).and_then(|x| x.parse().ok()).unwrap_or(10.0);
    let ds = if std::env::var("ICT").is_ok() { rigsynth::dataset::ict::assemble(&rigsynth::dataset::ict::default_dir(), nid, &rigsynth::dataset::ict::DEFAULT_EXPRESSIONS, 7).unwrap() } else { rigsynth::dataset::synth::generate(&rigsynth::dataset::synth::SynthConfig { identities: nid, expressions: 21, vertices: 10000, seed: 1 }).unwrap() };
    let held: Vec<String> = ds.identities[nid - 6..].to_vec();
    let model = train(&ds, &TrainSettings { exclude: held.clone(), ..Default::default() }).unwrap();
    let mut s = SynthSettings::default();
    s.global_prior = gp;
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let ev = Evaluator::new(&ds.template, &model.eval_vertices);
    let mut acc = std::collections::BTreeMap::<&str, (f64, usize)>::new();
    for h in nid - 6..nid {
        let neutral = ds.shape_points(h, 0);
        let t = TargetContext::new(&ctx, &neutral, &[Method::GlobalLocal, Method::Transfer], &s).unwrap();
        let li = t.identity.as_ref().unwrap();
        for e in 1..ds.n_expressions() {
            let truth = ds.shape_points(h, e);
            let posed: Vec<Vec<[f64;3]>> = li.iter().map(|l| { let mut a = vec![0.0; model.n_expressions()]; a[e] = 1.0; l.model.shape(&a).into_iter().map(|p| l.frame.apply(p)).collect() }).collect();
            let idpred = t.to_input_frame(&blend_patches(&model.layout, &posed, model.n_vertices()));
            let tr = t.to_input_frame(&synthesize_expression(&ctx, &t, e, Method::Transfer, &s).unwrap().points);
            let gl = t.to_input_frame(&synthesize_expression(&ctx, &t, e, Method::GlobalLocal, &s).unwrap().points);
            let sys = t.identity_dense.as_ref().unwrap();
            let trm = synthesize_expression(&ctx, &t, e, Method::Transfer, &s).unwrap().points;
            let tm: Vec<[f64;3]> = truth.iter().map(|&p| t.alignment.transform.apply(p)).collect();
            let (o1, _) = t.local_identity_step(&ctx, sys, &ctx.dense, e, &tm).unwrap();
            let (o2, _) = t.local_identity_step(&ctx, sys, &ctx.dense, e, &trm).unwrap();
            let o1 = t.to_input_frame(&o1); let o2 = t.to_input_frame(&o2);
            for (name, p) in [("identity-model-posed", &idpred), ("transfer", &tr), ("global-local", &gl), ("idstep(truth)", &o1), ("idstep(transfer)", &o2)] {
                let x = acc.entry(name).or_default(); x.0 += ev.errors(p, &truth).position_error_mm; x.1 += 1;
            }
        }
    }
    for (k, (a, n)) in acc { println!("{k:<22} {:.3}", a / n as f64); }
}
