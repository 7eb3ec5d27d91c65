//! The procedural face generator: the crate's embedded default data source.
//!
//! [`generate`] builds a complete [`Dataset`] of `identities × expressions` faces in one shared
//! quad topology, in millimetres, deterministically from a seed (see `docs/generator.md`):
//!
//! * [`topology`]: the template grid with the eye openings and the mouth slit cut out, and UVs;
//! * [`identity`]: random identity parameters and the neutral face of an identity (a radial
//!   graph around a point inside the head: skull, orbits, nose, lips, chin, jaw, skin detail);
//! * [`expressions`]: the expression list and the anatomical deformers (pulls anchored at the
//!   identity's landmarks, lids, jaw rotation about the identity's hinge, …);
//! * [`wrinkles`]: compression-driven wrinkles;
//! * [`metrics`]: how much expressions differ between identities, and how linearly they
//!   follow from the neutral face.
//!
//! Output frame: x to the subject's left (viewer's right), y up, z towards the viewer; the
//! origin is between the eyes at the corneal plane. A face is about 150 mm wide and 220 mm tall.

mod expressions;
mod identity;
mod kernels;
mod layout;
pub mod metrics;
mod noise;
mod topology;
mod wrinkles;

#[cfg(test)]
mod tests;

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::{Dataset, Units};
use identity::{Face, Identity, SIDES};
use layout::*;
use topology::Grid;

pub use metrics::{expression_stats, expression_variation_mm, ExpressionStats};

/// Smallest supported vertex count.
pub const MIN_VERTICES: usize = 700;
/// Largest supported vertex count.
pub const MAX_VERTICES: usize = 4_000_000;
/// Largest supported number of identities.
pub const MAX_IDENTITIES: usize = 100_000;
/// Largest supported size of the shape tensor, in f32 values (`#I · #E · 3 · #V`): 16 GiB.
pub const MAX_SHAPE_FLOATS: usize = 1 << 32;

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GeneratorConfig {
    /// Number of identities (≥ 1).
    pub identities: usize,
    /// Number of expressions including neutral (2 ..= [`expression_names`]`().len()`); the
    /// first `expressions` names of the list are used.
    pub expressions: usize,
    /// Approximate number of template vertices ([`MIN_VERTICES`] ..= [`MAX_VERTICES`]); the
    /// grid resolution is chosen from it.
    pub vertices: usize,
    /// Seed: the same seed gives a bit-identical dataset.
    pub seed: u64,
}

impl Default for GeneratorConfig {
    /// 40 identities, 21 expressions, about 10 000 vertices, seed 1.
    fn default() -> Self {
        GeneratorConfig {
            identities: 40,
            expressions: 21,
            vertices: 10_000,
            seed: 1,
        }
    }
}

/// Why a configuration cannot be generated.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum GeneratorError {
    /// [`GeneratorConfig::vertices`] is below [`MIN_VERTICES`].
    #[error("too few vertices: {requested} requested, at least {min} needed")]
    TooFewVertices {
        /// The vertex count asked for.
        requested: usize,
        /// The smallest supported, [`MIN_VERTICES`].
        min: usize,
    },
    /// [`GeneratorConfig::vertices`] is above [`MAX_VERTICES`].
    #[error("too many vertices: {requested} requested, at most {max} supported")]
    TooManyVertices {
        /// The vertex count asked for.
        requested: usize,
        /// The largest supported, [`MAX_VERTICES`].
        max: usize,
    },
    /// [`GeneratorConfig::expressions`] is below 2 (the neutral and one more).
    #[error("too few expressions: {requested} requested, at least {min} (neutral and one more) needed")]
    TooFewExpressions {
        /// The expression count asked for.
        requested: usize,
        /// The smallest supported: 2.
        min: usize,
    },
    /// [`GeneratorConfig::expressions`] exceeds the generator's named expressions.
    #[error("too many expressions: {requested} requested, the generator has {max}")]
    TooManyExpressions {
        /// The expression count asked for.
        requested: usize,
        /// Expressions the generator has, `expression_names().len()`.
        max: usize,
    },
    /// [`GeneratorConfig::identities`] is 0.
    #[error("too few identities: {requested} requested, at least {min} needed")]
    TooFewIdentities {
        /// The identity count asked for.
        requested: usize,
        /// The smallest supported: 1.
        min: usize,
    },
    /// [`GeneratorConfig::identities`] is above [`MAX_IDENTITIES`].
    #[error("too many identities: {requested} requested, at most {max} supported")]
    TooManyIdentities {
        /// The identity count asked for.
        requested: usize,
        /// The largest supported, [`MAX_IDENTITIES`].
        max: usize,
    },
    /// The shape tensor (`#I · #E · 3 · #V`, with 10% allowance for the grid's rounding) would
    /// exceed [`MAX_SHAPE_FLOATS`].
    #[error("dataset too large: {floats} shape values (at most {max})")]
    TooLarge {
        /// Estimated number of f32 shape values.
        floats: u128,
        /// The largest supported, [`MAX_SHAPE_FLOATS`].
        max: usize,
    },
}

