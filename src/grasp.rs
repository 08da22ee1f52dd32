//! Planar grasp geometry: the (x, y, angle, opening, jaw) grasp and its four-corner rectangle.
//!
//! Conventions follow the reference pipelines (docs/protocol.md): x is the column and y the row
//! of the image, y pointing down; the angle is in radians in (-pi/2, pi/2], positive anticlockwise as the image
//! is displayed, and is taken from the vector corner 0 -> corner 1 as
//! `((atan2(-dy, dx) + pi/2) mod pi) - pi/2`. Corner 0 -> 1 runs along the gripper's closing direction, so
//! the opening is |c1 - c0| and the jaw size |c2 - c1|. Angles are compared modulo pi, as the reference
//! evaluation does: a grasp and the same grasp turned half a turn are one grasp.
//!
//! A grasp turned into a rectangle and back gives the same grasp (up to rounding), except that an angle of
//! exactly -pi/2 comes back as -pi/2 (the wrap keeps it there; a half-open interval does not matter for the
//! metric, which compares modulo pi).

use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// A point in image pixels: `x` = column, `y` = row.
pub type Point = [f64; 2];

/// A grasp in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grasp {
    /// Column of the centre.
    pub x: f64,
    /// Row of the centre.
    pub y: f64,
    /// Radians, anticlockwise as displayed, in (-pi/2, pi/2].
    pub angle: f64,
    /// Gripper opening: length along the closing direction (the CSV's `width`).
    #[serde(rename = "width")]
    pub opening: f64,
    /// Jaw size: length across the closing direction (the CSV's `height`).
    #[serde(rename = "height")]
    pub jaw: f64,
}

/// A grasp rectangle as four corners; corner 0 -> 1 runs along the closing direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub corners: [Point; 4],
}

/// Wraps an angle into [-pi/2, pi/2) the way the reference does: `((a + pi/2) mod pi) - pi/2`,
/// with the modulo of Python (the result of `mod` has the sign of the divisor).
pub fn wrap_angle(angle: f64) -> f64 {
    py_mod(angle + FRAC_PI_2, PI) - FRAC_PI_2
}

/// The absolute difference of two angles modulo pi, in [0, pi/2].
pub fn angle_difference(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

/// Python's float `%` for a positive divisor: the result lies in [0, m).
fn py_mod(v: f64, m: f64) -> f64 {
    let r = v % m;
    if r != 0.0 && (r < 0.0) != (m < 0.0) {
        r + m
    } else {
        r
    }
}

impl Grasp {
    /// The four corners, as the reference's `Grasp.as_gr` lays them out: the jaw centres are
    /// centre -/+ (opening/2)(cos a, -sin a) and each corner is a jaw centre -/+ (jaw/2)(sin a, cos a).
    pub fn to_rect(&self) -> Rect {
        let (s, c) = self.angle.sin_cos();
        let half_open = self.opening / 2.0;
        let half_jaw = self.jaw / 2.0;
        let p1 = [self.x - half_open * c, self.y + half_open * s];
        let p2 = [self.x + half_open * c, self.y - half_open * s];
        let across = [half_jaw * s, half_jaw * c];
        Rect {
            corners: [
                [p1[0] - across[0], p1[1] - across[1]],
                [p2[0] - across[0], p2[1] - across[1]],
                [p2[0] + across[0], p2[1] + across[1]],
                [p1[0] + across[0], p1[1] + across[1]],
            ],
        }
    }
}

impl Rect {
    /// The rectangle angle from corner 0 -> 1, per the protocol's convention.
    pub fn angle(&self) -> f64 {
        let [c0, c1, ..] = self.corners;
        let dx = c1[0] - c0[0];
        let dy = c1[1] - c0[1];
        wrap_angle((-dy).atan2(dx))
    }

    /// Mean of the four corners.
    pub fn center(&self) -> Point {
        let mut sum = [0.0, 0.0];
        for p in &self.corners {
            sum[0] += p[0];
            sum[1] += p[1];
        }
        [sum[0] / 4.0, sum[1] / 4.0]
    }

    /// |c1 - c0|: the gripper opening.
    pub fn opening(&self) -> f64 {
        distance(self.corners[0], self.corners[1])
    }

    /// |c2 - c1|: the jaw size.
    pub fn jaw(&self) -> f64 {
        distance(self.corners[1], self.corners[2])
    }

    /// The grasp this rectangle describes.
    pub fn to_grasp(&self) -> Grasp {
        let [x, y] = self.center();
        Grasp {
            x,
            y,
            angle: self.angle(),
            opening: self.opening(),
            jaw: self.jaw(),
        }
    }

    /// Every corner coordinate rounded half to even, as Python's `round` does in the reference Cornell reader.
    pub fn rounded(&self) -> Rect {
        Rect {
            corners: self
                .corners
                .map(|[x, y]| [x.round_ties_even(), y.round_ties_even()]),
        }
    }

    /// Every corner coordinate truncated toward zero, as numpy's `astype(int)` (the reference's
    /// `GraspRectangle.rotate` and `zoom` end with it, so its test-time Jacquard truths are integers).
    pub fn truncated(&self) -> Rect {
        Rect {
            corners: self.corners.map(|[x, y]| [x.trunc(), y.trunc()]),
        }
    }

    /// The same rectangle moved by (dx, dy).
    pub fn translated(&self, dx: f64, dy: f64) -> Rect {
        Rect {
            corners: self.corners.map(|[x, y]| [x + dx, y + dy]),
        }
    }

    /// The same rectangle with every coordinate multiplied by `factor` (resizing an image).
    pub fn scaled(&self, factor: f64) -> Rect {
        Rect {
            corners: self.corners.map(|[x, y]| [x * factor, y * factor]),
        }
    }

    /// True when every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.corners.iter().flatten().all(|v| v.is_finite())
    }
}

