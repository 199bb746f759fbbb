//! Compositing (DESIGN §6): the target's photo warped triangle by triangle into the frame at the
//! transferred shape, plus the predicted luminance change, feathered into the frame, with the mouth
//! interior taken from the source and the skin colour adapted; and obscuring for frames that cannot
//! be replaced (DESIGN §8).

use crate::Point;

/// Placeholder until the appearance helper fills this module in.
pub fn placeholder(_: &[Point]) {}
