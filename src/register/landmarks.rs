//! The landmarks sidecar of a scan: `<scan file name>.landmarks.json` beside the scan
//! (`anna.obj` → `anna.obj.landmarks.json`), format `rigsynth.landmarks/1`
//! (schema `schemas/landmarks.schema.json`):
//!
//! ```json
//! {"format": "rigsynth.landmarks/1", "units": "mm", "points": {"noseTip": [0.0, -8.0, 31.0]}}
//! ```
//!
//! Names are the model's template landmarks (`Model::info.landmarks`, from the dataset's
//! `landmarks`); points are in the scan's coordinate frame, in `units` (mm, cm or m). At least
//! [`MIN_LANDMARKS`] are needed. Every error names the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::dataset::Units;
use crate::model::Model;

/// The format tag of a landmarks sidecar.
pub const LANDMARKS_FORMAT: &str = "rigsynth.landmarks/1";

/// Fewest landmarks a sidecar may hold: a similarity needs 3 non-collinear points; 5 leave room
/// to detect one that contradicts the others.
pub const MIN_LANDMARKS: usize = 5;

/// Named points on a scan, in the scan's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Landmarks {
    /// Where they were read from (for error messages), if from a file.
    pub file: Option<PathBuf>,
    /// Units of `points`.
    pub units: Units,
    /// Landmark name → position (`units`, scan frame).
    pub points: BTreeMap<String, [f64; 3]>,
}

/// What is wrong with a landmarks sidecar. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum LandmarkError {
    /// The sidecar could not be read (missing, unreadable, too large or not UTF-8).
    #[error("{file}: cannot read the landmarks: {source}")]
    Io {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The sidecar path is a symbolic link, a folder or a device rather than a regular file.
    #[error("{file}: a landmarks sidecar must be a regular file beside the scan (not a link, folder or device)")]
    NotRegular {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
    },
    /// The text is not the sidecar's JSON: syntax, unknown fields, a point without exactly 3
    /// numeric coordinates.
    #[error("{file}: not a landmarks file: {detail}")]
    Parse {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// What is wrong, human-readable (the JSON parser's message or the bad landmark).
        detail: String,
    },
    /// The `format` tag is not [`LANDMARKS_FORMAT`].
    #[error("{file}: format is {found:?}, expected \"{LANDMARKS_FORMAT}\"")]
    Format {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// The `format` tag the file has.
        found: String,
    },
    /// The `units` are none of `mm`, `cm`, `m`.
    #[error("{file}: unknown units {found:?} (use mm, cm or m)")]
    Units {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// The `units` string the file has.
        found: String,
    },
    /// A landmark has a NaN or infinite coordinate (or a JSON `null`).
    #[error("{file}: landmark {name:?} has a NaN or infinite coordinate")]
    NonFinite {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// Name of the landmark.
        name: String,
    },
    /// A landmark name is not among the model's template landmarks (or its vertex is not in the
    /// template).
    #[error("{file}: unknown landmark {name:?}: the model's landmarks are {known}")]
    Unknown {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// The unknown name.
        name: String,
        /// The model's landmark names, comma-separated.
        known: String,
    },
    /// Fewer than [`MIN_LANDMARKS`] landmarks in the file (or usable on the model).
    #[error("{file}: {got} landmarks, at least {MIN_LANDMARKS} needed")]
    TooFew {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// How many there are.
        got: usize,
    },
    /// The model itself has fewer than [`MIN_LANDMARKS`] template landmarks, so no sidecar can be
    /// used with it.
    #[error("{file}: the model has only {got} landmarks, at least {MIN_LANDMARKS} are needed to register with landmarks")]
    ModelTooFew {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
        /// How many template landmarks the model has.
        got: usize,
    },
    /// The landmark points are (nearly) collinear: the second principal extent below 1% of the
    /// first, so they fix no rotation.
    #[error("{file}: the landmarks are (nearly) collinear; they cannot fix a rotation")]
    Collinear {
        /// Path of the sidecar (`<landmarks>` for landmarks not read from a file).
        file: PathBuf,
    },
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRepr {
    format: String,
    units: String,
    points: BTreeMap<String, Vec<serde_json::Value>>,
}

/// The sidecar path of `scan`: `<scan file name>.landmarks.json` in the scan's folder. It never
/// leaves that folder (only the file name is extended).
pub fn sidecar_path(scan: &Path) -> PathBuf {
    crate::sidecar::sidecar_path(scan, "landmarks")
}

impl Landmarks {
    fn file_name(&self) -> PathBuf {
        self.file.clone().unwrap_or_else(|| PathBuf::from("<landmarks>"))
    }

    /// Positions converted to `units`.
    pub fn points_in(&self, units: Units) -> BTreeMap<String, [f64; 3]> {
        let f = self.units.to_mm() / units.to_mm();
        self.points.iter().map(|(k, p)| (k.clone(), p.map(|c| c * f))).collect()
    }

    /// Checks the landmarks against `model`: every name a template landmark, at least
    /// [`MIN_LANDMARKS`], finite, not collinear. Returns `(template vertex, point in units)` pairs
    /// in name order.
    pub fn resolve(&self, model: &Model, units: Units) -> Result<Vec<(String, u32, [f64; 3])>, LandmarkError> {
        let file = self.file_name();
        if model.info.landmarks.len() < MIN_LANDMARKS {
            return Err(LandmarkError::ModelTooFew {
                file,
                got: model.info.landmarks.len(),
            });
        }
        let mut out = Vec::new();
        for (name, p) in self.points_in(units) {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(LandmarkError::NonFinite { file, name });
            }
            let Some(&v) = model.info.landmarks.get(&name) else {
                let known = model.info.landmarks.keys().cloned().collect::<Vec<_>>().join(", ");
                return Err(LandmarkError::Unknown { file, name, known });
            };
            if v as usize >= model.n_vertices() {
                let known = model.info.landmarks.keys().cloned().collect::<Vec<_>>().join(", ");
                return Err(LandmarkError::Unknown { file, name, known });
            }
            out.push((name, v, p));
        }
        if out.len() < MIN_LANDMARKS {
            return Err(LandmarkError::TooFew { file, got: out.len() });
        }
        if collinear(&out.iter().map(|x| x.2).collect::<Vec<_>>()) {
            return Err(LandmarkError::Collinear { file });
        }
        Ok(out)
    }

    /// The sidecar as JSON text.
    pub fn to_json(&self) -> String {
        let points: serde_json::Map<String, serde_json::Value> =
            self.points.iter().map(|(k, p)| (k.clone(), serde_json::json!(p))).collect();
        let v = serde_json::json!({"format": LANDMARKS_FORMAT, "units": self.units.as_str(), "points": points});
        serde_json::to_string_pretty(&v).unwrap_or_default()
    }
}

