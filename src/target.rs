//! The target file (`.fatt`).
