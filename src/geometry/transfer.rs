//! Shape transfer (Eq. 1–2): the source's per-triangle deformations applied to the target's neutral
//! mesh, solved once per target through the (singular) mesh Laplacian.

use crate::Point;

use super::{GeometryError, Mesh};

/// The per-target factorization of Eq. 2 (the Laplacian's pseudo-inverse), reused every frame.
#[derive(Debug, Clone)]
pub struct ShapeTransfer {
    _private: (),
}

impl ShapeTransfer {
    /// Factors the system for a target's neutral shape on a mesh.
    pub fn new(mesh: &Mesh, target_neutral: &[Point]) -> Result<Self, GeometryError> {
        let _ = (mesh, target_neutral);
        unimplemented!("geometry helper")
    }

    pub fn prepare_source(&self, source_neutral: &[Point]) -> Result<PreparedSource, GeometryError> {
        let _ = source_neutral;
        unimplemented!("geometry helper")
    }

    pub fn transfer_prepared(&self, src: &PreparedSource, source_expr: &[Point], out: &mut Vec<Point>) {
        let _ = (src, source_expr, out);
        unimplemented!("geometry helper")
    }

    /// The target's shape performing the deformation `source_neutral → source_expr` (both in the same
    /// pose-normalized frame). The result's centroid is the target neutral's centroid plus the source's
    /// centroid shift scaled by the ratio of face sizes.
    pub fn transfer(&self, source_neutral: &[Point], source_expr: &[Point]) -> Result<Vec<Point>, GeometryError> {
        let _ = (source_neutral, source_expr);
        unimplemented!("geometry helper")
    }
}

/// A source neutral's precomputed inverses.
#[derive(Debug, Clone)]
pub struct PreparedSource {
    _private: (),
}