/// All expression names the generator knows, in tensor order: `"neutral"` first, then ARKit
/// blendshape names with the most important first (`jawOpen`, `mouthSmile_L`, …).
pub fn expression_names() -> &'static [&'static str] {
    expressions::EXPRESSIONS
}

/// Checks a configuration without generating anything.
pub fn validate_config(cfg: &GeneratorConfig) -> Result<(), GeneratorError> {
    let n_names = expression_names().len();
    if cfg.vertices < MIN_VERTICES {
        return Err(GeneratorError::TooFewVertices {
            requested: cfg.vertices,
            min: MIN_VERTICES,
        });
    }
    if cfg.vertices > MAX_VERTICES {
        return Err(GeneratorError::TooManyVertices {
            requested: cfg.vertices,
            max: MAX_VERTICES,
        });
    }
    if cfg.expressions < 2 {
        return Err(GeneratorError::TooFewExpressions {
            requested: cfg.expressions,
            min: 2,
        });
    }
    if cfg.expressions > n_names {
        return Err(GeneratorError::TooManyExpressions {
            requested: cfg.expressions,
            max: n_names,
        });
    }
    if cfg.identities < 1 {
        return Err(GeneratorError::TooFewIdentities {
            requested: cfg.identities,
            min: 1,
        });
    }
    if cfg.identities > MAX_IDENTITIES {
        return Err(GeneratorError::TooManyIdentities {
            requested: cfg.identities,
            max: MAX_IDENTITIES,
        });
    }
    // The grid may round the vertex count up a little: allow for it.
    let floats = cfg.identities as u128 * cfg.expressions as u128 * 3 * (cfg.vertices as u128 * 11 / 10);
    if floats > MAX_SHAPE_FLOATS as u128 {
        return Err(GeneratorError::TooLarge {
            floats,
            max: MAX_SHAPE_FLOATS,
        });
    }
    Ok(())
}

/// The RNG of identity `index` for `seed`: independent of thread count and of the other
/// configuration fields, so identity `i` is the same face in every dataset with this seed.
fn identity_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let s = noise::mix64(noise::mix64(seed) ^ noise::mix64(0xFACE_0000_0000_0000 ^ index as u64));
    ChaCha8Rng::seed_from_u64(s)
}

/// Generates the dataset for `cfg`.
///
/// Shapes are `#identities × #expressions × #V × 3` f32 millimetres (see [`Dataset::shape`]);
/// the template holds the mean identity's neutral face with the shared quad topology and UVs.
/// Identities are generated in parallel (rayon); the result does not depend on the thread count.
pub fn generate(cfg: &GeneratorConfig) -> Result<Dataset, GeneratorError> {
    validate_config(cfg)?;
    let grid = Grid::new(cfg.vertices);
    let nv = grid.n_vertices();
    let n_styles = expression_names().len();
    let names: Vec<&str> = expression_names()[..cfg.expressions].to_vec();

    // Template: the mean identity.
    let mean = Identity::mean(n_styles);
    let tface = Face::new(&mean, &grid);
    let tq: Vec<[f64; 2]> = (0..nv).map(|v| tface.canonical(v)).collect();
    let tpoints: Vec<[f64; 3]> = tq.iter().map(|&q| tface.point(q, tface.hard(q) + tface.soft(q))).collect();
    let landmarks = landmarks(&grid, &tface, &tq, &tpoints);
    let eval_vertices: Vec<u32> = (0..nv as u32).filter(|&v| in_face_region(tq[v as usize])).collect();
    let template = grid.mesh(tpoints);

    let per_identity = cfg.expressions * 3 * nv;
    let mut shapes = vec![0.0f32; cfg.identities * per_identity];
    shapes.par_chunks_mut(per_identity).enumerate().for_each(|(i, out)| {
        let mut rng = identity_rng(cfg.seed, i);
        let id = Identity::sample(&mut rng, n_styles);
        pose_identity(&grid, &id, &names, out);
    });

    Ok(Dataset {
        root: None,
        units: Units::Mm,
        template,
        identities: (0..cfg.identities).map(|i| format!("id{i:03}")).collect(),
        expressions: names.iter().map(|s| s.to_string()).collect(),
        neutral: 0,
        shapes,
        landmarks,
        patches: None,
        markers: None,
        eval_vertices: Some(eval_vertices),
    })
}

