//! Text parsers for grasp annotation files: Cornell-format rectangle files (Cornell `cpos.txt` / `cneg.txt`
//! and the multi-object set's `_annotations.txt`) and Jacquard `_grasps.txt`.
//!
//! Both read bytes, not text: a non-UTF-8 byte makes its line unreadable, never the file. A line that
//! cannot be read skips its rectangle, which is counted and reported as a [`Problem`] with file and line;
//! every good rectangle is kept. Cornell files are read four lines a rectangle, as the reference reader
//! groups them, with CRLF endings and trailing spaces accepted; blank lines after the last rectangle are
//! ignored. Coordinates are kept as written: the reference's rounding to integers is applied by the
//! `compat` protocol when scoring (see `Protocol::rounds_cornell_corners`).

use super::Problem;
use crate::grasp::{Grasp, Rect};
use std::f64::consts::PI;
use std::path::Path;

/// Rectangles read from one file, plus what had to be skipped.
#[derive(Debug, Default, Clone)]
pub struct Parsed {
    pub rects: Vec<Rect>,
    pub skipped: usize,
    /// Rectangles left out for a score below the minimum asked for (GraspNet).
    pub below: usize,
    pub problems: Vec<Problem>,
}

impl Parsed {
    /// Keeps `rect` (read at `line` of `path`: a line, or a row of an array) if every corner lies
    /// within the coordinate limit, else skips and counts it. Each value of a grasp can be within its
    /// limit while a corner (centre + half the diagonal) is not (a fuzzing finding: x 65430, opening
    /// 89551).
    pub fn push_within_limits(&mut self, path: &Path, line: usize, rect: Rect) {
        let limit = crate::limits::MAX_COORDINATE;
        if rect
            .corners
            .iter()
            .flatten()
            .all(|v| v.is_finite() && v.abs() <= limit)
        {
            self.rects.push(rect);
        } else {
            self.skip(
                path,
                line,
                format!("a corner lies past the coordinate limit of {limit} pixels; grasp skipped"),
            );
        }
    }

    /// Counts a skipped rectangle with its problem.
    pub fn skip(&mut self, path: &Path, line: usize, message: String) {
        self.skipped += 1;
        self.problems.push(Problem::at(path, line, message));
    }
}

/// Splits bytes into lines (LF or CRLF), each without its line ending.
pub fn lines(bytes: &[u8]) -> Vec<&[u8]> {
    let mut out: Vec<&[u8]> = bytes
        .split(|&b| b == b'\n')
        .map(|l| l.strip_suffix(b"\r").unwrap_or(l))
        .collect();
    if out.last().is_some_and(|l| l.is_empty()) {
        out.pop();
    }
    out
}

pub fn finite_numbers(line: &[u8], separator: Option<u8>) -> Result<Vec<f64>, String> {
    let text = std::str::from_utf8(line).map_err(|_| "line is not UTF-8 text".to_string())?;
    let fields: Vec<&str> = match separator {
        Some(sep) => text.trim().split(sep as char).map(str::trim).collect(),
        None => text.split_whitespace().collect(),
    };
    let mut values = Vec::with_capacity(fields.len());
    for f in fields {
        match f.parse::<f64>() {
            Ok(v) if v.is_finite() && v.abs() <= crate::limits::MAX_COORDINATE => values.push(v),
            Ok(v) if v.is_finite() => {
                return Err(format!(
                    "{v} is beyond the limit of {} pixels (docs/reliability.md)",
                    crate::limits::MAX_COORDINATE
                ))
            }
            _ => return Err(format!("unreadable number {f:?} in {:?}", text.trim())),
        }
    }
    Ok(values)
}

/// Parses a Cornell-format rectangle file: lines `x y`, four per rectangle.
pub fn parse_cornell(path: &Path, bytes: &[u8]) -> Parsed {
    let mut all = lines(bytes);
    while all
        .last()
        .is_some_and(|l| l.iter().all(u8::is_ascii_whitespace))
    {
        all.pop();
    }
    let mut parsed = Parsed::default();
    for (group_index, group) in all.chunks(4).enumerate() {
        let first_line = group_index * 4 + 1;
        if group.len() < 4 {
            parsed.skipped += 1;
            parsed.problems.push(Problem::at(
                path,
                first_line,
                format!("incomplete rectangle: {} of 4 corner lines", group.len()),
            ));
            continue;
        }
        let mut corners = [[0.0; 2]; 4];
        let mut bad = None;
        for (k, line) in group.iter().enumerate() {
            match finite_numbers(line, None) {
                Ok(v) if v.len() == 2 => corners[k] = [v[0], v[1]],
                Ok(v) => {
                    bad = Some((k, format!("expected two numbers, got {}", v.len())));
                    break;
                }
                Err(message) => {
                    bad = Some((k, format!("expected two numbers: {message}")));
                    break;
                }
            }
        }
        match bad {
            None => parsed.rects.push(Rect { corners }),
            Some((k, message)) => {
                parsed.skipped += 1;
                parsed.problems.push(Problem::at(
                    path,
                    first_line + k,
                    format!("{message}; rectangle skipped"),
                ));
            }
        }
    }
    parsed
}