fn distance(a: Point, b: Point) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn horizontal_rect_has_zero_angle() {
        let r = Rect {
            corners: [[0.0, 0.0], [10.0, 0.0], [10.0, 4.0], [0.0, 4.0]],
        };
        assert!(close(r.angle(), 0.0));
        assert!(close(r.opening(), 10.0));
        assert!(close(r.jaw(), 4.0));
        assert_eq!(r.center(), [5.0, 2.0]);
    }

    #[test]
    fn up_right_vector_is_positive_angle() {
        // corner 1 is up and to the right on screen (y smaller): anticlockwise as displayed, +45 degrees.
        let r = Rect {
            corners: [[0.0, 0.0], [1.0, -1.0], [2.0, 0.0], [1.0, 1.0]],
        };
        assert!(close(r.angle(), PI / 4.0));
    }

    #[test]
    fn vertical_vector_wraps_to_minus_half_pi() {
        let r = Rect {
            corners: [[0.0, 0.0], [0.0, -5.0], [1.0, -5.0], [1.0, 0.0]],
        };
        assert!(close(r.angle(), -FRAC_PI_2));
        let down = Rect {
            corners: [[0.0, 0.0], [0.0, 5.0], [1.0, 5.0], [1.0, 0.0]],
        };
        assert!(close(down.angle(), -FRAC_PI_2));
    }

    #[test]
    fn angle_difference_is_modulo_pi() {
        assert!(close(angle_difference(0.1, 0.1 + PI), 0.0));
        assert!(close(angle_difference(1.5, -1.5), PI - 3.0));
        assert!(close(angle_difference(0.0, FRAC_PI_2), FRAC_PI_2));
        assert!(close(angle_difference(0.3, -0.2), 0.5));
    }

    #[test]
    fn grasp_rect_round_trip() {
        for &angle in &[0.0, 0.4, -1.2, 1.5, -0.7] {
            let g = Grasp {
                x: 100.0,
                y: 80.0,
                angle,
                opening: 40.0,
                jaw: 20.0,
            };
            let back = g.to_rect().to_grasp();
            assert!(close(back.x, g.x) && close(back.y, g.y));
            assert!(close(back.opening, 40.0) && close(back.jaw, 20.0));
            assert!(
                close(angle_difference(back.angle, angle), 0.0),
                "{angle} -> {}",
                back.angle
            );
        }
    }

    #[test]
    fn rounding_is_half_to_even() {
        let r = Rect {
            corners: [[0.5, 1.5], [2.5, 3.5], [-0.5, -1.5], [268.5, 269.5]],
        };
        assert_eq!(
            r.rounded().corners,
            [[0.0, 2.0], [2.0, 4.0], [-0.0, -2.0], [268.0, 270.0]]
        );
    }
}
