//! Cornell point clouds (`pcdXXXX.txt`) and the depth image made from them.
//!
//! The files are PCD v0.7 ASCII as the Cornell dataset writes them: a `# .PCD v.7` comment, then
//! `FIELDS x y z rgb index`, `SIZE`, `TYPE`, `COUNT`, `WIDTH`, `HEIGHT`, an optional `VIEWPOINT`, `POINTS`,
//! `DATA ascii`, and one point a line. There is no `VERSION` line, which the `pcd-rs` crate requires, so the
//! parser is written here. Fields are found by name; the others are ignored. Per the reference
//! (docs/protocol.md), point `x y z ... index` sets pixel (index div 640, index mod 640) of a 480x640 image to
//! sqrt(x^2 + y^2 + z^2) / 1000 (millimetres to metres). A bad data line (wrong field count, unreadable
//! number, index outside the image) is skipped and reported with its line; a header without the needed
//! fields, or a binary file, is an error.
//!
//! Pixels without a point are filled by [`inpaint`]. The reference uses OpenCV's Navier-Stokes inpainting;
//! this uses a push-pull pyramid fill (each hole pixel takes the valid-weighted average of the next coarser
//! level, recursively) followed by Gauss-Seidel relaxation of the Laplace equation on the hole pixels only.
//! Both give smooth fills that meet the valid depth at the hole's border; inside holes values differ from
//! OpenCV's by a few millimetres on smooth surfaces. Pixels that have a point are never changed.

use super::images::Gray;
use super::Problem;
use crate::{Error, Result};
use std::path::Path;

pub const CORNELL_WIDTH: usize = 640;
pub const CORNELL_HEIGHT: usize = 480;

/// The depth image of a point cloud before inpainting: 0 where no point fell.
#[derive(Debug, Clone)]
pub struct CloudDepth {
    pub depth: Gray,
    /// How many points were placed.
    pub points: usize,
    /// The header's `POINTS` value.
    pub declared_points: Option<usize>,
    pub problems: Vec<Problem>,
}

struct Header {
    fields: Vec<String>,
    points: Option<usize>,
    data_line: usize,
}

fn parse_header(path: &Path, text: &[u8]) -> Result<(Header, usize)> {
    let mut fields = Vec::new();
    let mut points = None;
    let mut offset = 0;
    let mut line_no = 0;
    while offset < text.len() {
        let end = text[offset..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(text.len(), |p| offset + p);
        let line = String::from_utf8_lossy(&text[offset..end]);
        let line = line.trim();
        line_no += 1;
        offset = end + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut parts = line.split_whitespace();
        let key = parts.next().unwrap_or("").to_ascii_uppercase();
        match key.as_str() {
            "FIELDS" => fields = parts.map(str::to_string).collect(),
            "POINTS" => {
                points = parts.next().and_then(|v| v.parse().ok());
            }
            "DATA" => {
                let kind = parts.next().unwrap_or("");
                if kind != "ascii" {
                    return Err(Error::parse(
                        path,
                        line_no,
                        format!("DATA {kind}: only ascii point clouds are supported"),
                    ));
                }
                return Ok((
                    Header {
                        fields,
                        points,
                        data_line: line_no,
                    },
                    offset.min(text.len()),
                ));
            }
            "VERSION" | "SIZE" | "TYPE" | "COUNT" | "WIDTH" | "HEIGHT" | "VIEWPOINT" => {}
            _ => {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!("not a PCD header line: {line:?}"),
                ))
            }
        }
    }
    Err(Error::format(path, "no DATA line: not a PCD point cloud"))
}

/// Reads a point cloud into a depth image (metres), without filling the holes.
pub fn cloud_depth(path: &Path, width: usize, height: usize) -> Result<CloudDepth> {
    let bytes = crate::files::read_file(path)?;
    cloud_depth_from_bytes(path, &bytes, width, height)
}