/// True when the points span (almost) no area: the second principal extent is below 1% of
/// the first.
fn collinear(points: &[[f64; 3]]) -> bool {
    let n = points.len() as f64;
    let mut c = [0.0; 3];
    for p in points {
        for k in 0..3 {
            c[k] += p[k] / n;
        }
    }
    let mut cov = faer::Mat::<f64>::zeros(3, 3);
    for p in points {
        for i in 0..3 {
            for j in 0..3 {
                cov[(i, j)] += (p[i] - c[i]) * (p[j] - c[j]);
            }
        }
    }
    match cov.self_adjoint_eigen(faer::Side::Lower) {
        Ok(evd) => {
            // Ascending eigenvalues: the largest two are the principal extents².
            let s = evd.S().column_vector();
            let (l1, l2) = (s[2].max(0.0), s[1].max(0.0));
            l1 <= 0.0 || l2 < 1e-4 * l1
        }
        Err(_) => true,
    }
}

/// Parses sidecar text; `file` is only used in errors.
pub fn parse_landmarks(text: &str, file: &Path) -> Result<Landmarks, LandmarkError> {
    let f = || file.to_path_buf();
    let repr: FileRepr = serde_json::from_str(text).map_err(|e| LandmarkError::Parse {
        file: f(),
        detail: e.to_string(),
    })?;
    if repr.format != LANDMARKS_FORMAT {
        return Err(LandmarkError::Format {
            file: f(),
            found: repr.format,
        });
    }
    let units = Units::parse(&repr.units).ok_or_else(|| LandmarkError::Units {
        file: f(),
        found: repr.units.clone(),
    })?;
    let mut points = BTreeMap::new();
    for (name, xyz) in repr.points {
        if xyz.len() != 3 {
            return Err(LandmarkError::Parse {
                file: f(),
                detail: format!("landmark {name:?} has {} coordinates, expected 3", xyz.len()),
            });
        }
        let mut p = [0.0; 3];
        for (k, c) in xyz.iter().enumerate() {
            // JSON has no NaN; accept the strings "NaN"/"inf" some writers emit, to report them.
            p[k] = match c {
                serde_json::Value::Number(x) => x.as_f64().unwrap_or(f64::NAN),
                serde_json::Value::String(s) => s.trim().parse::<f64>().map_err(|_| LandmarkError::Parse {
                    file: f(),
                    detail: format!("landmark {name:?}: coordinate {s:?} is not a number"),
                })?,
                serde_json::Value::Null => f64::NAN,
                other => {
                    return Err(LandmarkError::Parse {
                        file: f(),
                        detail: format!("landmark {name:?}: coordinate {other} is not a number"),
                    })
                }
            };
        }
        if !p.iter().all(|c| c.is_finite()) {
            return Err(LandmarkError::NonFinite { file: f(), name });
        }
        points.insert(name, p);
    }
    if points.len() < MIN_LANDMARKS {
        return Err(LandmarkError::TooFew {
            file: f(),
            got: points.len(),
        });
    }
    Ok(Landmarks {
        file: Some(file.to_path_buf()),
        units,
        points,
    })
}

