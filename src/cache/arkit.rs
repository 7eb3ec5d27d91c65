//! ARKit shape names: maps a rig's expression names (ICT-FaceKit style, `eyeBlink_L`) to the 52
//! names of Apple ARKit's `ARFaceAnchor.BlendShapeLocation` (`eyeBlinkLeft`), so that a cache can
//! name (and, where ICT splits a shape, combine) its shapes the way ARKit-driven tools expect.
//!
//! The table is written by hand: it is Apple's fixed, documented list (developer.apple.com, ARKit ›
//! ARFaceAnchor › BlendShapeLocation, in the order of the documentation's topics: left eye, right
//! eye, mouth and jaw, eyebrows/cheeks/nose, tongue), and no crate provides it. The names are the
//! documented constant names, the ones face-capture tools and ARKit-ready rigs use.
//!
//! Rules, for each input name ([`to_arkit`]):
//!
//! * a name that already is an ARKit name maps to itself;
//! * `xxx_L` → `xxxLeft` and `xxx_R` → `xxxRight` when that ARKit name exists. Both ARKit and
//!   ICT-FaceKit name the side from the subject's point of view (ARKit: the `eyeBlinkRight`
//!   coefficient refers to the face's right eye), so `_L` is `Left`. ARKit's directional shapes
//!   `jawLeft`, `jawRight`, `mouthLeft`, `mouthRight` move the jaw or mouth *towards* a side; they
//!   are not the halves of a shape, so `jaw_L` or `mouth_R` is not mapped;
//! * ICT-FaceKit splits two of ARKit's bilateral shapes into a left and a right half:
//!   `browInnerUp_L` + `browInnerUp_R` → `browInnerUp` and `cheekPuff_L` + `cheekPuff_R` →
//!   `cheekPuff` (no other ICT name lacks a sided ARKit counterpart). The ARKit shape is the **sum**
//!   of the two halves' deltas, not their mean: each half acts on its own side of the face, so the
//!   sum is the motion of both sides at once (where the halves come from splitting one bilateral
//!   shape with complementary weights, the sum is that shape exactly). With only one half present
//!   the ARKit shape is that half alone, and a note says so;
//! * anything else (`neutral`, a procedural `browsUp`, `EyeBlinkLeft` in another case, …) is not
//!   mapped: it is reported, not guessed.
//!
//! ICT-FaceKit's 53 expressions give 51 of the 52 ARKit shapes; ARKit's `tongueOut` has no ICT
//! counterpart.

/// Apple ARKit's 52 blend-shape locations (`ARFaceAnchor.BlendShapeLocation`), in the order of
/// Apple's documentation.
pub const ARKIT_52: [&str; 52] = [
    // Left eye.
    "eyeBlinkLeft",
    "eyeLookDownLeft",
    "eyeLookInLeft",
    "eyeLookOutLeft",
    "eyeLookUpLeft",
    "eyeSquintLeft",
    "eyeWideLeft",
    // Right eye.
    "eyeBlinkRight",
    "eyeLookDownRight",
    "eyeLookInRight",
    "eyeLookOutRight",
    "eyeLookUpRight",
    "eyeSquintRight",
    "eyeWideRight",
    // Mouth and jaw.
    "jawForward",
    "jawLeft",
    "jawRight",
    "jawOpen",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthLeft",
    "mouthRight",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    // Eyebrows, cheeks and nose.
    "browDownLeft",
    "browDownRight",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "noseSneerLeft",
    "noseSneerRight",
    // Tongue.
    "tongueOut",
];

/// ARKit shapes that ICT-FaceKit splits into halves: (ARKit name, left half, right half).
const SPLIT: [(&str, &str, &str); 2] = [
    ("browInnerUp", "browInnerUp_L", "browInnerUp_R"),
    ("cheekPuff", "cheekPuff_L", "cheekPuff_R"),
];

/// ARKit shapes that move towards a side rather than being one side of a shape; the `_L` / `_R`
/// rule never produces them.
const DIRECTIONAL: [&str; 4] = ["jawLeft", "jawRight", "mouthLeft", "mouthRight"];

