//! The canonical frame: metres, Y up, facing +Z, feet on `y = 0`, a canonical height.

use super::{MeshError, bounds};
use glam::{DMat3, DVec3};
use std::str::FromStr;

/// Height every character is scaled to before the method sees it, in metres.
pub const CANONICAL_HEIGHT: f64 = 1.7;

/// A signed coordinate axis of a file's frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// +X
    PosX,
    /// -X
    NegX,
    /// +Y
    PosY,
    /// -Y
    NegY,
    /// +Z
    PosZ,
    /// -Z
    NegZ,
}

impl Axis {
    /// The axis as a unit vector of the file's frame.
    pub fn vector(self) -> DVec3 {
        match self {
            Axis::PosX => DVec3::X,
            Axis::NegX => DVec3::NEG_X,
            Axis::PosY => DVec3::Y,
            Axis::NegY => DVec3::NEG_Y,
            Axis::PosZ => DVec3::Z,
            Axis::NegZ => DVec3::NEG_Z,
        }
    }
}

impl FromStr for Axis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "x" | "+x" => Axis::PosX,
            "-x" => Axis::NegX,
            "y" | "+y" => Axis::PosY,
            "-y" => Axis::NegY,
            "z" | "+z" => Axis::PosZ,
            "-z" => Axis::NegZ,
            _ => return Err(format!("{s:?} is not an axis (use x, -x, y, -y, z or -z)")),
        })
    }
}

/// Which file axes point up and forward (the way the character faces).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisConvention {
    /// The file's up axis.
    pub up: Axis,
    /// The axis the character faces.
    pub forward: Axis,
}

impl Default for AxisConvention {
    /// glTF's convention (Y up, front along +Z), also the de-facto convention of OBJ exports.
    fn default() -> Self {
        Self {
            up: Axis::PosY,
            forward: Axis::PosZ,
        }
    }
}

impl AxisConvention {
    /// The rotation taking file coordinates to canonical ones (up to +Y, forward to +Z).
    pub fn rotation(&self) -> Result<DMat3, MeshError> {
        let up = self.up.vector();
        let forward = self.forward.vector();
        let right = up.cross(forward);
        if right.length_squared() < 0.5 {
            return Err(MeshError::InvalidOption(format!(
                "up {:?} and forward {:?} must be perpendicular axes",
                self.up, self.forward
            )));
        }
        // Rows are the file-frame images of canonical X, Y, Z.
        Ok(DMat3::from_cols(right, up, forward).transpose())
    }
}

/// A mesh thinner than this share of its size in some direction is flat (0.17 mm on a 1.7 m
/// character).
pub const FLAT_RATIO: f64 = 1e-4;

/// The similarity `p -> scale * rotation * p + translation` into the canonical frame, kept
/// so that results can be taken back to the avatar's own space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalization {
    /// File axes to canonical axes.
    pub rotation: DMat3,
    /// Uniform scale to the canonical height.
    pub scale: f64,
    /// Applied after rotation and scale: centres x and z, puts the feet at `y = 0`.
    pub translation: DVec3,
}

impl Normalization {
    /// The identity map (for data already in the canonical frame).
    pub const IDENTITY: Self = Self {
        rotation: DMat3::IDENTITY,
        scale: 1.0,
        translation: DVec3::ZERO,
    };

