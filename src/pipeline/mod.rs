//! The staged thread pipeline.