/// A grasp written as Jacquard and Grasp-Anything write them: centre, theta in degrees of the opposite
/// sign (image y down), opening and jaw; the reference's `Grasp([y, x], -theta / 180 * pi, w, h)`.
pub fn flipped_grasp(x: f64, y: f64, theta_deg: f64, opening: f64, jaw: f64) -> Grasp {
    Grasp {
        x,
        y,
        angle: -theta_deg / 180.0 * PI,
        opening,
        jaw,
    }
}

/// Parses a Jacquard `_grasps.txt`: lines `x;y;theta_deg;opening;jaw`, one rectangle each. The angle is
/// `-theta` in radians (image y down), computed as the reference does (`-theta / 180 * pi`).
pub fn parse_jacquard(path: &Path, bytes: &[u8]) -> Parsed {
    let mut parsed = Parsed::default();
    for (i, line) in lines(bytes).into_iter().enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        match finite_numbers(line, Some(b';')) {
            Ok(v) if v.len() == 5 => {
                let grasp = flipped_grasp(v[0], v[1], v[2], v[3], v[4]);
                parsed.push_within_limits(path, i + 1, grasp.to_rect());
            }
            Ok(v) => parsed.skip(
                path,
                i + 1,
                format!(
                    "expected 5 values x;y;theta;opening;jaw, got {}; grasp skipped",
                    v.len()
                ),
            ),
            Err(message) => parsed.skip(path, i + 1, format!("{message}; grasp skipped")),
        }
    }
    parsed
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn cornell_crlf_trailing_space_and_nan() {
        let text = b"1 2 \r\n3 4 \r\n5 6\r\n7 8\r\nNaN NaN \r\n1 1\r\n1 1\r\n1 1\r\n";
        let p = parse_cornell(Path::new("x/pcd0001cpos.txt"), text);
        assert_eq!(p.rects.len(), 1);
        assert_eq!(p.rects[0].corners[3], [7.0, 8.0]);
        assert_eq!(p.skipped, 1);
        assert_eq!(p.problems[0].line, Some(5));
        assert!(p.problems[0]
            .to_string()
            .starts_with("x/pcd0001cpos.txt:5: expected two numbers"));
    }

    #[test]
    fn cornell_empty_and_incomplete() {
        assert!(parse_cornell(Path::new("e"), b"").rects.is_empty());
        let p = parse_cornell(Path::new("e"), b"1 2\n3 4\n5 6\n7 8\n1 2\n");
        assert_eq!((p.rects.len(), p.skipped), (1, 1));
        assert_eq!(p.problems[0].line, Some(5));
    }

    #[test]
    fn jacquard_lines() {
        let text = b"10;20;90;30;10\r\n10;20;bad;30;10\r\n\r\n";
        let p = parse_jacquard(Path::new("g"), text);
        assert_eq!((p.rects.len(), p.skipped), (1, 1));
        // theta = 90 deg -> angle -pi/2: the opening runs vertically.
        let g = p.rects[0].to_grasp();
        assert!((g.opening - 30.0).abs() < 1e-9 && (g.jaw - 10.0).abs() < 1e-9);
        assert!((g.x - 10.0).abs() < 1e-9 && (g.y - 20.0).abs() < 1e-9);
    }

    proptest! {
        #[test]
        fn parsers_survive_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let c = parse_cornell(Path::new("f"), &bytes);
            prop_assert!(c.rects.iter().all(Rect::is_finite));
            let j = parse_jacquard(Path::new("f"), &bytes);
            prop_assert!(j.rects.iter().all(Rect::is_finite));
        }

        #[test]
        fn parsers_survive_number_like_text(lines in proptest::collection::vec("[-0-9.eNa; \\r]{0,24}", 0..20)) {
            let text = lines.join("\n");
            let _ = parse_cornell(Path::new("f"), text.as_bytes());
            let _ = parse_jacquard(Path::new("f"), text.as_bytes());
        }
    }
}
