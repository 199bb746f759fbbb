//! The regressions (DESIGN §5).
