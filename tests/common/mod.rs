//! Shared helpers of the integration tests.
#![allow(dead_code)]

pub mod cli;
pub mod daemon;

use rigsynth::dataset::{Dataset, Units};
use rigsynth::mesh::Mesh;

/// A curved 30 × 30 grid; identity i and expression e deform it smoothly and non-linearly.
pub fn small_dataset(ni: usize, ne: usize) -> Dataset {
    let n = 30;
    let base: Vec<[f64; 3]> = (0..n * n)
        .map(|k| {
            let (x, y) = ((k % n) as f64 * 5.0 - 72.5, (k / n) as f64 * 5.0 - 72.5);
            [x, y, 60.0 - (x * x + y * y) / 200.0]
        })
        .collect();
    let mut quads = Vec::new();
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let v = (y * n + x) as u32;
            quads.push([v, v + 1, v + 1 + n as u32, v + n as u32]);
        }
    }
    let template = Mesh::from_polygons(base.clone(), &quads);
    let mut shapes = Vec::new();
    for i in 0..ni {
        let (a, b) = (1.0 + 0.05 * (i as f64).sin(), 3.0 * (i as f64 * 1.7).cos());
        for e in 0..ne {
            let s = e as f64 / ne as f64;
            for p in &base {
                let bump = b * (-(p[0] * p[0] + p[1] * p[1]) / 900.0).exp();
                let ex = if e == 0 {
                    0.0
                } else {
                    8.0 * s * ((p[0] + 10.0 * e as f64) / 20.0).sin() * (1.0 + 0.1 * b)
                };
                shapes.extend_from_slice(&[(a * p[0]) as f32, (p[1] + 0.3 * ex * ex / 8.0) as f32, (p[2] + bump + ex) as f32]);
            }
        }
    }
    Dataset {
        root: None,
        units: Units::Mm,
        template,
        identities: (0..ni).map(|i| format!("id{i:02}")).collect(),
        expressions: (0..ne)
            .map(|e| if e == 0 { "neutral".to_string() } else { format!("expr{e}") })
            .collect(),
        neutral: 0,
        shapes,
        landmarks: [("center".to_string(), 435u32)].into_iter().collect(),
        patches: None,
        markers: None,
        eval_vertices: None,
    }
}
