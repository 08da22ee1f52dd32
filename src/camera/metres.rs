//! Grasps in metres: a grasp in a picture's pixels, its depth picture and the camera give the grasp in
//! the camera's frame (x right, y down, z along the optical axis, metres), and with a pose in the
//! robot's.
//!
//! The depth at the centre is the median of the valid values (finite, above zero) of a window (5 x 5 by
//! default) around the centre's pixel; a grasp with no valid value there has no metric form (never a
//! made-up z). The rectangle's corners and its jaws' midpoints are back-projected through the pinhole
//! model at that depth (the gripper closes in the plane through the centre, square to the optical axis):
//! `X = (u - cx) z / fx`, `Y = (v - cy) z / fy`. The opening is the distance between the jaws'
//! midpoints, the jaw size the length of a jaw's edge; the rotation is the closing direction's angle
//! about the camera's +z axis (right-handed: from +x towards +y, which is clockwise as a picture is
//! shown), in (-pi/2, pi/2]. With a pose the gripper's frame (x: the closing direction, z: the approach,
//! along the camera's axis, y: z cross x) is given in the robot's frame as a matrix and a quaternion.
//! docs/deploy.md sets this beside the reference projects' formulas.

use super::{Camera, DepthAlong, Pose};
use crate::dataset::images::Gray;
use crate::grasp::{Grasp, Point};
use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// The side of the depth window by default (5 x 5).
pub const DEFAULT_WINDOW: usize = 5;
/// The largest side of the depth window.
pub const MAX_WINDOW: usize = 101;

/// A depth window's side: odd, 1 to [`MAX_WINDOW`] (`--depth-window`, Python's `depth_window`).
pub fn check_window(side: usize) -> std::result::Result<(), String> {
    if side % 2 == 1 && side <= MAX_WINDOW {
        Ok(())
    } else {
        Err(format!(
            "{side}: the window's side is an odd number from 1 to {MAX_WINDOW}"
        ))
    }
}

/// A depth unit: a positive, finite number of metres (`--depth-unit`, Python's `depth_unit`).
pub fn check_depth_unit(unit: f64) -> std::result::Result<(), String> {
    if unit.is_finite() && unit > 0.0 {
        Ok(())
    } else {
        Err(format!("{unit} is not a positive number of metres"))
    }
}

/// A grasp in the camera's frame, metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricGrasp {
    /// The centre (x, y, z).
    pub centre: [f64; 3],
    /// The closing direction's angle about the camera's +z axis, radians in (-pi/2, pi/2].
    pub rotation: f64,
    /// The distance between the jaws' midpoints.
    pub opening: f64,
    /// The length of a jaw's edge.
    pub jaw: f64,
    /// The jaws' midpoints (the closing axis's ends).
    pub jaws: [[f64; 3]; 2],
    /// The rectangle's corners, in the order of [`Grasp::to_rect`].
    pub corners: [[f64; 3]; 4],
    /// Valid depth values the median was taken over.
    pub depth_samples: usize,
    /// In the robot's frame, where a pose was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotGrasp>,
}

/// A gripper pose in the robot's frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotGrasp {
    pub position: [f64; 3],
    /// The gripper's axes as columns (x: closing, y, z: approach), rows of the 3 x 3 matrix.
    pub rotation: [[f64; 3]; 3],
    /// The same rotation as a unit quaternion (x, y, z, w).
    pub quaternion: [f64; 4],
}

/// A depth picture in metres (along z or along the ray, as the camera says), checked against the
/// camera's picture size.
pub fn read_depth(path: &Path, camera: &Camera, unit: Option<f64>) -> Result<Gray> {
    let mut depth = crate::dataset::images::read_depth_values(path)?;
    if (depth.width, depth.height) != (camera.width, camera.height) {
        return Err(Error::format(
            path,
            format!(
                "{} x {}: the camera file is for {} x {} pictures",
                depth.width, depth.height, camera.width, camera.height
            ),
        ));
    }
    let unit = unit.unwrap_or_else(|| camera.depth_unit_for(path)) as f32;
    for v in &mut depth.data {
        *v *= unit;
    }
    Ok(depth)
}

/// The z (metres along the optical axis) of the window's valid values around `(x, y)`: their
/// median, and how many there were; `None` where none is valid.
pub fn depth_at(
    depth: &Gray,
    camera: &Camera,
    [x, y]: Point,
    window: usize,
) -> Option<(f64, usize)> {
    let (col, row) = (x.round(), y.round());
    let half = (window.max(1) / 2) as f64;
    let mut values = Vec::with_capacity(window * window);
    let rows = (row - half).max(0.0)..=(row + half).min(depth.height as f64 - 1.0);
    let cols = (col - half).max(0.0)..=(col + half).min(depth.width as f64 - 1.0);
    if rows.is_empty() || cols.is_empty() {
        return None;
    }
    for r in *rows.start() as usize..=*rows.end() as usize {
        for c in *cols.start() as usize..=*cols.end() as usize {
            let d = f64::from(depth.at(r, c));
            if d.is_finite() && d > 0.0 {
                values.push(match camera.depth_along {
                    DepthAlong::Z => d,
                    DepthAlong::Ray => {
                        let (a, b) = (
                            (c as f64 - camera.cx) / camera.fx,
                            (r as f64 - camera.cy) / camera.fy,
                        );
                        d / (1.0 + a * a + b * b).sqrt()
                    }
                });
            }
        }
    }
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    let median = if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    };
    Some((median, n))
}