    /// Fits the map for `positions` under `convention` so the result is `height` tall.
    pub fn fit(
        positions: &[DVec3],
        convention: AxisConvention,
        height: f64,
    ) -> Result<Self, MeshError> {
        if !(height.is_finite() && height > 0.0) {
            return Err(MeshError::InvalidOption(format!(
                "canonical height must be positive, got {height}"
            )));
        }
        let rotation = convention.rotation()?;
        let rotated: Vec<DVec3> = positions.iter().map(|&p| rotation * p).collect();
        let (lo, hi) = bounds(&rotated).ok_or(MeshError::Empty {
            detail: String::new(),
        })?;
        let extent = hi - lo;
        // Anything below this is a point or a line, not a character (and would overflow the
        // scale); f64 keeps the rest exact from micrometres to kilometres.
        if !(extent.y.is_finite() && extent.y > 0.0 && extent.y >= 1e-9 * extent.max_element()) {
            return Err(MeshError::DegenerateExtent {
                extent: extent.to_array(),
            });
        }
        // A card (every z the same) or a line: nothing for the networks to read as a body.
        let ratio = extent.min_element() / extent.max_element();
        if ratio < FLAT_RATIO {
            return Err(MeshError::Flat {
                extent: extent.to_array(),
                ratio,
            });
        }
        let scale = height / extent.y;
        let centre = (lo + hi) * 0.5 * scale;
        let translation = DVec3::new(-centre.x, -lo.y * scale, -centre.z);
        Ok(Self {
            rotation,
            scale,
            translation,
        })
    }

    /// A file point in the canonical frame.
    pub fn apply_point(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }

    /// A canonical point back in the file's frame.
    pub fn inverse_point(&self, p: DVec3) -> DVec3 {
        self.rotation.transpose() * ((p - self.translation) / self.scale)
    }

    /// A direction (normal, tangent) of the canonical frame back in the file's frame.
    pub fn inverse_direction(&self, d: DVec3) -> DVec3 {
        self.rotation.transpose() * d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_up_file_is_rotated_to_y_up_and_round_trips() {
        let convention = AxisConvention {
            up: Axis::PosZ,
            forward: Axis::NegY,
        };
        let r = convention.rotation().unwrap();
        assert!((r * DVec3::Z - DVec3::Y).length() < 1e-12);
        assert!((r * DVec3::NEG_Y - DVec3::Z).length() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        let pts = [
            DVec3::new(0.0, 0.0, 2.0),
            DVec3::new(1.0, -1.0, 10.0),
            DVec3::new(-3.0, 2.0, 5.0),
        ];
        let n = Normalization::fit(&pts, convention, 1.7).unwrap();
        let mapped: Vec<DVec3> = pts.iter().map(|&p| n.apply_point(p)).collect();
        let (lo, hi) = bounds(&mapped).unwrap();
        assert!((hi.y - lo.y - 1.7).abs() < 1e-12 && lo.y.abs() < 1e-12);
        assert!((lo.x + hi.x).abs() < 1e-12 && (lo.z + hi.z).abs() < 1e-12);
        for (&p, &q) in pts.iter().zip(&mapped) {
            assert!((n.inverse_point(q) - p).length() < 1e-12);
        }
    }

    #[test]
    fn parallel_axes_and_flat_meshes_are_errors() {
        let bad = AxisConvention {
            up: Axis::PosY,
            forward: Axis::NegY,
        };
        assert!(matches!(bad.rotation(), Err(MeshError::InvalidOption(_))));
        let flat = [DVec3::ZERO, DVec3::X, DVec3::Z];
        assert!(matches!(
            Normalization::fit(&flat, AxisConvention::default(), 1.7),
            Err(MeshError::DegenerateExtent { .. })
        ));
        // A card facing forward, every z the same, and one as thin as paper: both flat.
        let card = [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::new(1.0, 1.7, 0.0)];
        let paper = [DVec3::ZERO, DVec3::X, DVec3::new(0.0, 1.7, 5e-5)];
        for flat in [&card[..], &paper[..]] {
            assert!(matches!(
                Normalization::fit(flat, AxisConvention::default(), 1.7),
                Err(MeshError::Flat { .. })
            ));
        }
        // A millimetre of depth on a 1.7 m figure is thin, not flat.
        let thin = [DVec3::ZERO, DVec3::X, DVec3::new(0.0, 1.7, 1e-3)];
        assert!(Normalization::fit(&thin, AxisConvention::default(), 1.7).is_ok());
        assert!("up".parse::<Axis>().is_err());
        assert_eq!("-Z".parse::<Axis>(), Ok(Axis::NegZ));
    }
}
