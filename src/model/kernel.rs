//! Gaussian kernels on neutral faces (DESIGN §5).
