//! Provides image error metrics against a reference: pbrt-v4's MRSE, RMSE and relMSE.

/// Epsilon of [`Errors::relmse`] (Rousselle et al.'s 1e-2).
pub const RELMSE_EPSILON: f64 = 1e-2;

/// Errors of one image against a reference.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Errors {
    /// Mean relative squared error, per channel (v - r)^2 / (r + 0.01)^2, mean over pixels and
    /// channels (pbrt-v4's `imgtool diff --metric MRSE`).
    pub mrse: f64,
    /// Root mean squared error over pixels and channels.
    pub rmse: f64,
    /// Relative MSE, (v - r)^2 / (r^2 + eps) with eps = [`RELMSE_EPSILON`], mean over pixels
    /// and channels.
    pub relmse: f64,
}

/// The errors of `image` against `reference` (same length, RGB).
pub fn errors(image: impl Iterator<Item = [f32; 3]>, reference: &[[f32; 3]]) -> Errors {
    let (mut mrse, mut mse, mut rel, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for (v, r) in image.zip(reference) {
        for c in 0..3 {
            let (v, r) = (f64::from(v[c]), f64::from(r[c]));
            let d2 = (v - r) * (v - r);
            mrse += d2 / ((r + 0.01) * (r + 0.01));
            mse += d2;
            rel += d2 / (r * r + RELMSE_EPSILON);
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    Errors {
        mrse: mrse / n,
        rmse: (mse / n).sqrt(),
        relmse: rel / n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_of_known_images() {
        let r = vec![[1.0f32, 1.0, 1.0]; 4];
        assert_eq!(errors(r.iter().copied(), &r), Errors::default());
        let v = vec![[2.0f32, 1.0, 1.0]; 4];
        let e = errors(v.into_iter(), &r);
        assert!((e.rmse - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((e.mrse - 1.0 / 1.01f64.powi(2) / 3.0).abs() < 1e-12);
        assert!((e.relmse - 1.0 / 1.01 / 3.0).abs() < 1e-12);
    }
}
