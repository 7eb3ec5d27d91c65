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
    let ds = if std::env::var("ICT").is_ok() { ict::assemble(&ict::default_dir(), nid, &ict::DEFAULT_EXPRESSIONS, 7).unwrap() } else {
        let v = std::env::var("VERTS").ok().and_then(|x| x.parse().ok()).unwrap_or(10000);
        let ne = std::env::var("NEXP").ok().and_then(|x| x.parse().ok()).unwrap_or(21);
        rigsynth::dataset::synth::generate(&rigsynth::dataset::synth::SynthConfig { identities: nid, expressions: ne, vertices: v, seed: 1 }).unwrap() };
    println!("assembled {} x {} x {} in {:.1}s", ds.n_identities(), ds.n_expressions(), ds.n_vertices(), t0.elapsed().as_secs_f64());
    let nheld = std::env::var("HELD").ok().and_then(|x| x.parse().ok()).unwrap_or(4usize);
    let held: Vec<String> = ds.identities[nid - nheld..].to_vec();
    let mut s_samples = 48usize;
    let envu = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<usize>().ok());
    let mut settings = TrainSettings { exclude: held.clone(), ..Default::default() };
    if let Some(v) = envu("MARKERS") { settings.markers = v; }
    if let Some(v) = envu("PATCHES") { settings.patches = v; }
    if let Some(v) = std::env::var("OVERLAP").ok().and_then(|x| x.parse::<f64>().ok()) { settings.overlap = v; }
    if let Some(v) = envu("SAMPLES") { s_samples = v; }
    let t0 = Instant::now();
    let model = train(&ds, &settings).unwrap();
    println!("trained in {:.1}s: {:?}", t0.elapsed().as_secs_f64(), model.info.seconds);
    let mut s = SynthSettings::default();
    s.solve.overlap_samples = s_samples;
    if let Some(x) = args.get(2) { s.global_prior = x.parse().unwrap(); }
    if let Some(x) = args.get(3) { s.dense_constraints = if x == "pos" { rigsynth::synth::DenseConstraints::Positions } else { rigsynth::synth::DenseConstraints::Motion }; }
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    if let Some(v) = env("LO") { s.solve.lambda_overlap = v; }
    if let Some(v) = env("LC") { s.solve.lambda_consistency = v; }
    if let Some(v) = env("REFV") { s.solve.reference_vertices = v; }
    if let Some(v) = env("IDP") { s.identity_prior = v; }
    if let Some(v) = env("PW") { s.solve.prior_weight = v; }
    if let Some(v) = env("CW") { s.coarse_weight = v; }
    if std::env::var("ABS").is_ok() { s.expression_form = rigsynth::synth::ExpressionForm::Absolute; }
    let methods: Vec<Method> = match std::env::var("METHODS") { Ok(m) => m.split(',').map(|x| Method::parse(x).unwrap()).collect(), Err(_) => Method::ALL.to_vec() };
    let t0 = Instant::now();
    let r = evaluate(&model, &ds, &held, &methods, &s).unwrap();
    println!("eval in {:.1}s", t0.elapsed().as_secs_f64());
    for (m, rep) in &r.methods {
        println!("{:<28} pos {:.3} mm  normal {:.2} deg  flipped {}  worst {:.2}", m, rep.position_error_mm, rep.normal_error_deg, rep.flipped_triangles, rep.worst_position_error_mm);
    }
    if std::env::var("DETAIL").is_ok() {
        let names: Vec<&String> = r.methods["transfer"].per_expression.keys().collect();
        print!("{:<16}", "expr"); for m in r.methods.keys() { print!(" {:>10}", &m[..m.len().min(10)]); } println!();
        for n in &names { print!("{:<16}", n); for m in r.methods.values() { print!(" {:>6.3}/{:<5.2}", m.per_expression[*n].position_error_mm, m.per_expression[*n].normal_error_deg); } println!(); }
        for n in r.methods["transfer"].per_identity.keys() { print!("{:<16}", n); for m in r.methods.values() { print!(" {:>10.3}", m.per_identity[n].position_error_mm); } println!(); }
    }
    if std::env::var("SECS").is_ok() { for (k, v) in &r.seconds { println!("  {k}: {v:.2}s"); } }
}