/// As [`cloud_depth`], on bytes already read.
pub fn cloud_depth_from_bytes(
    path: &Path,
    bytes: &[u8],
    width: usize,
    height: usize,
) -> Result<CloudDepth> {
    let (header, data_start) = parse_header(path, bytes)?;
    let find = |name: &str| header.fields.iter().position(|f| f == name);
    let (Some(ix), Some(iy), Some(iz), Some(ii)) = (find("x"), find("y"), find("z"), find("index"))
    else {
        return Err(Error::parse(
            path,
            1,
            format!(
                "FIELDS {:?} lacks one of x, y, z, index",
                header.fields.join(" ")
            ),
        ));
    };
    let nfields = header.fields.len();
    let mut depth = Gray::new(width, height, 0.0);
    let mut problems = Vec::new();
    let mut placed = 0;
    let mut line_no = header.data_line;
    let mut values = [0f64; 4];
    for raw in bytes[data_start..].split(|&b| b == b'\n') {
        line_no += 1;
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        if raw.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        match parse_point(raw, nfields, [ix, iy, iz, ii], &mut values) {
            Ok(()) => {
                let index = values[3];
                let pixel = index as usize;
                if index < 0.0 || index.fract() != 0.0 || pixel >= width * height {
                    problems.push(Problem::at(
                        path,
                        line_no,
                        format!(
                            "index {index} is outside the {height}x{width} image; point skipped"
                        ),
                    ));
                    continue;
                }
                let [x, y, z, _] = values;
                // Millimetres to metres. A point past the depth limit (a fuzzing finding: x = 4e55,
                // whose distance is infinite as f32) would put a non-finite depth in the image.
                let metres = (x * x + y * y + z * z).sqrt() / 1000.0;
                if metres.is_nan() || metres > crate::limits::MAX_DEPTH_M {
                    problems.push(Problem::at(
                        path,
                        line_no,
                        format!(
                            "point at {metres:.3e} m, past the depth limit of {} m; point skipped",
                            crate::limits::MAX_DEPTH_M
                        ),
                    ));
                    continue;
                }
                depth.data[pixel] = metres as f32;
                placed += 1;
            }
            Err(message) => problems.push(Problem::at(
                path,
                line_no,
                format!("{message}; point skipped"),
            )),
        }
    }
    if let Some(declared) = header.points {
        if declared != placed + problems.len() {
            problems.push(Problem::file(
                path,
                format!(
                    "header says POINTS {declared} but {} data lines were found",
                    placed + problems.len()
                ),
            ));
        }
    }
    Ok(CloudDepth {
        depth,
        points: placed,
        declared_points: header.points,
        problems,
    })
}

fn parse_point(
    raw: &[u8],
    nfields: usize,
    wanted: [usize; 4],
    out: &mut [f64; 4],
) -> std::result::Result<(), String> {
    let text = std::str::from_utf8(raw).map_err(|_| "line is not text".to_string())?;
    let mut count = 0;
    for (k, token) in text.split_ascii_whitespace().enumerate() {
        count += 1;
        if let Some(slot) = wanted.iter().position(|&w| w == k) {
            out[slot] = token
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("unreadable value {token:?}"))?;
        }
    }
    if count != nfields {
        return Err(format!("{count} values where FIELDS names {nfields}"));
    }
    Ok(())
}

/// Fills pixels equal to 0 (no point) smoothly from their surroundings; valid pixels are left as they are.
pub fn inpaint(img: &mut Gray) {
    let (w, h) = (img.width, img.height);
    let known: Vec<bool> = img
        .data
        .iter()
        .map(|&v| v != 0.0 && v.is_finite())
        .collect();
    if known.iter().all(|&k| k) || !known.iter().any(|&k| k) {
        return;
    }
    let filled = push_pull(&img.data, &known, w, h);
    for (i, v) in img.data.iter_mut().enumerate() {
        if !known[i] {
            *v = filled[i];
        }
    }
    // Relax the Laplace equation on the hole pixels (4-neighbours, Gauss-Seidel).
    let holes: Vec<usize> = (0..w * h).filter(|&i| !known[i]).collect();
    for _ in 0..30 {
        for &i in &holes {
            let (r, c) = (i / w, i % w);
            let mut sum = 0.0;
            let mut n = 0.0;
            if r > 0 {
                sum += img.data[i - w];
                n += 1.0;
            }
            if r + 1 < h {
                sum += img.data[i + w];
                n += 1.0;
            }
            if c > 0 {
                sum += img.data[i - 1];
                n += 1.0;
            }
            if c + 1 < w {
                sum += img.data[i + 1];
                n += 1.0;
            }
            img.data[i] = sum / n;
        }
    }
}

