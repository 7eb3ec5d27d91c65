//! Raw-scan simulation for tests and benchmarks: a clean mesh turned into what a scanner
//! delivers — triangles instead of quads, another vertex order, noise, a hole, extra geometry
//! (a neck and a back plate) — so registration can be measured against a known answer.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::mesh::{norm, sub, Mesh};

/// What to do to a clean mesh (lengths in its units, mm for the procedural faces).
#[derive(Clone, Debug, PartialEq)]
pub struct RawScan {
    /// Standard deviation of the isotropic Gaussian noise added to every vertex.
    pub noise: f64,
    /// Faces with a corner within `radius` of `centre` are removed.
    pub hole: Option<([f64; 3], f64)>,
    /// Add an open cylinder below the face (a neck) and a plate behind it, both disconnected;
    /// placed for the procedural generator's frame (y up, z towards the viewer, mm).
    pub extra_geometry: bool,
    /// Shuffle vertex and face order.
    pub shuffle: bool,
    /// Seed of the random generator (ChaCha8) of the noise and the shuffle: the same seed gives
    /// the same scan.
    pub seed: u64,
}

/// Quads split into two triangles along alternating diagonals; other polygons kept.
pub fn triangulated_faces(mesh: &Mesh) -> Vec<Vec<u32>> {
    let mut out = Vec::with_capacity(2 * mesh.n_faces());
    for (f, face) in mesh.faces().enumerate() {
        match (face.len(), f % 2) {
            (4, 0) => {
                out.push(vec![face[0], face[1], face[2]]);
                out.push(vec![face[0], face[2], face[3]]);
            }
            (4, _) => {
                out.push(vec![face[0], face[1], face[3]]);
                out.push(vec![face[1], face[2], face[3]]);
            }
            _ => out.push(face.to_vec()),
        }
    }
    out
}

/// `mesh` in another topology on the same surface: triangulated ([`triangulated_faces`]), then
/// every triangle split into four at its edge midpoints (shared edges share their midpoint).
/// About 4× the vertices of a quad mesh's triangulation; the original vertices come first.
pub fn subdivided(mesh: &Mesh) -> Mesh {
    let mut points = mesh.points.clone();
    let mut midpoints: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
    let mut faces = Vec::new();
    for t in triangulated_faces(mesh) {
        if t.len() != 3 {
            faces.push(t);
            continue;
        }
        let mut mid = |a: u32, b: u32| -> u32 {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (points[a as usize], points[b as usize]);
                points.push([0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]), 0.5 * (p[2] + q[2])]);
                points.len() as u32 - 1
            })
        };
        let (a, b, c) = (t[0], t[1], t[2]);
        let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
        faces.extend([vec![a, ab, ca], vec![ab, b, bc], vec![ca, bc, c], vec![ab, bc, ca]]);
    }
    Mesh::from_polygons(points, &faces)
}

/// The raw scan of `mesh` under `s`. Unused vertices (e.g. inside the hole) are dropped.
pub fn raw_scan(mesh: &Mesh, s: &RawScan) -> Mesh {
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let mut points = mesh.points.clone();
    if s.noise > 0.0 {
        if let Ok(noise) = Normal::new(0.0, s.noise) {
            for p in points.iter_mut() {
                for c in p.iter_mut() {
                    *c += noise.sample(&mut rng);
                }
            }
        }
    }
    let mut faces = triangulated_faces(mesh);
    if let Some((c, r)) = s.hole {
        faces.retain(|f| f.iter().all(|&v| norm(sub(points[v as usize], c)) > r));
    }
    if s.extra_geometry {
        let base = points.len() as u32;
        let (rings, seg) = (12u32, 40u32);
        for j in 0..rings {
            for i in 0..seg {
                let a = i as f64 / seg as f64 * std::f64::consts::TAU;
                points.push([55.0 * a.cos(), -130.0 - 8.0 * j as f64, -60.0 + 45.0 * a.sin()]);
            }
        }
        for j in 0..rings - 1 {
            for i in 0..seg {
                let (a, b) = (base + j * seg + i, base + j * seg + (i + 1) % seg);
                faces.push(vec![a, b, b + seg, a + seg]);
            }
        }
        let base = points.len() as u32;
        for j in 0..10 {
            for i in 0..10 {
                points.push([-120.0 + 24.0 * i as f64, -120.0 + 24.0 * j as f64, -160.0]);
            }
        }
        for j in 0..9u32 {
            for i in 0..9u32 {
                let v = base + j * 10 + i;
                faces.push(vec![v, v + 1, v + 11, v + 10]);
            }
        }
    }
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    if s.shuffle {
        order.shuffle(&mut rng);
        faces.shuffle(&mut rng);
    }
    let mut used = vec![false; points.len()];
    for f in &faces {
        for &v in f {
            used[v as usize] = true;
        }
    }
    let kept: Vec<u32> = order.into_iter().filter(|&v| used[v as usize]).collect();
    let mut new_id = vec![u32::MAX; points.len()];
    for (k, &v) in kept.iter().enumerate() {
        new_id[v as usize] = k as u32;
    }
    let faces: Vec<Vec<u32>> = faces.iter().map(|f| f.iter().map(|&v| new_id[v as usize]).collect()).collect();
    Mesh::from_polygons(kept.iter().map(|&v| points[v as usize]).collect(), &faces)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subdivision_keeps_the_surface_in_another_topology() {
        let grid = Mesh::quad_grid(10);
        let fine = subdivided(&grid);
        // 11 × 11 vertices, 100 quads → 200 triangles → 800; every edge gets a midpoint.
        assert_eq!(fine.n_faces(), 800);
        assert_eq!(fine.n_vertices(), 121 + 100 + 2 * 10 * 11);
        assert!(fine.points.iter().all(|p| p[2] == 0.0));
        assert_eq!(&fine.points[..121], &grid.points[..]);
        fine.validate(std::path::Path::new("fine")).unwrap();
    }

    #[test]
    fn a_raw_grid_keeps_its_surface_and_loses_the_hole() {
        let grid = Mesh::quad_grid(20);
        let raw = raw_scan(
            &grid,
            &RawScan {
                noise: 0.0,
                hole: Some(([10.0, 10.0, 0.0], 3.0)),
                extra_geometry: false,
                shuffle: true,
                seed: 1,
            },
        );
        assert!(raw.faces().all(|f| f.len() == 3));
        assert!(raw.n_vertices() < grid.n_vertices());
        assert!(raw.points.iter().all(|p| p[2] == 0.0 && norm(sub(*p, [10.0, 10.0, 0.0])) > 2.0));
        raw.validate(std::path::Path::new("raw")).unwrap();
    }
}
