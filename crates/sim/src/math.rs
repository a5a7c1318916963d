//! Small f64 rigid-transform maths for kinematics (rapier works in f32; kinematics and the
//! supervisor work in f64 so forward kinematics is exact to the printed digits).

use serde::{Deserialize, Serialize};

/// A 3-vector.
pub type V3 = [f64; 3];

/// Adds two vectors.
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// Subtracts `b` from `a`.
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// Scales a vector.
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// Dot product.
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// Cross product.
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// Euclidean norm.
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

pub use planguard_util::wrap_angle;

/// A 3x3 rotation matrix, row-major.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mat3(pub [[f64; 3]; 3]);

impl Mat3 {
    /// The identity rotation.
    pub const IDENTITY: Mat3 = Mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// Rotation by `angle` about a unit `axis` (Rodrigues).
    pub fn from_axis_angle(axis: V3, angle: f64) -> Mat3 {
        let n = norm(axis);
        if n < 1e-12 {
            return Mat3::IDENTITY;
        }
        let [x, y, z] = scale(axis, 1.0 / n);
        let (s, c) = angle.sin_cos();
        let t = 1.0 - c;
        Mat3([
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ])
    }

    /// URDF roll-pitch-yaw (fixed axes x, y, z): R = Rz(yaw) Ry(pitch) Rx(roll).
    pub fn from_rpy(r: f64, p: f64, y: f64) -> Mat3 {
        let rx = Mat3::from_axis_angle([1.0, 0.0, 0.0], r);
        let ry = Mat3::from_axis_angle([0.0, 1.0, 0.0], p);
        let rz = Mat3::from_axis_angle([0.0, 0.0, 1.0], y);
        rz.mul(&ry).mul(&rx)
    }

    /// Rotation about z.
    pub fn rot_z(yaw: f64) -> Mat3 {
        Mat3::from_axis_angle([0.0, 0.0, 1.0], yaw)
    }

    /// Matrix product.
    pub fn mul(&self, o: &Mat3) -> Mat3 {
        let a = &self.0;
        let b = &o.0;
        let mut m = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
            }
        }
        Mat3(m)
    }

    /// Matrix-vector product.
    pub fn apply(&self, v: V3) -> V3 {
        [dot(self.0[0], v), dot(self.0[1], v), dot(self.0[2], v)]
    }

    /// Transpose (= inverse for rotations).
    pub fn transpose(&self) -> Mat3 {
        let m = self.0;
        Mat3([
            [m[0][0], m[1][0], m[2][0]],
            [m[0][1], m[1][1], m[2][1]],
            [m[0][2], m[1][2], m[2][2]],
        ])
    }

    /// Column `j` (the image of basis vector j).
    pub fn col(&self, j: usize) -> V3 {
        [self.0[0][j], self.0[1][j], self.0[2][j]]
    }

    /// Builds a rotation from its three columns.
    pub fn from_cols(a: V3, b: V3, c: V3) -> Mat3 {
        Mat3([[a[0], b[0], c[0]], [a[1], b[1], c[1]], [a[2], b[2], c[2]]])
    }

    /// Rotation vector (axis * angle) of this rotation, used as an orientation error.
    pub fn log(&self) -> V3 {
        let m = self.0;
        let tr = m[0][0] + m[1][1] + m[2][2];
        let c = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0);
        let angle = c.acos();
        let v = [m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]];
        if angle < 1e-9 {
            return scale(v, 0.5);
        }
        let s = angle.sin();
        if s.abs() < 1e-6 {
            // Near pi: take the axis from the diagonal.
            let x = ((m[0][0] + 1.0) / 2.0).max(0.0).sqrt();
            let y = ((m[1][1] + 1.0) / 2.0)
                .max(0.0)
                .sqrt()
                .copysign(m[0][1] + m[1][0]);
            let z = ((m[2][2] + 1.0) / 2.0)
                .max(0.0)
                .sqrt()
                .copysign(m[0][2] + m[2][0]);
            return scale([x, y, z], angle);
        }
        scale(v, angle / (2.0 * s))
    }

    /// Yaw of the x axis projected on the ground plane.
    pub fn yaw(&self) -> f64 {
        self.0[1][0].atan2(self.0[0][0])
    }

    /// URDF roll-pitch-yaw of this rotation (the inverse of [`Mat3::from_rpy`]), for printing
    /// poses: pitch in [-pi/2, pi/2]; at pitch = +-pi/2 roll and yaw are not unique.
    pub fn to_rpy(&self) -> V3 {
        let r = self.0;
        let pitch = (-r[2][0]).clamp(-1.0, 1.0).asin();
        let roll = r[2][1].atan2(r[2][2]);
        let yaw = r[1][0].atan2(r[0][0]);
        [roll, pitch, yaw]
    }

    /// Unit quaternion `[x, y, z, w]` of this rotation with `w >= 0` (ROS's order), so a pose
    /// can be pasted into tools that take quaternions. Shepperd's method: the largest of the
    /// four squared components is taken first, which keeps it exact near 180 degrees.
    pub fn to_quaternion(&self) -> [f64; 4] {
        let m = self.0;
        let tr = m[0][0] + m[1][1] + m[2][2];
        let q = if tr >= m[0][0].max(m[1][1]).max(m[2][2]) {
            let w = (1.0 + tr).max(0.0).sqrt() / 2.0;
            let f = 0.25 / w;
            [
                (m[2][1] - m[1][2]) * f,
                (m[0][2] - m[2][0]) * f,
                (m[1][0] - m[0][1]) * f,
                w,
            ]
        } else if m[0][0] >= m[1][1] && m[0][0] >= m[2][2] {
            let x = (1.0 + 2.0 * m[0][0] - tr).max(0.0).sqrt() / 2.0;
            let f = 0.25 / x;
            [
                x,
                (m[0][1] + m[1][0]) * f,
                (m[0][2] + m[2][0]) * f,
                (m[2][1] - m[1][2]) * f,
            ]
        } else if m[1][1] >= m[2][2] {
            let y = (1.0 + 2.0 * m[1][1] - tr).max(0.0).sqrt() / 2.0;
            let f = 0.25 / y;
            [
                (m[0][1] + m[1][0]) * f,
                y,
                (m[1][2] + m[2][1]) * f,
                (m[0][2] - m[2][0]) * f,
            ]
        } else {
            let z = (1.0 + 2.0 * m[2][2] - tr).max(0.0).sqrt() / 2.0;
            let f = 0.25 / z;
            [
                (m[0][2] + m[2][0]) * f,
                (m[1][2] + m[2][1]) * f,
                z,
                (m[1][0] - m[0][1]) * f,
            ]
        };
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let s = if q[3] < 0.0 { -1.0 / n } else { 1.0 / n };
        [q[0] * s, q[1] * s, q[2] * s, q[3] * s]
    }

    /// Angle (rad) of the rotation taking `self` to `o`: how far apart two orientations are.
    /// atan2 of the sine and cosine parts is exact at every angle (acos of the trace alone
    /// loses half the digits near zero).
    pub fn angle_to(&self, o: &Mat3) -> f64 {
        let m = self.transpose().mul(o).0;
        let v = [m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]];
        (norm(v) / 2.0).atan2((m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0)
    }
}