/// Writes all expressions of one identity into `out` (`#E · 3 · #V` floats).
fn pose_identity(grid: &Grid, id: &Identity, names: &[&str], out: &mut [f32]) {
    let nv = grid.n_vertices();
    let face = Face::new(id, grid);
    let q: Vec<[f64; 2]> = (0..nv).map(|v| face.canonical(v)).collect();
    let soft: Vec<f64> = q.iter().map(|&q| face.soft(q) + face.skin(q)).collect();
    let neutral: Vec<[f64; 3]> = (0..nv).map(|v| face.point(q[v], face.hard(q[v]) + soft[v])).collect();
    for (e, name) in names.iter().enumerate() {
        let dst = &mut out[e * 3 * nv..(e + 1) * 3 * nv];
        let def = expressions::build(name, &face, &id.styles[e]);
        for v in 0..nv {
            let p = if e != 0 && def.affects(q[v]) {
                def.apply(&face, q[v], soft[v])
            } else {
                neutral[v]
            };
            dst[3 * v] = p[0] as f32;
            dst[3 * v + 1] = p[1] as f32;
            dst[3 * v + 2] = p[2] as f32;
        }
    }
}

/// The face region errors are measured on: everything but the border band (top of the
/// forehead, the sides in front of the ears, the neck).
fn in_face_region(q: [f64; 2]) -> bool {
    let x = q[0] / 118.0;
    let y = if q[1] >= 0.0 { q[1] / 86.0 } else { q[1] / 96.0 };
    x.powi(4) + y.powi(4) <= 1.0
}

/// Named template vertices.
fn landmarks(grid: &Grid, f: &Face, q: &[[f64; 2]], p: &[[f64; 3]]) -> BTreeMap<String, u32> {
    let nearest = |target: [f64; 2]| -> u32 {
        let mut best = (f64::INFINITY, 0u32);
        for (v, qv) in q.iter().enumerate() {
            let d = (qv[0] - target[0]).powi(2) + (qv[1] - target[1]).powi(2);
            if d < best.0 {
                best = (d, v as u32);
            }
        }
        best.1
    };
    let mut lm = BTreeMap::new();
    let c = (grid.nu - 1) / 2;
    let m0 = f.mouth_line(0.0);
    let mouth = grid.mouth;
    // Nose tip: the most forward midline vertex of the nose.
    let tip = (0..grid.nv)
        .map(|j| grid.vertex(c, j))
        .filter(|&v| (q[v as usize][1] - NOSE_TIP_T).abs() < 12.0)
        .max_by(|&a, &b| p[a as usize][2].partial_cmp(&p[b as usize][2]).unwrap())
        .unwrap_or_else(|| nearest([0.0, NOSE_TIP_T]));
    lm.insert("noseTip".to_string(), tip);
    lm.insert("nasion".to_string(), nearest([0.0, NASION_T]));
    lm.insert("subnasale".to_string(), nearest([0.0, SUBNASALE_T]));
    lm.insert("glabella".to_string(), nearest([0.0, 41.0]));
    lm.insert("foreheadCenter".to_string(), nearest(FOREHEAD));
    lm.insert("chin".to_string(), nearest([0.0, CHIN_T]));
    lm.insert("menton".to_string(), nearest([0.0, MENTON_T]));
    lm.insert("upperLipCenter".to_string(), nearest([0.0, m0 + 3.0]));
    lm.insert("lowerLipCenter".to_string(), nearest([0.0, m0 - 4.0]));
    lm.insert("stomionUpper".to_string(), grid.vertex(c, mouth.row + 1));
    lm.insert("stomionLower".to_string(), grid.vertex(c, mouth.row));
    for (k, suffix) in ["_L", "_R"].iter().enumerate() {
        let sg = SIDES[k];
        let mc = if k == 0 { mouth.i1 } else { mouth.i0 };
        lm.insert(format!("mouthCorner{suffix}"), grid.vertex(mc, mouth.row + 1));
        let eye = grid.eyes[k];
        let (inner, outer) = if k == 0 { (eye.i0, eye.i1) } else { (eye.i1, eye.i0) };
        lm.insert(format!("eyeInner{suffix}"), grid.vertex(inner, eye.row + 1));
        lm.insert(format!("eyeOuter{suffix}"), grid.vertex(outer, eye.row + 1));
        // Lid centres: the slit edge nodes nearest to the eye centre column.
        let col = (eye.i0..=eye.i1)
            .min_by(|&a, &b| {
                (grid.s[a] - sg * EYE_CENTRE[0])
                    .abs()
                    .partial_cmp(&(grid.s[b] - sg * EYE_CENTRE[0]).abs())
                    .unwrap()
            })
            .unwrap();
        lm.insert(format!("upperLid{suffix}"), grid.vertex(col, eye.row + 1));
        lm.insert(format!("lowerLid{suffix}"), grid.vertex(col, eye.row));
        lm.insert(format!("browInner{suffix}"), nearest([sg * BROW_IN[0], BROW_IN[1]]));
        lm.insert(format!("browOuter{suffix}"), nearest([sg * BROW_OUT[0], BROW_OUT[1]]));
        lm.insert(format!("cheek{suffix}"), nearest([sg * CHEEKBONE[0], CHEEKBONE[1]]));
        lm.insert(format!("alar{suffix}"), nearest([sg * (ALA[0] + 4.0), ALA[1]]));
        lm.insert(format!("jawAngle{suffix}"), nearest([sg * GONION[0], GONION[1]]));
    }
    lm
}