/// Which names a cache gives its shapes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum NameSet {
    /// The rig's own expression names (ICT-FaceKit style, `eyeBlink_L`), unchanged.
    #[default]
    Ict,
    /// Apple ARKit's names (`eyeBlinkLeft`), mapped by [`to_arkit`].
    Arkit,
}

impl NameSet {
    /// The accepted spellings, for messages.
    pub const ACCEPTED: &'static str = "ict, arkit";

    /// Parses `ict` or `arkit` (surrounding spaces and ASCII case ignored).
    pub fn parse(s: &str) -> Option<NameSet> {
        match s.trim().to_ascii_lowercase().as_str() {
            "ict" => Some(NameSet::Ict),
            "arkit" => Some(NameSet::Arkit),
            _ => None,
        }
    }

    /// The name [`NameSet::parse`] accepts: `ict` or `arkit`.
    pub fn name(self) -> &'static str {
        match self {
            NameSet::Ict => "ict",
            NameSet::Arkit => "arkit",
        }
    }
}

/// One ARKit shape of a rig.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ArkitShape {
    /// The ARKit name (an entry of [`ARKIT_52`]).
    pub name: &'static str,
    /// Indices into the input names whose deltas are summed to make the shape: one index, or the
    /// left then the right half of a split shape.
    pub sources: Vec<usize>,
}

/// Errors of [`to_arkit`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ArkitError {
    /// Two input names map to the same ARKit shape (and are not its two halves).
    #[error("expressions {first:?} and {second:?} both map to the ARKit shape {arkit}")]
    Duplicate {
        /// The ARKit name.
        arkit: &'static str,
        /// The earlier input name.
        first: String,
        /// The later input name.
        second: String,
    },
}

/// What an input name contributes to an ARKit shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    /// The whole shape.
    Whole,
    /// One half of a split shape: 0 left, 1 right.
    Half(usize),
}

/// Index of `name` in [`ARKIT_52`].
fn arkit_index(name: &str) -> Option<usize> {
    ARKIT_52.iter().position(|&a| a == name)
}

/// The ARKit shape (index into [`ARKIT_52`]) `name` contributes to, and how; `None` if it has none.
fn classify(name: &str) -> Option<(usize, Part)> {
    if let Some(a) = arkit_index(name) {
        return Some((a, Part::Whole));
    }
    for (arkit, left, right) in SPLIT {
        let a = arkit_index(arkit).expect("split shapes are ARKit names");
        if name == left {
            return Some((a, Part::Half(0)));
        }
        if name == right {
            return Some((a, Part::Half(1)));
        }
    }
    let (base, side) = if let Some(base) = name.strip_suffix("_L") {
        (base, "Left")
    } else if let Some(base) = name.strip_suffix("_R") {
        (base, "Right")
    } else {
        return None;
    };
    if base.is_empty() {
        return None;
    }
    let full = format!("{base}{side}");
    if DIRECTIONAL.contains(&full.as_str()) {
        return None;
    }
    arkit_index(&full).map(|a| (a, Part::Whole))
}

/// Maps a rig's expression names (ICT-FaceKit style) to ARKit shapes, by the rules of the module
/// documentation.
///
/// Returns the ARKit shapes that have a source, in [`ARKIT_52`] order, and the report: first the
/// input names that map to no ARKit shape (verbatim, in input order), then one note per split shape
/// made from one half only, in [`ARKIT_52`] order, worded `browInnerUp from browInnerUp_L only`.
///
/// # Errors
///
/// [`ArkitError::Duplicate`] when two names map to the same ARKit shape: the same name twice, or
/// e.g. `eyeBlink_L` and `eyeBlinkLeft`, or `browInnerUp` and `browInnerUp_L`.
pub fn to_arkit(names: &[String]) -> Result<(Vec<ArkitShape>, Vec<String>), ArkitError> {
    let mut whole: [Option<usize>; 52] = [None; 52];
    let mut halves: [[Option<usize>; 2]; 52] = [[None; 2]; 52];
    let mut report = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let Some((a, part)) = classify(name) else {
            report.push(name.clone());
            continue;
        };
        let earlier = match part {
            Part::Whole => [whole[a], halves[a][0], halves[a][1]].into_iter().flatten().min(),
            Part::Half(side) => whole[a].or(halves[a][side]),
        };
        if let Some(j) = earlier {
            return Err(ArkitError::Duplicate {
                arkit: ARKIT_52[a],
                first: names[j].clone(),
                second: name.clone(),
            });
        }
        match part {
            Part::Whole => whole[a] = Some(k),
            Part::Half(side) => halves[a][side] = Some(k),
        }
    }
    let mut shapes = Vec::new();
    for (a, &arkit) in ARKIT_52.iter().enumerate() {
        let sources: Vec<usize> = match whole[a] {
            Some(k) => vec![k],
            None => halves[a].iter().flatten().copied().collect(),
        };
        match sources.as_slice() {
            [] => continue,
            [k] if whole[a].is_none() => report.push(format!("{arkit} from {} only", names[*k])),
            _ => {}
        }
        shapes.push(ArkitShape { name: arkit, sources });
    }
    Ok((shapes, report))
}