/// A rigid transform: rotation then translation (`p' = R p + t`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Iso3 {
    /// Rotation part.
    pub rot: Mat3,
    /// Translation part.
    pub trans: V3,
}

impl Iso3 {
    /// The identity transform.
    pub const IDENTITY: Iso3 = Iso3 {
        rot: Mat3::IDENTITY,
        trans: [0.0; 3],
    };

    /// Builds a transform.
    pub fn new(rot: Mat3, trans: V3) -> Iso3 {
        Iso3 { rot, trans }
    }

    /// Composition `self * o` (apply `o` first).
    pub fn mul(&self, o: &Iso3) -> Iso3 {
        Iso3 {
            rot: self.rot.mul(&o.rot),
            trans: add(self.rot.apply(o.trans), self.trans),
        }
    }

    /// Transforms a point.
    pub fn apply(&self, p: V3) -> V3 {
        add(self.rot.apply(p), self.trans)
    }

    /// Inverse transform.
    pub fn inverse(&self) -> Iso3 {
        let rt = self.rot.transpose();
        Iso3 {
            rot: rt,
            trans: scale(rt.apply(self.trans), -1.0),
        }
    }

    /// A planar pose (x, y, yaw) lifted to 3D at height z.
    pub fn planar(x: f64, y: f64, yaw: f64, z: f64) -> Iso3 {
        Iso3::new(Mat3::rot_z(yaw), [x, y, z])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_and_log_roundtrip() {
        let r = Mat3::from_rpy(0.3, -0.2, 1.1);
        let v = r.log();
        let r2 = Mat3::from_axis_angle(v, norm(v));
        for i in 0..3 {
            for j in 0..3 {
                assert!((r.0[i][j] - r2.0[i][j]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn to_rpy_inverts_from_rpy_and_the_quaternion_rotates_the_same() {
        for (r, p, y) in [
            (0.3, -0.2, 1.1),
            (-2.9, 1.2, -3.0),
            (0.0, 0.0, 3.1),
            (3.1, 0.1, 0.0),
        ] {
            let m = Mat3::from_rpy(r, p, y);
            let [r2, p2, y2] = m.to_rpy();
            assert!(Mat3::from_rpy(r2, p2, y2).angle_to(&m) < 1e-12);
            assert!((r2 - r).abs() < 1e-12 && (p2 - p).abs() < 1e-12 && (y2 - y).abs() < 1e-12);
            let [qx, qy, qz, qw] = m.to_quaternion();
            assert!(qw >= 0.0);
            let angle = 2.0 * qw.clamp(-1.0, 1.0).acos();
            let axis = [qx, qy, qz];
            assert!(Mat3::from_axis_angle(axis, angle).angle_to(&m) < 1e-9);
        }
        // A different rotation is measurably apart.
        let a = Mat3::from_rpy(0.3, -0.2, 1.1);
        assert!((a.angle_to(&Mat3::from_rpy(0.3, -0.2, 1.101)) - 0.001).abs() < 1e-9);
        assert!((a.angle_to(&a.mul(&Mat3::rot_z(3.0))) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn inverse_composes_to_identity() {
        let t = Iso3::new(Mat3::from_rpy(0.1, 0.2, 0.3), [1.0, -2.0, 0.5]);
        let i = t.mul(&t.inverse());
        assert!(norm(i.trans) < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
    }
}
