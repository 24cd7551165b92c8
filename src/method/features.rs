//! Features of the 18-D world state that preconditions, failure modes and recoveries are learned
//! over. They are expressed relative to the handle, in the door frame, so that what is learned
//! at one door placement holds at another: the TCP's offset from the handle, the finger opening,
//! the handle and hinge angles and the TCP's roll about the door normal.

use crate::method::gaussian::DensityError;
use crate::robot::world::{self, WorldState};
use nalgebra::{DVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Dimension of [`features`].
pub const DIM: usize = 7;

/// Names of the feature dimensions.
pub const NAMES: [&str; DIM] = [
    "tcp_from_handle_x",
    "tcp_from_handle_y",
    "tcp_from_handle_z",
    "gripper",
    "handle_angle",
    "hinge_angle",
    "tcp_roll",
];

/// Where the TCP's offset from the handle (3-D), the finger opening and the TCP's roll sit.
pub const TCP_OFFSET: usize = 0;
pub const GRIPPER: usize = 3;
pub const TCP_ROLL: usize = 6;

/// Smallest spread each feature is scaled by: below the resolution of the simulation's contacts
/// and of perception, differences carry no information (5 mm, 2 mm of finger opening, 0.02 rad).
pub const RESOLUTION: [f64; DIM] = [0.005, 0.005, 0.005, 0.002, 0.02, 0.02, 0.02];

/// The door frame's rotation at the state's door yaw (x along the door, y up, z into it).
pub fn door_rotation(yaw: f64) -> UnitQuaternion<f64> {
    let facing = UnitQuaternion::from_basis_unchecked(&[Vector3::y(), Vector3::z(), Vector3::x()]);
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * facing
}

/// The learning features of a world state.
pub fn features(s: &WorldState) -> DVector<f64> {
    let tcp = Vector3::from(s.tcp());
    let handle = Vector3::from(s.handle());
    let d = door_rotation(s.0[world::DOOR_YAW]).inverse() * (tcp - handle);
    DVector::from_vec(vec![
        d.x,
        d.y,
        d.z,
        s.gripper(),
        s.handle_angle(),
        s.hinge_angle(),
        s.0[world::TCP_ROLL],
    ])
}

/// Per-dimension standardisation (zero mean, unit variance), fitted on data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standardizer {
    pub mean: Vec<f64>,
    pub scale: Vec<f64>,
}

impl Standardizer {
    /// Fits on `data`; no dimension is scaled by less than its `resolution`.
    pub fn fit(data: &[DVector<f64>], resolution: &[f64]) -> Result<Self, DensityError> {
        let Some(first) = data.first() else {
            return Err(DensityError::Empty);
        };
        let d = first.len();
        if resolution.len() != d {
            return Err(DensityError::Dimension {
                expected: d,
                found: resolution.len(),
            });
        }
        let n = data.len() as f64;
        let mut mean = vec![0.0; d];
        for (i, x) in data.iter().enumerate() {
            if x.len() != d {
                return Err(DensityError::Dimension {
                    expected: d,
                    found: x.len(),
                });
            }
            if x.iter().any(|v| !v.is_finite()) {
                return Err(DensityError::NonFinite { point: i });
            }
            for k in 0..d {
                mean[k] += x[k] / n;
            }
        }
        let mut scale = vec![0.0; d];
        for x in data {
            for k in 0..d {
                scale[k] += (x[k] - mean[k]).powi(2) / n;
            }
        }
        for (s, r) in scale.iter_mut().zip(resolution) {
            *s = s.sqrt().max(*r);
        }
        Ok(Standardizer { mean, scale })
    }

    pub fn apply(&self, x: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(
            x.len(),
            x.iter()
                .enumerate()
                .map(|(k, v)| (v - self.mean[k]) / self.scale[k]),
        )
    }

    /// The inverse of [`Standardizer::apply`].
    pub fn invert(&self, z: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(
            z.len(),
            z.iter()
                .enumerate()
                .map(|(k, v)| self.mean[k] + v * self.scale[k]),
        )
    }

    /// Whether the fitted values are usable (finite, positive scales, matching lengths).
    pub fn is_valid(&self, dim: usize) -> bool {
        self.mean.len() == dim
            && self.scale.len() == dim
            && self.mean.iter().all(|m| m.is_finite())
            && self.scale.iter().all(|s| s.is_finite() && *s > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tcp_offset_is_expressed_in_the_door_frame() {
        let mut s = WorldState([0.0; world::DIM]);
        // Door turned by 0.1 rad; TCP 5 cm in front of the handle along the door normal.
        let yaw = 0.1;
        s.0[world::DOOR_YAW] = yaw;
        s.0[world::HANDLE..world::HANDLE + 3].copy_from_slice(&[0.6, 0.0, 0.8]);
        let normal = door_rotation(yaw) * Vector3::z();
        let tcp = Vector3::new(0.6, 0.0, 0.8) - 0.05 * normal;
        s.0[world::TCP..world::TCP + 3].copy_from_slice(tcp.as_slice());
        let f = features(&s);
        assert!(f[0].abs() < 1e-12 && f[1].abs() < 1e-12, "{f}");
        assert!((f[2] + 0.05).abs() < 1e-12, "{f}");
    }

    #[test]
    fn standardizer_gives_zero_mean_unit_variance() {
        let data: Vec<DVector<f64>> = (0..10)
            .map(|i| DVector::from_vec(vec![i as f64, 3.0]))
            .collect();
        let st = Standardizer::fit(&data, &[0.1, 0.5]).unwrap();
        let z: Vec<DVector<f64>> = data.iter().map(|x| st.apply(x)).collect();
        let mean: f64 = z.iter().map(|x| x[0]).sum::<f64>() / 10.0;
        let var: f64 = z.iter().map(|x| x[0] * x[0]).sum::<f64>() / 10.0;
        assert!(mean.abs() < 1e-12 && (var - 1.0).abs() < 1e-12);
        assert!((st.invert(&z[7]) - &data[7]).norm() < 1e-12);
        assert_eq!(
            st.scale[1], 0.5,
            "a constant dimension is scaled by its resolution"
        );
    }
}
