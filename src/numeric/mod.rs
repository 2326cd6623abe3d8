//! Small numerical helpers shared by the algorithms: interpolation, the Cholesky solve of the
//! fits and error measures.

pub mod cholesky;
pub mod spline;

/// Mean of a slice (NaN for an empty one).
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Population variance of a slice.
pub fn variance(v: &[f64]) -> f64 {
    let m = mean(v);
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64
}

/// Normalised mean squared error: mean of `err²` divided by the variance of `reference`
/// (the metric of the paper's Table V). Infinite for a constant reference with any error.
pub fn nmse(err: &[f64], reference: &[f64]) -> f64 {
    let mse = err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64;
    let var = variance(reference);
    if mse == 0.0 {
        0.0
    } else {
        mse / var
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn nmse_is_mse_over_variance() {
        let r = [1.0, 2.0, 3.0, 4.0];
        let e = [0.5, -0.5, 0.5, -0.5];
        assert!((super::nmse(&e, &r) - 0.25 / 1.25).abs() < 1e-15);
        assert_eq!(super::nmse(&[0.0; 4], &[1.0; 4]), 0.0);
    }
}
