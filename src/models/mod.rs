//! Force laws, one file per model. Every model here is *separable*: for a
//! fixed contact point (and, for KVM, relaxation time) the force is linear in
//! its moduli, so [`crate::fit`] solves for them in closed form.
//!
//! | key | file | force law (δ = indentation in m) |
//! |---|---|---|
//! | `hertz_para` | [`hertz_para`] | 4/3 · E/(1−ν²) · √R · δ^{3/2} |
//! | `sneddon_spher_approx` | [`sneddon_spher_approx`] | Hertz × truncated Sneddon series in δ/R |
//! | `sneddon_spher` | [`sneddon_spher`] | exact Sneddon sphere |
//! | `hertz_cone` | [`hertz_cone`] | 2 tan α/π · E/(1−ν²) · δ² |
//! | `hertz_pyr3s` | [`hertz_pyr3s`] | 0.8887 tan α · E/(1−ν²) · δ² |
//! | `ding` | [`ding`] | Hertz × (1 − 0.15 δ/R) |
//! | `kvm` | [`kvm`] | Kelvin-Voigt-Maxwell, Abuhattum et al. 2022 Eq. 3 |
//!
//! Adding a model: one file with its shape function, one variant and one
//! line in each `match` of [`ModelKind`].

pub mod bottom_effect;
pub mod ding;
pub mod hertz_cone;
pub mod hertz_para;
pub mod hertz_pyr3s;
pub mod kvm;
pub mod sneddon_spher;
pub mod sneddon_spher_approx;

pub use bottom_effect::BottomEffect;

use serde::{Deserialize, Serialize};

/// The models afmfit fits, with nanite's keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Paraboloid (Hertz), nanite `hertz_para`.
    HertzPara,
    /// Sphere, truncated Sneddon series, nanite `sneddon_spher_approx`.
    SneddonSpherApprox,
    /// Sphere, exact Sneddon, nanite `sneddon_spher`.
    SneddonSpher,
    /// Cone (Hertz/Love), nanite `hertz_cone`.
    HertzCone,
    /// Three-sided pyramid (Bilodeau), nanite `hertz_pyr3s`.
    HertzPyr3s,
    /// Hertz with the Ding et al. 2017 large-indentation correction.
    Ding,
    /// Kelvin-Voigt-Maxwell explicit model (Abuhattum et al. 2022).
    Kvm,
}

impl ModelKind {
    /// Every model, in the order of the table above.
    pub const ALL: [ModelKind; 7] = [
        ModelKind::HertzPara,
        ModelKind::SneddonSpherApprox,
        ModelKind::SneddonSpher,
        ModelKind::HertzCone,
        ModelKind::HertzPyr3s,
        ModelKind::Ding,
        ModelKind::Kvm,
    ];

    /// The key users type (nanite's where nanite has the model).
    pub fn key(self) -> &'static str {
        match self {
            ModelKind::HertzPara => "hertz_para",
            ModelKind::SneddonSpherApprox => "sneddon_spher_approx",
            ModelKind::SneddonSpher => "sneddon_spher",
            ModelKind::HertzCone => "hertz_cone",
            ModelKind::HertzPyr3s => "hertz_pyr3s",
            ModelKind::Ding => "ding",
            ModelKind::Kvm => "kvm",
        }
    }

    /// True for the viscoelastic model.
    pub fn is_viscoelastic(self) -> bool {
        self == ModelKind::Kvm
    }
}

impl std::fmt::Display for ModelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

impl ModelKind {
    /// True when the force law uses the tip radius (spheres, paraboloids,
    /// KVM); false for the cone and the pyramid.
    pub fn uses_tip_radius(self) -> bool {
        !matches!(self, ModelKind::HertzCone | ModelKind::HertzPyr3s)
    }

    /// Other names a model is known by (nanite's model keys, short forms):
    /// (alias, model key).
    pub const ALIASES: [(&'static str, &'static str); 4] = [
        ("hertz", "hertz_para"),
        ("hertz_paraboloidal", "hertz_para"),
        ("hertz_ding", "ding"),
        ("hertz_corr_visco_KVM", "kvm"),
    ];
}

impl std::str::FromStr for ModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        let alias = ModelKind::ALIASES
            .iter()
            .find(|(a, _)| *a == s)
            .map_or(s, |(_, key)| key);
        ModelKind::ALL
            .into_iter()
            .find(|m| m.key() == alias)
            .ok_or_else(|| {
                let keys: Vec<_> = ModelKind::ALL.iter().map(|m| m.key()).collect();
                let aliases: Vec<String> = ModelKind::ALIASES
                    .iter()
                    .map(|(a, k)| format!("{a} = {k}"))
                    .collect();
                format!(
                    "unknown model {s:?}; known: {} (also: {})",
                    keys.join(", "),
                    aliases.join(", ")
                )
            })
    }
}

/// Indenter and sample constants a force law needs (SI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Geometry {
    /// Tip radius in m (spheres, paraboloids; also scales KVM's viscous term).
    pub radius: f64,
    /// Poisson's ratio of the sample (dimensionless, default 0.5).
    pub poisson: f64,
    /// Half opening angle of a cone in rad (default 25°, as nanite).
    pub cone_half_angle: f64,
    /// Face inclination of a three-sided pyramid in rad (default 5°, as nanite).
    pub pyramid_face_angle: f64,
    /// Correction for a thin sample on a rigid support, if any.
    pub bottom_effect: Option<BottomEffect>,
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            radius: 2.5e-6,
            poisson: 0.5,
            cone_half_angle: 25f64.to_radians(),
            pyramid_face_angle: 5f64.to_radians(),
            bottom_effect: None,
        }
    }
}

/// Force per unit modulus (N/Pa) of an elastic model at indentation `delta`
/// (m, > 0), including the bottom-effect factor when one is set. The force
/// is `E · elastic_shape(..)`. For [`ModelKind::Kvm`] this is the Ding term
/// that multiplies E0 and E1.
#[inline]
pub fn elastic_shape(kind: ModelKind, delta: f64, g: &Geometry) -> f64 {
    let base = match kind {
        ModelKind::HertzPara => hertz_para::shape(delta, g),
        ModelKind::SneddonSpherApprox => sneddon_spher_approx::shape(delta, g),
        ModelKind::SneddonSpher => sneddon_spher::shape(delta, g),
        ModelKind::HertzCone => hertz_cone::shape(delta, g),
        ModelKind::HertzPyr3s => hertz_pyr3s::shape(delta, g),
        ModelKind::Ding | ModelKind::Kvm => ding::shape(delta, g),
    };
    match g.bottom_effect {
        Some(b) => base * b.elastic_factor(delta, g.radius),
        None => base,
    }
}
