//! A reference neutral 66-point face shape: the default template mean shape and mesh until a trained
//! model brings its own.

use crate::Point;

/// The reference neutral shape, in a frame about 1 unit across (centred at the origin).
pub fn neutral_66() -> Vec<Point> {
    unimplemented!("geometry helper")
}
