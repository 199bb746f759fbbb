//! Privacy fails closed (DESIGN §8).