/// A pixel back-projected at depth `z`.
pub fn back_project(camera: &Camera, [u, v]: Point, z: f64) -> [f64; 3] {
    [
        (u - camera.cx) * z / camera.fx,
        (v - camera.cy) * z / camera.fy,
        z,
    ]
}

/// The grasp in metres (see the module doc); `None` where the window around its centre has no valid
/// depth.
pub fn to_metres(
    grasp: &Grasp,
    depth: &Gray,
    camera: &Camera,
    window: usize,
    pose: Option<&Pose>,
) -> Option<MetricGrasp> {
    let (z, depth_samples) = depth_at(depth, camera, [grasp.x, grasp.y], window)?;
    let corners = grasp.to_rect().corners.map(|p| back_project(camera, p, z));
    let mid = |a: [f64; 3], b: [f64; 3]| [0, 1, 2].map(|i| (a[i] + b[i]) / 2.0);
    // Corners 0 and 3 hold one jaw, 1 and 2 the other (Grasp::to_rect).
    let jaws = [mid(corners[0], corners[3]), mid(corners[1], corners[2])];
    let axis = [jaws[1][0] - jaws[0][0], jaws[1][1] - jaws[0][1]];
    let rotation = crate::grasp::wrap_angle(axis[1].atan2(axis[0]));
    let robot = pose.map(|p| robot_grasp(p, back_project(camera, [grasp.x, grasp.y], z), rotation));
    Some(MetricGrasp {
        centre: back_project(camera, [grasp.x, grasp.y], z),
        rotation,
        opening: distance(jaws[0], jaws[1]),
        jaw: (distance(corners[0], corners[3]) + distance(corners[1], corners[2])) / 2.0,
        jaws,
        corners,
        depth_samples,
        robot,
    })
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// The gripper at `centre` (camera frame), closing at `rotation` about the camera's axis, in the
/// robot's frame.
fn robot_grasp(pose: &Pose, centre: [f64; 3], rotation: f64) -> RobotGrasp {
    let (s, c) = rotation.sin_cos();
    // The gripper's axes in the camera frame, as columns.
    let gripper = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let r = pose.rotation();
    let rotation: [[f64; 3]; 3] =
        [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| r[i][k] * gripper[k][j]).sum()));
    RobotGrasp {
        position: pose.apply(centre),
        quaternion: quaternion(&rotation),
        rotation,
    }
}

/// A rotation matrix's unit quaternion (x, y, z, w), w >= 0.
pub fn quaternion(m: &[[f64; 3]; 3]) -> [f64; 4] {
    let trace = m[0][0] + m[1][1] + m[2][2];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
            s / 4.0,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            s / 4.0,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[2][1] - m[1][2]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][1] + m[1][0]) / s,
            s / 4.0,
            (m[1][2] + m[2][1]) / s,
            (m[0][2] - m[2][0]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            s / 4.0,
            (m[1][0] - m[0][1]) / s,
        ]
    };
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / norm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera {
            width: 40,
            height: 30,
            fx: 500.0,
            fy: 520.0,
            cx: 19.5,
            cy: 14.0,
            depth_unit: None,
            depth_along: DepthAlong::Z,
            distortion: Vec::new(),
        }
    }

    #[test]
    fn the_median_skips_holes_and_a_window_without_depth_gives_none() {
        let mut depth = Gray::new(40, 30, 0.8);
        depth.data[14 * 40 + 20] = 0.0;
        depth.data[14 * 40 + 21] = f32::NAN;
        depth.data[15 * 40 + 20] = 0.5;
        let (z, n) = depth_at(&depth, &camera(), [20.2, 14.4], 3).unwrap();
        assert_eq!((z as f32, n), (0.8, 7));
        let holes = Gray::new(40, 30, 0.0);
        assert!(depth_at(&holes, &camera(), [20.0, 14.0], 5).is_none());
    }

    #[test]
    fn a_grasp_back_projects_with_each_axis_its_own_focal_length() {
        let depth = Gray::new(40, 30, 1.0);
        let grasp = Grasp {
            x: 19.5,
            y: 14.0,
            angle: 0.0,
            opening: 10.0,
            jaw: 5.2,
        };
        let m = to_metres(&grasp, &depth, &camera(), 5, None).unwrap();
        assert!(m
            .centre
            .iter()
            .zip([0.0, 0.0, 1.0])
            .all(|(a, b)| (a - b).abs() < 1e-12));
        assert!((m.opening - 10.0 / 500.0).abs() < 1e-12, "{}", m.opening);
        assert!((m.jaw - 5.2 / 520.0).abs() < 1e-12, "{}", m.jaw);
        assert_eq!(m.rotation, 0.0);
    }

    #[test]
    fn an_identity_pose_keeps_the_camera_frame_and_a_turn_turns_it() {
        let identity = Pose {
            matrix: [
                [1.0, 0.0, 0.0, 0.1],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
        };
        let r = robot_grasp(&identity, [0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2);
        assert_eq!(r.position, [0.1, 0.0, 1.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = r.quaternion;
        assert!(
            (q[2] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12,
            "{q:?}"
        );
    }
}
