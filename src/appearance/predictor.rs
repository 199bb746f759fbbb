//! The personalized appearance predictor of a target: y_Δ = B_t (A_tᵀ Δx).

/// B_t (d×k) and A_t (v×k), column-major. A zero rank (k = 0) is "direct warp": no change.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Predictor {
    pub d: usize,
    pub v: usize,
    pub k: usize,
    /// d×k, column-major.
    pub b: Vec<f32>,
    /// v×k, column-major.
    pub a: Vec<f32>,
}

impl Predictor {
    /// The direct-warp predictor (no appearance change).
    pub fn zero(d: usize, v: usize) -> Predictor {
        Predictor { d, v, k: 0, b: Vec::new(), a: Vec::new() }
    }

    pub fn is_zero(&self) -> bool {
        self.k == 0
    }

    /// y_Δ = B (Aᵀ Δx): `dx` has v values (template-normalized shape change, x0,y0,x1,y1,…), `out` d.
    /// `scratch` holds k values. Allocates nothing.
    pub fn predict(&self, dx: &[f64], scratch: &mut Vec<f32>, out: &mut [f32]) {
        let _ = (dx, scratch, out);
        unimplemented!("appearance helper")
    }
}
