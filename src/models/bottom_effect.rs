//! Bottom-effect corrections for a thin sample of thickness h on a rigid
//! support: the elastic force is multiplied by a polynomial in
//! χ = √(R·δ)/h. The paper (Abuhattum et al. 2022) names this as future
//! work; `model.md` §4.5 decides the coefficients.

use serde::{Deserialize, Serialize};

/// Which published correction, and the sample thickness.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BottomEffect {
    /// Garcia & Garcia 2018 (paraboloid):
    /// 1 + 1.133χ + 1.497χ² + 1.469χ³ + 0.755χ⁴.
    GarciaGarcia2018 {
        /// Sample thickness in m.
        thickness: f64,
    },
    /// Dimitriadis et al. 2002 (bonded sample, ν = 0.5):
    /// 1 + 1.133χ + 1.283χ² + 0.769χ³ + 0.0975χ⁴.
    Dimitriadis2002 {
        /// Sample thickness in m.
        thickness: f64,
    },
}

impl BottomEffect {
    /// Sample thickness in m.
    pub fn thickness(self) -> f64 {
        match self {
            BottomEffect::GarciaGarcia2018 { thickness }
            | BottomEffect::Dimitriadis2002 { thickness } => thickness,
        }
    }

    /// Short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            BottomEffect::GarciaGarcia2018 { .. } => "garcia_garcia_2018",
            BottomEffect::Dimitriadis2002 { .. } => "dimitriadis_2002",
        }
    }

    fn chi(self, delta: f64, radius: f64) -> f64 {
        (radius * delta).sqrt() / self.thickness()
    }

    /// Factor on the elastic force at indentation `delta` (m) for tip
    /// radius `radius` (m).
    ///
    /// ```
    /// use afmfit::models::BottomEffect;
    /// let b = BottomEffect::GarciaGarcia2018 { thickness: 1e-6 };
    /// assert!((b.elastic_factor(0.0, 2.5e-6) - 1.0).abs() < 1e-15);
    /// ```
    pub fn elastic_factor(self, delta: f64, radius: f64) -> f64 {
        let x = self.chi(delta, radius);
        let c = match self {
            BottomEffect::GarciaGarcia2018 { .. } => [1.133, 1.497, 1.469, 0.755],
            BottomEffect::Dimitriadis2002 { .. } => [1.133, 1.283, 0.769, 0.0975],
        };
        1.0 + x * (c[0] + x * (c[1] + x * (c[2] + x * c[3])))
    }

    /// First-order factor on the viscous force, 1 + 1.511χ (the paper's
    /// expansion of Garcia & Garcia 2018).
    pub fn viscous_factor(self, delta: f64, radius: f64) -> f64 {
        1.0 + 1.511 * self.chi(delta, radius)
    }
}
