//! A 3 × 4 affine map (rotation, scale, translation): what Collada node
//! transforms compose to and URDF origins are folded into.

use std::ops::Mul;

use selfsense_body::math::Pose;

/// `y = M x + t`, stored as three rows `[m0, m1, m2, t]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine([[f64; 4]; 3]);

impl Affine {
    /// The identity.
    pub const IDENTITY: Self = Self([
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]);

    /// From three rows `[m0, m1, m2, t]`.
    pub fn from_rows(rows: [[f64; 4]; 3]) -> Self {
        Self(rows)
    }

    /// A scale along each axis.
    pub fn scale(s: [f64; 3]) -> Self {
        Self([
            [s[0], 0.0, 0.0, 0.0],
            [0.0, s[1], 0.0, 0.0],
            [0.0, 0.0, s[2], 0.0],
        ])
    }

    /// A rotation about `axis` (need not be unit) by `angle_rad`.
    pub fn rotation(axis: [f64; 3], angle_rad: f64) -> Self {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        if n < 1e-12 {
            return Self::IDENTITY;
        }
        let [x, y, z] = axis.map(|a| a / n);
        let (s, c) = angle_rad.sin_cos();
        let t = 1.0 - c;
        Self([
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y, 0.0],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x, 0.0],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c, 0.0],
        ])
    }

    /// A rigid pose.
    pub fn from_pose(p: &Pose) -> Self {
        let r = p.rotation.0;
        let t = p.translation;
        Self([
            [r[0][0], r[0][1], r[0][2], t.x],
            [r[1][0], r[1][1], r[1][2], t.y],
            [r[2][0], r[2][1], r[2][2], t.z],
        ])
    }

    /// Maps a point.
    pub fn point(&self, p: [f64; 3]) -> [f64; 3] {
        self.0
            .map(|r| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3])
    }

    /// The determinant of the linear part (negative: the map mirrors, and
    /// triangles must be turned over to stay counter-clockwise).
    pub fn determinant(&self) -> f64 {
        let m = &self.0;
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    }
}

impl Mul for Affine {
    type Output = Self;

    /// `a_from_b * b_from_c = a_from_c`.
    fn mul(self, o: Self) -> Self {
        let (a, b) = (&self.0, &o.0);
        Self(std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                let mut v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
                if j == 3 {
                    v += a[i][3];
                }
                v
            })
        }))
    }
}
