use rigsynth::dataset::ict;
use rigsynth::eval::evaluate;
use rigsynth::model::{train, TrainSettings};
use rigsynth::synth::{Method, SynthSettings};
use std::time::Instant;

fn main() {
    faer::set_global_parallelism(faer::Par::Seq);
    let args: Vec<String> = std::env::args().collect();
    let nid: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(24);
    let t0 = Instant::now();
    let ds = ict::assemble(&ict::default_dir(), nid, &ict::DEFAULT_EXPRESSIONS, 7).unwrap();
    println!("assembled {} x {} x {} in {:.1}s", ds.n_identities(), ds.n_expressions(), ds.n_vertices(), t0.elapsed().as_secs_f64());
    let held: Vec<String> = ds.identities[nid - 4..].to_vec();
    let settings = TrainSettings { exclude: held.clone(), ..Default::default() };
    let t0 = Instant::now();
    let model = train(&ds, &settings).unwrap();
    println!("trained in {:.1}s: {:?}", t0.elapsed().as_secs_f64(), model.info.seconds);
    let mut s = SynthSettings::default();
    if let Some(x) = args.get(2) { s.global_prior = x.parse().unwrap(); }
    if let Some(x) = args.get(3) { s.dense_constraints = if x == "pos" { rigsynth::synth::DenseConstraints::Positions } else { rigsynth::synth::DenseConstraints::Motion }; }
    let t0 = Instant::now();
    let r = evaluate(&model, &ds, &held, &Method::ALL, &s).unwrap();
    println!("eval in {:.1}s", t0.elapsed().as_secs_f64());
    for (m, rep) in &r.methods {
        println!("{:<28} pos {:.3} mm  normal {:.2} deg  flipped {}  worst {:.2}", m, rep.position_error_mm, rep.normal_error_deg, rep.flipped_triangles, rep.worst_position_error_mm);
    }
    for (k, v) in &r.seconds { println!("  {k}: {v:.2}s"); }
}
