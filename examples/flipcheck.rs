use rigsynth::dataset::ict;
use rigsynth::eval::metrics::Evaluator;
fn main() {
    let ds = ict::assemble(&ict::default_dir(), 3, &ict::DEFAULT_EXPRESSIONS, 7).unwrap();
    let ev = Evaluator::new(&ds.template, &[]);
    let n = ds.shape_points(0, 0);
    for e in [0usize, 1, 2] {
        let t = ds.shape_points(0, e);
        println!("expr {e}: flipped vs neutral {}  vs self {}", ev.errors(&t, &n).flipped_triangles, ev.errors(&t, &t).flipped_triangles);
    }
    let tris = rigsynth::mesh::triangulate::triangulate(&ds.template);
    let degenerate = tris.iter().filter(|t| { let p=|k:usize| n[t[k] as usize]; rigsynth::mesh::norm(rigsynth::mesh::cross(rigsynth::mesh::sub(p(1),p(0)), rigsynth::mesh::sub(p(2),p(0)))) < 1e-6 }).count();
    println!("triangles {} degenerate {}", tris.len(), degenerate);
}
