//! The face mesh: a Delaunay triangulation (spade) of a reference neutral shape, whose topology is
//! shared by every face (triangle j is the same three landmarks everywhere).

use crate::Point;

use super::GeometryError;

/// Triangles over the 66 landmarks, and which of them are inside the inner-lip polygon.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mesh {
    /// Landmark indices of each triangle, counter-clockwise on the reference shape (y down).
    pub triangles: Vec<[usize; 3]>,
    /// `mouth[j]` is true when triangle j lies inside the inner lips (points 60..=65).
    pub mouth: Vec<bool>,
}

impl Mesh {
    /// Triangulates a reference (neutral) 66-point shape.
    pub fn from_shape(shape: &[Point]) -> Result<Mesh, GeometryError> {
        let _ = shape;
        unimplemented!("geometry helper")
    }

    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }
}
