//! Live Link Face CSV takes (Epic's capture app for ARKit faces, the de-facto interchange of
//! ARKit performances).
//!
//! The header names the columns: `Timecode`, `BlendShapeCount`, one column per ARKit shape
//! (`EyeBlinkLeft`, … — ARKit's names capitalised), then the head and eye rotations (`HeadYaw`,
//! `LeftEyePitch`, …). Each row is one frame. Rules:
//!
//! - a `Timecode` column (any case) is required; its values are SMPTE-style `HH:MM:SS:FF` with an
//!   optional sub-frame fraction (`17:34:25:14.123`, Live Link Face's form; `FF` counts frames
//!   at `fps`, 60 for Live Link Face), `HH:MM:SS.sss`, or plain seconds; times must increase
//!   strictly from row to row (a row not after the previous one is refused);
//! - `BlendShapeCount` and the rotation columns are ignored (they are not blend shapes) and the
//!   report says so; every other column is a shape column;
//! - every row has as many fields as the header, every shape field is a finite number.
//!
//! Errors name the file, the 1-based line, and the column.

use std::path::Path;

use super::{Take, TakeError};

/// Columns Live Link Face writes that are not blend shapes (lowercase), and why they are
/// ignored.
const NOT_SHAPES: [(&str, &str); 10] = [
    ("blendshapecount", "the number of shapes, not a shape"),
    ("headyaw", "a head rotation, not a blend shape"),
    ("headpitch", "a head rotation, not a blend shape"),
    ("headroll", "a head rotation, not a blend shape"),
    ("lefteyeyaw", "an eye rotation, not a blend shape"),
    ("lefteyepitch", "an eye rotation, not a blend shape"),
    ("lefteyeroll", "an eye rotation, not a blend shape"),
    ("righteyeyaw", "an eye rotation, not a blend shape"),
    ("righteyepitch", "an eye rotation, not a blend shape"),
    ("righteyeroll", "an eye rotation, not a blend shape"),
];

/// A timecode (see the module documentation) in frames at `fps` (whole seconds × fps + the frame field, so that the frames of
/// timecodes an hour in stay exact integers and their differences exact).
fn timecode_frames(s: &str, fps: f64) -> Option<f64> {
    let fields: Vec<&str> = s.trim().split(':').collect();
    let num = |x: &str| -> Option<f64> {
        let v: f64 = x.parse().ok()?;
        (v.is_finite() && v >= 0.0 && !x.starts_with('+')).then_some(v)
    };
    let int = |x: &str| -> Option<f64> { (!x.is_empty() && x.bytes().all(|b| b.is_ascii_digit())).then(|| num(x))? };
    match fields.as_slice() {
        [secs] => Some(num(secs)? * fps),
        [h, m, s] => Some((int(h)? * 3600.0 + int(m)? * 60.0) * fps + num(s)? * fps),
        [h, m, s, f] => Some((int(h)? * 3600.0 + int(m)? * 60.0 + int(s)?) * fps + num(f)?),
        _ => None,
    }
}

