//! Synthetic faces: a renderer driven by landmarks, used for the samples, the demo and the tests.
