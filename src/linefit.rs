//! Straight-line least squares, y = mean_y + slope·(x − mean_x), for the
//! small line fits of preprocessing (velocity, baseline tilt) and of the
//! force-jump estimator.

/// A fitted line and the sums its uncertainty needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// Number of points.
    pub n: usize,
    /// Mean of x.
    pub mean_x: f64,
    /// Mean of y.
    pub mean_y: f64,
    /// Slope dy/dx.
    pub slope: f64,
    /// Σ(x − mean_x)².
    pub sxx: f64,
}

impl Line {
    /// Fits `y` against `x` (equal lengths, at least 2 points with spread in x).
    ///
    /// ```
    /// let l = afmfit::linefit::Line::fit(&[0.0, 1.0, 2.0], &[1.0, 3.0, 5.0]).unwrap();
    /// assert!((l.slope - 2.0).abs() < 1e-12 && (l.at(0.0) - 1.0).abs() < 1e-12);
    /// ```
    pub fn fit(x: &[f64], y: &[f64]) -> Option<Line> {
        let n = x.len().min(y.len());
        if n < 2 {
            return None;
        }
        let nf = n as f64;
        let mean_x = x[..n].iter().sum::<f64>() / nf;
        let mean_y = y[..n].iter().sum::<f64>() / nf;
        let sxx: f64 = x[..n].iter().map(|v| (v - mean_x).powi(2)).sum();
        let sxy: f64 = x[..n]
            .iter()
            .zip(&y[..n])
            .map(|(a, b)| (a - mean_x) * (b - mean_y))
            .sum();
        let slope = sxy / sxx;
        (sxx > 0.0 && slope.is_finite()).then_some(Line {
            n,
            mean_x,
            mean_y,
            slope,
            sxx,
        })
    }

    /// The line's value at `x`.
    pub fn at(&self, x: f64) -> f64 {
        self.mean_y + self.slope * (x - self.mean_x)
    }

    /// Standard error of [`Line::at`]`(x0)` given the data the line was fitted to.
    pub fn stderr_at(&self, x: &[f64], y: &[f64], x0: f64) -> f64 {
        let ss: f64 = x
            .iter()
            .zip(y)
            .map(|(xi, yi)| (yi - self.at(*xi)).powi(2))
            .sum();
        let nf = self.n as f64;
        let s2 = ss / (nf - 2.0);
        (s2 * (1.0 / nf + (x0 - self.mean_x).powi(2) / self.sxx)).sqrt()
    }
}