/// `rig` with its shapes named (and where ICT splits a shape, combined) as ARKit's: each ARKit
/// shape is the neutral plus the sum of its sources' deltas, in [`ARKIT_52`] order; shapes with
/// no ARKit name keep theirs and follow. Their solver diagnostics and fold-guard counts are
/// summed; the expected errors of one-to-one shapes are renamed, those of combined ones dropped
/// (training measured the halves, not their sum). Returns the rig and the notes of
/// [`to_arkit`] (unmapped names, one-half shapes).
pub fn arkit_rig(rig: &crate::synth::rig::Rig) -> Result<(crate::synth::rig::Rig, Vec<String>), ArkitError> {
    use crate::synth::rig::RigShape;
    let names: Vec<String> = rig.shapes.iter().map(|s| s.name.clone()).collect();
    let (shapes, notes) = to_arkit(&names)?;
    let neutral = &rig.neutral.points;
    let mut used = vec![false; names.len()];
    let mut out: Vec<RigShape> = Vec::with_capacity(rig.shapes.len());
    let mut quality = rig.quality.clone();
    quality.expected_error.clear();
    for a in &shapes {
        let first = &rig.shapes[a.sources[0]];
        let mut points = first.points.clone();
        let mut shape = RigShape {
            name: a.name.to_string(),
            points: Vec::new(),
            solves: first.solves.clone(),
            fold_guard_triangles: first.fold_guard_triangles,
        };
        for &k in &a.sources[1..] {
            let other = &rig.shapes[k];
            for ((p, q), n) in points.iter_mut().zip(&other.points).zip(neutral) {
                for c in 0..3 {
                    p[c] += q[c] - n[c];
                }
            }
            shape.solves.extend(other.solves.iter().cloned());
            shape.fold_guard_triangles += other.fold_guard_triangles;
        }
        shape.points = points;
        if a.sources.len() == 1 {
            if let Some(e) = rig.quality.expected_error.get(&names[a.sources[0]]) {
                quality.expected_error.insert(a.name.to_string(), *e);
            }
        }
        for &k in &a.sources {
            used[k] = true;
        }
        out.push(shape);
    }
    for (k, s) in rig.shapes.iter().enumerate() {
        if !used[k] {
            if let Some(e) = rig.quality.expected_error.get(&s.name) {
                quality.expected_error.insert(s.name.clone(), *e);
            }
            out.push(s.clone());
        }
    }
    let mut renamed = rig.clone();
    renamed.shapes = out;
    renamed.quality = quality;
    Ok((renamed, notes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{BTreeMap, HashSet};

    /// ICT-FaceKit's `meta.json` `expression_names`, in its order.
    const ICT_53: [&str; 53] = [
        "browDown_L",
        "browDown_R",
        "browInnerUp_L",
        "browInnerUp_R",
        "browOuterUp_L",
        "browOuterUp_R",
        "cheekPuff_L",
        "cheekPuff_R",
        "cheekSquint_L",
        "cheekSquint_R",
        "eyeBlink_L",
        "eyeBlink_R",
        "eyeLookDown_L",
        "eyeLookDown_R",
        "eyeLookIn_L",
        "eyeLookIn_R",
        "eyeLookOut_L",
        "eyeLookOut_R",
        "eyeLookUp_L",
        "eyeLookUp_R",
        "eyeSquint_L",
        "eyeSquint_R",
        "eyeWide_L",
        "eyeWide_R",
        "jawForward",
        "jawLeft",
        "jawOpen",
        "jawRight",
        "mouthClose",
        "mouthDimple_L",
        "mouthDimple_R",
        "mouthFrown_L",
        "mouthFrown_R",
        "mouthFunnel",
        "mouthLeft",
        "mouthLowerDown_L",
        "mouthLowerDown_R",
        "mouthPress_L",
        "mouthPress_R",
        "mouthPucker",
        "mouthRight",
        "mouthRollLower",
        "mouthRollUpper",
        "mouthShrugLower",
        "mouthShrugUpper",
        "mouthSmile_L",
        "mouthSmile_R",
        "mouthStretch_L",
        "mouthStretch_R",
        "mouthUpperUp_L",
        "mouthUpperUp_R",
        "noseSneer_L",
        "noseSneer_R",
    ];

    /// The expected ARKit name of every ICT name.
    const EXPECTED: [(&str, &str); 53] = [
        ("browDown_L", "browDownLeft"),
        ("browDown_R", "browDownRight"),
        ("browInnerUp_L", "browInnerUp"),
        ("browInnerUp_R", "browInnerUp"),
        ("browOuterUp_L", "browOuterUpLeft"),
        ("browOuterUp_R", "browOuterUpRight"),
        ("cheekPuff_L", "cheekPuff"),
        ("cheekPuff_R", "cheekPuff"),
        ("cheekSquint_L", "cheekSquintLeft"),
        ("cheekSquint_R", "cheekSquintRight"),
        ("eyeBlink_L", "eyeBlinkLeft"),
        ("eyeBlink_R", "eyeBlinkRight"),
        ("eyeLookDown_L", "eyeLookDownLeft"),
        ("eyeLookDown_R", "eyeLookDownRight"),
        ("eyeLookIn_L", "eyeLookInLeft"),
        ("eyeLookIn_R", "eyeLookInRight"),
        ("eyeLookOut_L", "eyeLookOutLeft"),
        ("eyeLookOut_R", "eyeLookOutRight"),
        ("eyeLookUp_L", "eyeLookUpLeft"),
        ("eyeLookUp_R", "eyeLookUpRight"),
        ("eyeSquint_L", "eyeSquintLeft"),
        ("eyeSquint_R", "eyeSquintRight"),
        ("eyeWide_L", "eyeWideLeft"),
        ("eyeWide_R", "eyeWideRight"),
        ("jawForward", "jawForward"),
        ("jawLeft", "jawLeft"),
        ("jawOpen", "jawOpen"),
        ("jawRight", "jawRight"),
        ("mouthClose", "mouthClose"),
        ("mouthDimple_L", "mouthDimpleLeft"),
        ("mouthDimple_R", "mouthDimpleRight"),
        ("mouthFrown_L", "mouthFrownLeft"),
        ("mouthFrown_R", "mouthFrownRight"),
        ("mouthFunnel", "mouthFunnel"),
        ("mouthLeft", "mouthLeft"),
        ("mouthLowerDown_L", "mouthLowerDownLeft"),
        ("mouthLowerDown_R", "mouthLowerDownRight"),
        ("mouthPress_L", "mouthPressLeft"),
        ("mouthPress_R", "mouthPressRight"),
        ("mouthPucker", "mouthPucker"),
        ("mouthRight", "mouthRight"),
        ("mouthRollLower", "mouthRollLower"),
        ("mouthRollUpper", "mouthRollUpper"),
        ("mouthShrugLower", "mouthShrugLower"),
        ("mouthShrugUpper", "mouthShrugUpper"),
        ("mouthSmile_L", "mouthSmileLeft"),
        ("mouthSmile_R", "mouthSmileRight"),
        ("mouthStretch_L", "mouthStretchLeft"),
        ("mouthStretch_R", "mouthStretchRight"),
        ("mouthUpperUp_L", "mouthUpperUpLeft"),
        ("mouthUpperUp_R", "mouthUpperUpRight"),
        ("noseSneer_L", "noseSneerLeft"),
        ("noseSneer_R", "noseSneerRight"),
    ];

    fn strings(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    /// ARKit name → the input names summed into it.
    fn by_arkit(names: &[String], shapes: &[ArkitShape]) -> BTreeMap<&'static str, Vec<String>> {
        shapes
            .iter()
            .map(|s| (s.name, s.sources.iter().map(|&k| names[k].clone()).collect::<Vec<_>>()))
            .collect()
    }

    #[test]
    fn arkit_52_has_52_unique_names() {
        let unique: HashSet<&str> = ARKIT_52.iter().copied().collect();
        assert_eq!(unique.len(), 52);
        for name in ARKIT_52 {
            assert!(name.starts_with(|c: char| c.is_ascii_lowercase()), "{name}");
            assert!(name.chars().all(|c| c.is_ascii_alphabetic()), "{name}");
        }
        for name in [
            "mouthRollLower",
            "mouthShrugUpper",
            "noseSneerLeft",
            "cheekSquintLeft",
            "eyeLookInLeft",
            "tongueOut",
        ] {
            assert!(ARKIT_52.contains(&name), "{name}");
        }
        for (arkit, _, _) in SPLIT {
            assert!(ARKIT_52.contains(&arkit));
        }
        for arkit in DIRECTIONAL {
            assert!(ARKIT_52.contains(&arkit));
        }
    }

    #[test]
    fn every_ict_name_maps_as_expected() {
        let unique: HashSet<&str> = ICT_53.iter().copied().collect();
        assert_eq!(unique.len(), 53);
        assert_eq!(ICT_53.to_vec(), EXPECTED.iter().map(|&(ict, _)| ict).collect::<Vec<_>>());
        let names = strings(&ICT_53);
        let (shapes, report) = to_arkit(&names).unwrap();
        assert!(report.is_empty(), "{report:?}");
        assert_eq!(shapes.len(), 51);
        // In ARKIT_52 order, each ARKit shape once.
        let order: Vec<usize> = shapes.iter().map(|s| arkit_index(s.name).unwrap()).collect();
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{order:?}");
        let missing: Vec<&str> = ARKIT_52.iter().copied().filter(|a| !shapes.iter().any(|s| s.name == *a)).collect();
        assert_eq!(missing, ["tongueOut"]);
        // Exactly the expected table: split pairs summed (left, right), everything else 1:1.
        let mut want: BTreeMap<&str, Vec<String>> = BTreeMap::new();
        for (ict, arkit) in EXPECTED {
            want.entry(arkit).or_default().push(ict.to_string());
        }
        assert_eq!(by_arkit(&names, &shapes), want);
        let combined: Vec<(&str, Vec<String>)> = by_arkit(&names, &shapes)
            .into_iter()
            .filter(|(_, sources)| sources.len() > 1)
            .collect();
        assert_eq!(
            combined,
            [
                ("browInnerUp", strings(&["browInnerUp_L", "browInnerUp_R"])),
                ("cheekPuff", strings(&["cheekPuff_L", "cheekPuff_R"])),
            ]
        );
    }

    #[test]
    fn input_order_does_not_change_the_mapping() {
        let forward = strings(&ICT_53);
        let mut backward = forward.clone();
        backward.reverse();
        let (a, _) = to_arkit(&forward).unwrap();
        let (b, _) = to_arkit(&backward).unwrap();
        assert_eq!(
            a.iter().map(|s| s.name).collect::<Vec<_>>(),
            b.iter().map(|s| s.name).collect::<Vec<_>>()
        );
        assert_eq!(by_arkit(&forward, &a), by_arkit(&backward, &b));
        // Sources index the input: the halves are listed left, then right, whatever the input order.
        let brow = b.iter().find(|s| s.name == "browInnerUp").unwrap();
        assert_eq!(brow.sources, [53 - 1 - 2, 53 - 1 - 3]);
    }

    #[test]
    fn arkit_names_map_to_themselves() {
        let names = strings(&ARKIT_52);
        let (shapes, report) = to_arkit(&names).unwrap();
        assert!(report.is_empty());
        assert_eq!(shapes.len(), 52);
        for (k, shape) in shapes.iter().enumerate() {
            assert_eq!(shape.name, ARKIT_52[k]);
            assert_eq!(shape.sources, [k]);
        }
    }

    #[test]
    fn procedural_names_map() {
        // The procedural generator's bilateral shapes already carry their ARKit names.
        let names = strings(&["neutral", "jawOpen", "browInnerUp", "cheekPuff", "eyeBlink_R", "mouthLeft"]);
        let (shapes, report) = to_arkit(&names).unwrap();
        assert_eq!(report, ["neutral"]);
        let got: Vec<(&str, Vec<usize>)> = shapes.into_iter().map(|s| (s.name, s.sources)).collect();
        assert_eq!(
            got,
            [
                ("eyeBlinkRight", vec![4]),
                ("jawOpen", vec![1]),
                ("mouthLeft", vec![5]),
                ("browInnerUp", vec![2]),
                ("cheekPuff", vec![3]),
            ]
        );
    }

    #[test]
    fn unknown_names_are_reported() {
        let names = strings(&[
            "browsUp",
            "jawOpen",
            "jaw_L",
            "mouth_R",
            "EyeBlinkLeft",
            "tongueOut_L",
            "_L",
            "eyeBlink_l",
            "",
        ]);
        let (shapes, report) = to_arkit(&names).unwrap();
        assert_eq!(
            shapes,
            [ArkitShape {
                name: "jawOpen",
                sources: vec![1]
            }]
        );
        assert_eq!(
            report,
            ["browsUp", "jaw_L", "mouth_R", "EyeBlinkLeft", "tongueOut_L", "_L", "eyeBlink_l", ""]
        );
        let (shapes, report) = to_arkit(&[]).unwrap();
        assert!(shapes.is_empty() && report.is_empty());
    }

    #[test]
    fn one_half_is_used_and_noted() {
        let names = strings(&["cheekPuff_R", "foo", "browInnerUp_L"]);
        let (shapes, report) = to_arkit(&names).unwrap();
        assert_eq!(
            shapes,
            [
                ArkitShape {
                    name: "browInnerUp",
                    sources: vec![2]
                },
                ArkitShape {
                    name: "cheekPuff",
                    sources: vec![0]
                }
            ]
        );
        assert_eq!(
            report,
            ["foo", "browInnerUp from browInnerUp_L only", "cheekPuff from cheekPuff_R only"]
        );
    }

    #[test]
    fn duplicates_are_errors() {
        let dup = |arkit: &'static str, first: &str, second: &str| ArkitError::Duplicate {
            arkit,
            first: first.to_string(),
            second: second.to_string(),
        };
        let cases: [(&[&str], ArkitError); 6] = [
            (
                &["eyeBlink_L", "jawOpen", "eyeBlinkLeft"],
                dup("eyeBlinkLeft", "eyeBlink_L", "eyeBlinkLeft"),
            ),
            (&["jawOpen", "jawOpen"], dup("jawOpen", "jawOpen", "jawOpen")),
            (
                &["browInnerUp", "browInnerUp_R"],
                dup("browInnerUp", "browInnerUp", "browInnerUp_R"),
            ),
            (
                &["cheekPuff_R", "cheekPuff_L", "cheekPuff"],
                dup("cheekPuff", "cheekPuff_R", "cheekPuff"),
            ),
            (&["cheekPuff_L", "cheekPuff_L"], dup("cheekPuff", "cheekPuff_L", "cheekPuff_L")),
            (
                &["mouthSmileRight", "mouthSmile_R"],
                dup("mouthSmileRight", "mouthSmileRight", "mouthSmile_R"),
            ),
        ];
        for (names, want) in cases {
            assert_eq!(to_arkit(&strings(names)), Err(want), "{names:?}");
        }
        let err = to_arkit(&strings(&["eyeWide_L", "eyeWideLeft"])).unwrap_err();
        assert_eq!(
            err.to_string(),
            "expressions \"eyeWide_L\" and \"eyeWideLeft\" both map to the ARKit shape eyeWideLeft"
        );
    }

    #[test]
    fn name_sets_parse() {
        for set in [NameSet::Ict, NameSet::Arkit] {
            assert_eq!(NameSet::parse(set.name()), Some(set));
            assert!(NameSet::ACCEPTED.split(", ").any(|s| s == set.name()));
        }
        assert_eq!(NameSet::ACCEPTED.split(", ").count(), 2);
        assert_eq!(NameSet::parse(" ARKit "), Some(NameSet::Arkit));
        assert_eq!(NameSet::parse("apple"), None);
        assert_eq!(NameSet::default(), NameSet::Ict);
    }
}