/// One level of push-pull: average the valid values 2x2 down, fill the coarse level recursively, then
/// take the coarse value wherever this level has none.
fn push_pull(data: &[f32], known: &[bool], w: usize, h: usize) -> Vec<f32> {
    if w <= 1 && h <= 1 {
        return data.to_vec();
    }
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut coarse = vec![0f32; cw * ch];
    let mut coarse_known = vec![false; cw * ch];
    for cy in 0..ch {
        for cx in 0..cw {
            let (mut sum, mut n) = (0f32, 0f32);
            for y in 2 * cy..(2 * cy + 2).min(h) {
                for x in 2 * cx..(2 * cx + 2).min(w) {
                    if known[y * w + x] {
                        sum += data[y * w + x];
                        n += 1.0;
                    }
                }
            }
            if n > 0.0 {
                coarse[cy * cw + cx] = sum / n;
                coarse_known[cy * cw + cx] = true;
            }
        }
    }
    let coarse = if coarse_known.iter().all(|&k| k) {
        coarse
    } else {
        push_pull(&coarse, &coarse_known, cw, ch)
    };
    let mut out = data.to_vec();
    for y in 0..h {
        for x in 0..w {
            if !known[y * w + x] {
                out[y * w + x] = coarse[(y / 2) * cw + x / 2];
            }
        }
    }
    out
}

/// Reads a Cornell point cloud and returns its inpainted 480x640 depth image and what was skipped.
pub fn depth_from_point_cloud(path: &Path) -> Result<(Gray, Vec<Problem>)> {
    let mut cloud = cloud_depth(path, CORNELL_WIDTH, CORNELL_HEIGHT)?;
    inpaint(&mut cloud.depth);
    Ok((cloud.depth, cloud.problems))
}

/// What `cfra dataset depth` did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct DepthSummary {
    pub written: usize,
    /// Depth images already there (kept; `--force` rewrites them).
    pub kept: usize,
    /// Samples without a point cloud.
    pub without_cloud: usize,
    pub problems: Vec<Problem>,
}

/// Writes `pcdXXXXd.tiff` beside every point cloud of a Cornell dataset, in parallel, atomically.
pub fn write_depth_images(
    dataset: &super::Dataset,
    force: bool,
    progress: &dyn crate::progress::Progress,
) -> DepthSummary {
    use rayon::prelude::*;
    let todo: Vec<_> = dataset
        .samples
        .iter()
        .filter_map(|s| s.point_cloud.clone().map(|c| (s, c)))
        .collect();
    let mut summary = DepthSummary {
        without_cloud: dataset.samples.len() - todo.len(),
        ..Default::default()
    };
    progress.start("depth", todo.len() as u64);
    let results: Vec<(bool, Vec<Problem>)> = todo
        .par_iter()
        .map(|(sample, cloud)| {
            let target = cloud.with_file_name(format!("{}d.tiff", sample.id));
            let result = if target.is_file() && !force {
                (false, Vec::new())
            } else {
                match depth_from_point_cloud(cloud).and_then(|(depth, problems)| {
                    super::images::write_depth_tiff(&target, &depth).map(|()| problems)
                }) {
                    Ok(problems) => (true, problems),
                    Err(e) => (false, vec![Problem::from_error(cloud, &e)]),
                }
            };
            progress.advance(1);
            result
        })
        .collect();
    progress.finish();
    for (written, problems) in results {
        if written {
            summary.written += 1;
        } else if problems.is_empty() {
            summary.kept += 1;
        }
        summary.problems.extend(problems);
    }
    summary
}

