//! `rigsynth.take/1` JSON takes: the simple form for keyed or generated weights.
//!
//! ```json
//! {"format": "rigsynth.take/1", "fps": 30,
//!  "shapes": ["jawOpen", "eyeBlinkLeft"],
//!  "frames": [{"time": 0.0, "weights": [0.0, 0.0]},
//!             {"time": 0.5, "weights": [1.0, 0.2]}]}
//! ```
//!
//! `fps` (positive) sets the USD time codes (`time · fps`); a frame without `time` is at
//! `index / fps`. Times are seconds, must be ≥ 0 and strictly increasing; they are shifted so
//! that the first frame is at 0. Every frame has one finite weight per shape. Unknown keys are
//! allowed (for later versions). Schema: `schemas/take.schema.json`.

use std::path::Path;

use super::{Take, TakeError};

/// The `format` tag.
pub const TAKE_FORMAT: &str = "rigsynth.take/1";

/// A JSON take as written.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
pub struct TakeFile {
    /// Always `rigsynth.take/1`.
    pub format: String,
    /// Frames per second (positive): USD time codes are `time · fps`.
    pub fps: f64,
    /// The shape names, one per weight.
    pub shapes: Vec<String>,
    /// The frames, in time order.
    pub frames: Vec<TakeFrame>,
}

/// One frame of a JSON take.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
pub struct TakeFrame {
    /// Seconds; absent: `index / fps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f64>,
    /// One weight per shape.
    pub weights: Vec<f32>,
}

/// Parses a JSON take (`text`, read from `file`).
pub fn parse_json_take(text: &str, file: &Path) -> Result<Take, TakeError> {
    let t: TakeFile = serde_json::from_str(text)
        .map_err(|e| TakeError::invalid(file, Some(e.line() as u64), format!("not a {TAKE_FORMAT} file: {e}")))?;
    let bad = |what: String| TakeError::invalid(file, None, what);
    if t.format != TAKE_FORMAT {
        return Err(bad(format!("format is {:?}, expected {TAKE_FORMAT:?}", t.format)));
    }
    if !(t.fps.is_finite() && t.fps > 0.0) {
        return Err(bad(format!("fps {} is not a positive number", t.fps)));
    }
    if t.frames.is_empty() {
        return Err(bad("no frames".into()));
    }
    let mut seen = std::collections::HashSet::new();
    for s in &t.shapes {
        if s.is_empty() || !seen.insert(s) {
            return Err(bad(format!("shape name {s:?} is empty or appears twice")));
        }
    }
    let mut times = Vec::with_capacity(t.frames.len());
    let mut weights = Vec::with_capacity(t.frames.len());
    for (k, f) in t.frames.iter().enumerate() {
        let time = f.time.unwrap_or(k as f64 / t.fps);
        if !(time.is_finite() && time >= 0.0) {
            return Err(bad(format!("frame {k}: time {time} is not a number ≥ 0")));
        }
        if let Some(&prev) = times.last() {
            if time <= prev {
                return Err(bad(format!("frame {k}: time {time} is not after frame {}'s {prev}", k - 1)));
            }
        }
        if f.weights.len() != t.shapes.len() {
            return Err(bad(format!("frame {k}: {} weights for {} shapes", f.weights.len(), t.shapes.len())));
        }
        if let Some(j) = f.weights.iter().position(|w| !w.is_finite()) {
            return Err(bad(format!("frame {k}: the weight of {} is not finite", t.shapes[j])));
        }
        times.push(time);
        weights.push(f.weights.clone());
    }
    let t0 = times[0];
    Ok(Take {
        source: file.to_path_buf(),
        fps: t.fps,
        columns: t.shapes,
        ignored: Vec::new(),
        times: times.iter().map(|t| t - t0).collect(),
        weights,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Take, TakeError> {
        parse_json_take(text, Path::new("t.json"))
    }

    #[test]
    fn a_json_take_reads() {
        let t = parse(
            r#"{"format": "rigsynth.take/1", "fps": 30, "shapes": ["jawOpen"],
                "frames": [{"weights": [0]}, {"time": 0.5, "weights": [1]}], "note": "x"}"#,
        )
        .unwrap();
        assert_eq!(t.times, [0.0, 0.5]);
        assert_eq!(t.weights, [vec![0.0], vec![1.0]]);
        assert_eq!(t.fps, 30.0);
    }

    #[test]
    fn bad_json_takes_are_refused() {
        let head = r#""format": "rigsynth.take/1", "fps": 30, "shapes": ["a", "b"]"#;
        let cases = [
            (
                format!("{{{head}, \"frames\": [{{\"weights\": [1]}}]}}"),
                "frame 0: 1 weights for 2 shapes",
            ),
            (format!("{{{head}, \"frames\": []}}"), "no frames"),
            (
                format!("{{{head}, \"frames\": [{{\"time\": 1, \"weights\": [1, 0]}}, {{\"time\": 1, \"weights\": [1, 0]}}]}}"),
                "frame 1: time 1 is not after",
            ),
            (
                "{\"format\": \"x\", \"fps\": 1, \"shapes\": [], \"frames\": [{\"weights\": []}]}".to_string(),
                "expected \"rigsynth.take/1\"",
            ),
            ("{\n\"format\": 3}".to_string(), "line 2: not a rigsynth.take/1 file"),
        ];
        for (text, want) in cases {
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
    }
}