/// Reads a sidecar.
pub fn read_landmarks(path: &Path) -> Result<Landmarks, LandmarkError> {
    let text = crate::confine::read_text(path, crate::confine::MAX_SMALL_BYTES).map_err(|source| LandmarkError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    parse_landmarks(&text, path)
}

/// Writes a sidecar atomically.
pub fn write_landmarks(path: &Path, lm: &Landmarks) -> std::io::Result<()> {
    crate::atomic::write_file(path, lm.to_json().as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(points: &str) -> String {
        format!(r#"{{"format": "rigsynth.landmarks/1", "units": "cm", "points": {{{points}}}}}"#)
    }

    #[test]
    fn parses_and_converts_units() {
        let t = text(r#""a": [1, 2, 3], "b": [0, 0, 1], "c": [1, 0, 0], "d": [0, 1, 0], "e": [2, 2, 2]"#);
        let lm = parse_landmarks(&t, Path::new("x.json")).unwrap();
        assert_eq!(lm.units, Units::Cm);
        assert_eq!(lm.points_in(Units::Mm)["a"], [10.0, 20.0, 30.0]);
        let back = parse_landmarks(&lm.to_json(), Path::new("y.json")).unwrap();
        assert_eq!(back.points, lm.points);
    }

    #[test]
    fn bad_files_name_the_file_and_the_problem() {
        let few = parse_landmarks(&text(r#""a": [1, 2, 3]"#), Path::new("few.json")).unwrap_err();
        assert!(
            matches!(few, LandmarkError::TooFew { got: 1, .. }) && few.to_string().contains("few.json"),
            "{few}"
        );
        let nan = parse_landmarks(
            &text(r#""a": ["NaN", 2, 3], "b": [0, 0, 1], "c": [1, 0, 0], "d": [0, 1, 0], "e": [2, 2, 2]"#),
            Path::new("n.json"),
        )
        .unwrap_err();
        assert!(matches!(nan, LandmarkError::NonFinite { ref name, .. } if name == "a"), "{nan}");
        let fmt = parse_landmarks(r#"{"format": "x", "units": "mm", "points": {}}"#, Path::new("f.json")).unwrap_err();
        assert!(matches!(fmt, LandmarkError::Format { .. }));
        let units = parse_landmarks(
            r#"{"format": "rigsynth.landmarks/1", "units": "inch", "points": {}}"#,
            Path::new("u.json"),
        )
        .unwrap_err();
        assert!(matches!(units, LandmarkError::Units { .. }));
        let two = parse_landmarks(&text(r#""a": [1, 2]"#), Path::new("t.json")).unwrap_err();
        assert!(matches!(two, LandmarkError::Parse { .. }));
        assert!(matches!(
            parse_landmarks("{", Path::new("j.json")),
            Err(LandmarkError::Parse { .. })
        ));
    }

    #[test]
    fn sidecar_stays_beside_the_scan() {
        assert_eq!(
            sidecar_path(Path::new("/a/b/anna.obj")),
            PathBuf::from("/a/b/anna.obj.landmarks.json")
        );
        assert_eq!(sidecar_path(Path::new("anna.ply")), PathBuf::from("anna.ply.landmarks.json"));
    }

    #[test]
    fn collinear_points_are_detected() {
        let line: Vec<[f64; 3]> = (0..6).map(|i| [i as f64, 2.0 * i as f64, 0.0]).collect();
        assert!(collinear(&line));
        let plane: Vec<[f64; 3]> = (0..6).map(|i| [i as f64, (i * i) as f64, 0.0]).collect();
        assert!(!collinear(&plane));
    }
}