/// Parses a Live Link Face CSV (`text`, read from `file`); `fps` is the timecodes' frame rate.
pub fn parse_live_link(text: &str, file: &Path, fps: f64) -> Result<Take, TakeError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(TakeError::invalid(
            file,
            None,
            format!("the frame rate {fps} is not a positive number"),
        ));
    }
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let header = reader
        .headers()
        .map_err(|e| TakeError::invalid(file, Some(1), format!("cannot read the header: {e}")))?
        .clone();
    if header.is_empty() || header.iter().all(str::is_empty) {
        return Err(TakeError::invalid(file, Some(1), "no header line"));
    }
    let lower: Vec<String> = header.iter().map(str::to_ascii_lowercase).collect();
    let Some(time_col) = lower.iter().position(|c| c == "timecode") else {
        return Err(TakeError::invalid(
            file,
            Some(1),
            format!(
                "no Timecode column (the header has {}); a Live Link Face CSV starts with Timecode",
                header.iter().take(4).collect::<Vec<_>>().join(", ")
            ),
        ));
    };
    let mut ignored = vec![(header[time_col].to_string(), "the frame times")];
    let mut shape_cols = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (k, name) in header.iter().enumerate() {
        if k == time_col {
            continue;
        }
        if name.is_empty() {
            return Err(TakeError::invalid(file, Some(1), format!("column {} has no name", k + 1)));
        }
        if !seen.insert(name.to_string()) {
            return Err(TakeError::invalid(file, Some(1), format!("column {name:?} appears twice")));
        }
        match NOT_SHAPES.iter().find(|(n, _)| *n == lower[k]) {
            Some((_, why)) => ignored.push((name.to_string(), *why)),
            None => shape_cols.push(k),
        }
    }

    let mut times = Vec::new();
    let mut weights = Vec::new();
    let mut first = None;
    let mut record = csv::StringRecord::new();
    loop {
        let line = reader.position().line();
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(TakeError::invalid(file, Some(line), format!("cannot read the row: {e}"))),
        }
        let line = record.position().map(|p| p.line()).unwrap_or(line);
        if record.len() == 1 && record[0].is_empty() {
            continue; // a blank line
        }
        if record.len() != header.len() {
            return Err(TakeError::invalid(
                file,
                Some(line),
                format!("{} fields, the header has {}", record.len(), header.len()),
            ));
        }
        let tc = &record[time_col];
        let Some(frames) = timecode_frames(tc, fps) else {
            return Err(TakeError::invalid(
                file,
                Some(line),
                format!("Timecode {tc:?} is not HH:MM:SS:FF[.fff], HH:MM:SS.sss or seconds"),
            ));
        };
        let f0 = *first.get_or_insert(frames);
        let t = (frames - f0) / fps;
        if let Some(&prev) = times.last() {
            if t <= prev {
                return Err(TakeError::invalid(
                    file,
                    Some(line),
                    format!("Timecode {tc:?} is not after the previous row's"),
                ));
            }
        }
        let mut row = Vec::with_capacity(shape_cols.len());
        for &k in &shape_cols {
            let v: Option<f32> = record[k].parse().ok().filter(|v: &f32| v.is_finite());
            match v {
                Some(v) => row.push(v),
                None => {
                    return Err(TakeError::invalid(
                        file,
                        Some(line),
                        format!("column {}: {:?} is not a number", &header[k], &record[k]),
                    ))
                }
            }
        }
        times.push(t);
        weights.push(row);
    }
    if times.is_empty() {
        return Err(TakeError::invalid(file, None, "no frames (only a header)"));
    }
    Ok(Take {
        source: file.to_path_buf(),
        fps,
        columns: shape_cols.iter().map(|&k| header[k].to_string()).collect(),
        ignored,
        times,
        weights,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Take, TakeError> {
        parse_live_link(text, Path::new("take.csv"), 60.0)
    }

    #[test]
    fn timecodes() {
        assert_eq!(timecode_frames("00:00:01:30", 60.0), Some(90.0));
        assert_eq!(timecode_frames("01:02:03:06.5", 10.0), Some(37236.5));
        assert_eq!(timecode_frames("00:01:02.25", 60.0), Some(3735.0));
        assert_eq!(timecode_frames("2.5", 60.0), Some(150.0));
        for bad in ["", "a", "1:2:3:4:5", "-1", "00:-1:00:00", "nan", "+1", "00:00:0x:00"] {
            assert_eq!(timecode_frames(bad, 60.0), None, "{bad:?}");
        }
    }

    #[test]
    fn a_live_link_file_reads_with_rotations_ignored() {
        let t = parse(
            "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,HeadYaw\n\
             10:00:00:00.000,2,0.5,0.25,0.1\n\
             10:00:00:01.500,2,0.0,1.0,0.2\n",
        )
        .unwrap();
        assert_eq!(t.columns, ["EyeBlinkLeft", "JawOpen"]);
        assert_eq!(t.times, [0.0, 1.5 / 60.0]);
        assert_eq!(t.weights, [vec![0.5, 0.25], vec![0.0, 1.0]]);
        let ignored: Vec<&str> = t.ignored.iter().map(|(c, _)| c.as_str()).collect();
        assert_eq!(ignored, ["Timecode", "BlendShapeCount", "HeadYaw"]);
    }

    #[test]
    fn bad_files_are_refused_with_the_line() {
        let cases = [
            ("JawOpen\n0.5\n", "line 1: no Timecode column"),
            ("Timecode,JawOpen\n0,0.5\n1,0.5,3\n", "line 3: 3 fields, the header has 2"),
            (
                "Timecode,JawOpen\n0,0.5\n1,abc\n",
                "line 3: column JawOpen: \"abc\" is not a number",
            ),
            ("Timecode,JawOpen\n0,0.5\n0,0.5\n", "line 3: Timecode \"0\" is not after"),
            ("Timecode,JawOpen\nnoon,0.5\n", "line 2: Timecode \"noon\" is not"),
            ("Timecode,JawOpen\n", "no frames"),
            ("Timecode,JawOpen,JawOpen\n0,1,1\n", "appears twice"),
            ("Timecode,JawOpen\n0,inf\n", "is not a number"),
        ];
        for (text, want) in cases {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.starts_with("take.csv: "), "{e}");
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }
}