/// A point cloud in the Cornell dataset's own text format (no VERSION line, VIEWPOINT present).
/// `points` are (x, y, z in millimetres, packed rgb as a float, pixel index).
pub fn cornell_pcd_text(points: &[([f32; 3], f32, usize)]) -> String {
    use std::fmt::Write;
    let mut text = String::with_capacity(points.len() * 40 + 256);
    text.push_str(
        "# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\n\
         TYPE F F F F U\nCOUNT 1 1 1 1 1\n",
    );
    let n = points.len();
    let _ = writeln!(
        text,
        "WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii"
    );
    for ([x, y, z], rgb, index) in points {
        let _ = writeln!(text, "{x:.3} {y:.3} {z:.3} {rgb:e} {index}");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n";

    #[test]
    fn reads_the_dataset_header_and_places_points() {
        let text =
            format!("{HEADER}1924.064 -647.111 -119.4176 0 25547\n3 4 0 0 0\n0 0 1000 0 641\n");
        let c =
            cloud_depth_from_bytes(Path::new("pcd0100.txt"), text.as_bytes(), 640, 480).unwrap();
        assert_eq!(c.points, 3);
        assert!(c.problems.is_empty(), "{:?}", c.problems);
        let expected = ((1924.064f64.powi(2) + 647.111f64.powi(2) + 119.4176f64.powi(2)).sqrt()
            / 1000.0) as f32;
        assert_eq!(c.depth.at(25547 / 640, 25547 % 640), expected);
        assert_eq!(c.depth.at(0, 0), 0.005);
        assert_eq!(c.depth.at(1, 1), 1.0);
    }

    #[test]
    fn bad_lines_are_skipped_with_their_line_number() {
        let text = format!("{HEADER}1 2 3 0 5\n1 2 0 7\n1 2 3 0 999999\nx y z 0 1\n");
        let c = cloud_depth_from_bytes(Path::new("p.txt"), text.as_bytes(), 640, 480).unwrap();
        assert_eq!(c.points, 1);
        let lines: Vec<_> = c.problems.iter().filter_map(|p| p.line).collect();
        assert_eq!(lines, vec![12, 13, 14]);
        assert!(c.problems.iter().any(|p| p.message.contains("POINTS 3")));
    }

    #[test]
    fn missing_fields_and_non_pcd_are_errors() {
        let text = HEADER.replace("FIELDS x y z rgb index", "FIELDS x y rgb index");
        let e = cloud_depth_from_bytes(Path::new("p.txt"), text.as_bytes(), 640, 480).unwrap_err();
        assert!(e.to_string().contains("lacks one of x, y, z, index"), "{e}");
        let e = cloud_depth_from_bytes(Path::new("p.txt"), b"hello world\n", 640, 480).unwrap_err();
        assert!(e.to_string().starts_with("p.txt:1:"), "{e}");
        let e = cloud_depth_from_bytes(Path::new("p.txt"), b"", 640, 480).unwrap_err();
        assert!(e.to_string().contains("no DATA line"), "{e}");
    }

    #[test]
    fn inpaint_fills_holes_smoothly_and_keeps_known_pixels() {
        let (w, h) = (40, 30);
        let mut img = Gray::new(w, h, 0.0);
        for r in 0..h {
            for c in 0..w {
                let inside_hole = (10..20).contains(&r) && (12..30).contains(&c);
                if !inside_hole {
                    img.data[r * w + c] = 0.6 + 0.001 * c as f32;
                }
            }
        }
        let before = img.clone();
        inpaint(&mut img);
        for i in 0..w * h {
            if before.data[i] != 0.0 {
                assert_eq!(img.data[i], before.data[i]);
            } else {
                let c = (i % w) as f32;
                assert!(
                    (img.data[i] - (0.6 + 0.001 * c)).abs() < 0.003,
                    "{} at {i}",
                    img.data[i]
                );
            }
        }
    }
}
