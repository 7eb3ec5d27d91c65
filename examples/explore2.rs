use rigsynth::eval::metrics::Evaluator;
use rigsynth::model::{train, TrainSettings};
use rigsynth::synth::method::{synthesize_expression, ModelContext, TargetContext};
use rigsynth::synth::{Method, SynthSettings};
use rigsynth::synth::global_fit::pose_expression;

fn main() {
    faer::set_global_parallelism(faer::Par::Seq);
    let nid = 40;
    let ds = rigsynth::dataset::synth::generate(&rigsynth::dataset::synth::SynthConfig { identities: nid, expressions: 21, vertices: 10000, seed: 1 }).unwrap();
    let held: Vec<String> = ds.identities[nid - 6..].to_vec();
    let model = train(&ds, &TrainSettings { exclude: held.clone(), ..Default::default() }).unwrap();
    let s = SynthSettings::default();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let ev = Evaluator::new(&ds.template, &model.eval_vertices);
    let e = ds.expressions.iter().position(|x| x == "jawOpen").unwrap();
    // mean training delta
    let nv = ds.n_vertices();
    let mut mean_delta = vec![[0.0f64; 3]; nv];
    for i in 0..nid - 6 { let n = ds.shape_points(i, 0); let x = ds.shape_points(i, e); for v in 0..nv { for k in 0..3 { mean_delta[v][k] += (x[v][k] - n[v][k]) / (nid - 6) as f64; } } }
    for h in nid - 6..nid {
        let neutral = ds.shape_points(h, 0);
        let truth = ds.shape_points(h, e);
        let t = TargetContext::new(&ctx, &neutral, &[Method::GlobalLocal, Method::Transfer], &s).unwrap();
        let coarse = t.to_input_frame(&t.coarse(&pose_expression(&model, &t.fit, e)));
        let meanmot: Vec<[f64;3]> = (0..nv).map(|v| [neutral[v][0]+mean_delta[v][0], neutral[v][1]+mean_delta[v][1], neutral[v][2]+mean_delta[v][2]]).collect();
        let gl = t.to_input_frame(&synthesize_expression(&ctx, &t, e, Method::GlobalLocal, &s).unwrap().points);
        println!("{}: motion {:.2} coarse {:.2} mean-delta {:.2} global-local {:.2} | align scale {:.4} fit rms {:.2}", ds.identities[h], ev.errors(&neutral, &truth).position_error_mm, ev.errors(&coarse, &truth).position_error_mm, ev.errors(&meanmot, &truth).position_error_mm, ev.errors(&gl, &truth).position_error_mm, t.alignment.transform.scale, t.fit.rms_residual_mm);
    }
}
