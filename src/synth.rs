//! Synthetic KVM force curves with known parameters, seeded: for tests,
//! benchmarks and the shipped examples. The recipe follows the shared
//! synthetic set (`data/synth/README.md`): the approach is exactly the KVM
//! model at constant indentation velocity, up to a force trigger; the tip
//! is held at δ_max for the turnaround while the viscous force ramps from
//! +ηv·(…) to −ηv·(…); the retract withdraws at v with the Maxwell arm
//! still relaxing, clipped at zero force once the tip leaves the sample.
//! Measured force = model + offset + tilt·tip position + Gaussian noise;
//! height = tip position − force/k.

use crate::curve::{Curve, Metadata, Segment, SegmentKind};
use crate::models::{ding, kvm, Geometry};

/// Generating parameters (SI).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthParams {
    /// E0, Pa.
    pub e0: f64,
    /// E1, Pa.
    pub e1: f64,
    /// η, Pa·s.
    pub eta: f64,
    /// λ, s.
    pub lambda: f64,
    /// Indentation velocity, m/s.
    pub velocity: f64,
    /// Tip radius, m.
    pub radius: f64,
    /// Sampling rate, Hz.
    pub sampling_rate: f64,
    /// Force trigger, N.
    pub max_force: f64,
    /// Length of the non-contact part of the approach, m.
    pub baseline_length: f64,
    /// Noise standard deviation, N.
    pub noise: f64,
    /// Force offset, N.
    pub offset: f64,
    /// Baseline tilt, N per m of tip position.
    pub tilt: f64,
    /// Spring constant, N/m.
    pub spring_constant: f64,
    /// Turnaround (hold) time, s.
    pub turnaround: f64,
}

impl Default for SynthParams {
    fn default() -> Self {
        SynthParams {
            e0: 1500.0,
            e1: 1000.0,
            eta: 0.5,
            lambda: 0.05,
            velocity: 10e-6,
            radius: 2.5e-6,
            sampling_rate: 2000.0,
            max_force: 3e-9,
            baseline_length: 300e-9,
            noise: 10e-12,
            offset: 50e-12,
            tilt: 0.0,
            spring_constant: 0.05,
            turnaround: 2e-3,
        }
    }
}

/// SplitMix64 + Box-Muller: deterministic normal deviates without a
/// dependency.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.next_f64(), self.next_f64());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// A synthetic curve for `params`, noise drawn from `seed`. The contact
/// point is at tip position 0.
///
/// ```
/// use afmfit::synth::{synthesize, SynthParams};
/// let c = synthesize(&SynthParams::default(), 1);
/// assert_eq!(c.segments.len(), 2);
/// ```
pub fn synthesize(params: &SynthParams, seed: u64) -> Curve {
    let p = params;
    let g = Geometry {
        radius: p.radius,
        ..Geometry::default()
    };
    let mut rng = Rng(seed.wrapping_mul(0x2545_F491_4F6C_DD1D).wrapping_add(1));
    let dt = 1.0 / p.sampling_rate;
    let v = p.velocity;
    let elastic =
        |d: f64, relax: f64| p.e0 * ding::shape(d, &g) + p.e1 * ding::shape(d, &g) * relax;
    let mut approach = Segment::new(SegmentKind::Approach);
    let mut retract = Segment::new(SegmentKind::Retract);
    let push = |seg: &mut Segment, t: f64, z: f64, f_true: f64, rng: &mut Rng| {
        let f = f_true + p.offset + p.tilt * z + p.noise * rng.normal();
        seg.time.push(t);
        seg.tip_position.push(z);
        seg.force.push(f);
        seg.height_measured.push(z - f / p.spring_constant);
    };
    // Approach up to the force trigger.
    let mut i = 0usize;
    let (mut d_max, mut t_end);
    loop {
        let t = i as f64 * dt;
        let z = p.baseline_length - v * t;
        let d = (-z).max(0.0);
        let f = if d > 0.0 {
            elastic(d, (-kvm::ALPHA1 * d / (v * p.lambda)).exp())
                + p.eta * kvm::viscous_shape(d, v, &g)
        } else {
            0.0
        };
        push(&mut approach, t, z, f, &mut rng);
        (d_max, t_end) = (d, t);
        i += 1;
        if f >= p.max_force || i > 2_000_000 {
            break;
        }
    }
    let t_contact = p.baseline_length / v;
    let visc_max = p.eta * kvm::viscous_shape(d_max, v, &g);
    let n_turn = (p.turnaround / dt).round() as usize;
    let mut t = t_end;
    for j in 1..=n_turn {
        t += dt;
        let frac = j as f64 / (n_turn + 1) as f64;
        let tc = t - t_contact;
        let f =
            elastic(d_max, (-kvm::ALPHA1 * tc / p.lambda).exp()) + visc_max * (1.0 - 2.0 * frac);
        push(&mut retract, t, -d_max, f, &mut rng);
    }
    let t_r0 = t;
    let mut j = 1usize;
    loop {
        let tj = t_r0 + j as f64 * dt;
        let d = d_max - v * (tj - t_r0);
        let z = -d;
        let f = if d > 0.0 {
            let tc = tj - t_contact;
            (elastic(d, (-kvm::ALPHA1 * tc / p.lambda).exp())
                - p.eta * kvm::viscous_shape(d, v, &g))
            .max(0.0)
        } else {
            0.0
        };
        push(&mut retract, tj, z, f, &mut rng);
        j += 1;
        if z >= p.baseline_length || j > 2_000_000 {
            break;
        }
    }
    Curve {
        source: format!("synth:{seed}"),
        index: 0,
        segments: vec![approach, retract],
        meta: Metadata {
            spring_constant: Some(p.spring_constant),
            tip_radius: Some(p.radius),
            sampling_rate: Some(p.sampling_rate),
            format: Some("synthetic".into()),
            ..Metadata::default()
        },
    }
}

/// A curve without contact: pure noise (issue 17). 1,000 approach points
/// with the tip going from 2 µm to −1 µm at 6 µm/s (2 kHz), force drawn
/// from N(0, 2 pN), then the same back as the retract; k = 0.05 N/m,
/// R = 2.5 µm, height = tip position − force/k. A fit must not call it a
/// contact (`no_contact`, or at least `weak_contact`).
///
/// ```
/// let c = afmfit::synth::pure_noise(1);
/// assert_eq!(c.segments[0].len(), 1000);
/// assert!(c.segments[0].force.iter().all(|f| f.abs() < 20e-12));
/// ```
pub fn pure_noise(seed: u64) -> Curve {
    const N: usize = 1000;
    let (k, noise, rate, v) = (0.05, 2e-12, 2000.0, 6e-6);
    let mut rng = Rng(seed.wrapping_mul(0x2545_F491_4F6C_DD1D).wrapping_add(7));
    let mut approach = Segment::new(SegmentKind::Approach);
    let mut retract = Segment::new(SegmentKind::Retract);
    for i in 0..2 * N {
        let j = if i < N { i } else { 2 * N - 1 - i };
        let z = 2e-6 - 3e-6 * j as f64 / (N - 1) as f64;
        let f = noise * rng.normal();
        let seg = if i < N { &mut approach } else { &mut retract };
        seg.time.push(i as f64 / rate);
        seg.tip_position.push(z);
        seg.force.push(f);
        seg.height_measured.push(z - f / k);
    }
    Curve {
        source: format!("noise:{seed}"),
        index: 0,
        segments: vec![approach, retract],
        meta: Metadata {
            spring_constant: Some(k),
            tip_radius: Some(2.5e-6),
            speed_approach: Some(v),
            speed_retract: Some(v),
            sampling_rate: Some(rate),
            format: Some("synthetic".into()),
            ..Metadata::default()
        },
    }
}

/// Eapp (Pa) of the generating parameters, with t_ind from the curve's
/// maximum indentation.
pub fn true_apparent_modulus(params: &SynthParams, curve: &Curve) -> f64 {
    let d_max = curve
        .segment(SegmentKind::Approach)
        .and_then(|s| s.tip_position.iter().copied().reduce(f64::min))
        .map(|z| -z)
        .unwrap_or(0.0);
    kvm::apparent_modulus(params.e0, params.e1, params.lambda, d_max / params.velocity)
}

impl SynthParams {
    /// Parameters drawn from `seed` over the ranges of the shared synthetic
    /// set (E0 0.5–5 kPa log-uniform, E1 0–3 kPa, λ/t_ind 0.2–10, η 0.1–3
    /// Pa·s, v 2–15 µm/s, F_max 2–4 nN, noise 5–30 pN; t_ind estimated
    /// from the Hertz indentation at F_max).
    pub fn varied(seed: u64) -> Self {
        let mut r = Rng(seed ^ 0x5EED_5EED_5EED_5EED);
        let mut uni = |a: f64, b: f64| a + (b - a) * r.next_f64();
        let e0 = (uni(500f64.ln(), 5000f64.ln())).exp();
        let e1 = uni(0.0, 3000.0);
        let eta = uni(0.1f64.ln(), 3f64.ln()).exp();
        let velocity = uni(2e-6, 15e-6);
        let max_force = uni(2e-9, 4e-9);
        let noise = uni(5e-12, 30e-12);
        let ratio = uni(0.2f64.ln(), 10f64.ln()).exp();
        let offset = uni(-200e-12, 200e-12);
        let baseline_length = uni(200e-9, 500e-9);
        let radius: f64 = 2.5e-6;
        // δ at F_max for the unrelaxed modulus, to set λ relative to t_ind.
        let e = e0 + e1;
        let d = (max_force * 0.75 * 3.0 / (4.0 * e * radius.sqrt())).powf(2.0 / 3.0);
        SynthParams {
            e0,
            e1,
            eta,
            lambda: ratio * d / velocity,
            velocity,
            radius,
            max_force,
            noise,
            offset,
            baseline_length,
            ..SynthParams::default()
        }
    }
}

/// The generating parameters of a synthetic curve as [`write_csv`] states
/// them in its `# truth:` comment line (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// E0, Pa.
    pub e0_pa: f64,
    /// E1, Pa.
    pub e1_pa: f64,
    /// η, Pa·s.
    pub eta_pa_s: f64,
    /// λ, s.
    pub lambda_s: f64,
    /// Indentation velocity, m/s.
    pub velocity_m_per_s: f64,
    /// Apparent modulus Eapp at the curve's t_ind (see
    /// [`true_apparent_modulus`]), Pa.
    pub eapp_pa: f64,
}

/// Reads the `# truth:` line [`write_csv`] writes among the comment lines
/// before the header row of `bytes` (a whole file, or its start). `None`
/// when there is none (any other file, binary ones included) or when one
/// of the six values is missing or not a finite number.
///
/// ```
/// use afmfit::synth::{read_truth, synthesize, write_csv, SynthParams};
/// let p = SynthParams::default();
/// let mut csv = Vec::new();
/// write_csv(&mut csv, &p, &synthesize(&p, 1)).unwrap();
/// let t = read_truth(&csv).unwrap();
/// assert_eq!((t.e0_pa, t.eta_pa_s), (p.e0, p.eta));
/// assert_eq!(read_truth(b"time_s,force_N\n0,0\n"), None);
/// ```
pub fn read_truth(bytes: &[u8]) -> Option<Truth> {
    for line in bytes.split(|&b| b == b'\n').take(64) {
        let line = std::str::from_utf8(line).ok()?.trim();
        if line.is_empty() {
            continue;
        }
        let rest = line.strip_prefix('#')?.trim();
        let Some(values) = rest.strip_prefix("truth:") else {
            continue;
        };
        let get = |key: &str| {
            values
                .split_whitespace()
                .filter_map(|kv| kv.split_once('='))
                .find(|(k, _)| *k == key)
                .and_then(|(_, v)| v.parse::<f64>().ok())
                .filter(|v| v.is_finite())
        };
        return Some(Truth {
            e0_pa: get("E0_Pa")?,
            e1_pa: get("E1_Pa")?,
            eta_pa_s: get("eta_Pa_s")?,
            lambda_s: get("lambda_s")?,
            velocity_m_per_s: get("velocity_m_per_s")?,
            eapp_pa: get("Eapp_Pa")?,
        });
    }
    None
}

/// Writes a curve as the plain CSV `afmfit fit` reads, with the
/// generating parameters as `#` comment lines (read back by
/// [`read_truth`]).
pub fn write_csv(
    out: &mut impl std::io::Write,
    p: &SynthParams,
    curve: &Curve,
) -> std::io::Result<()> {
    writeln!(
        out,
        "# synthetic KVM curve written by afmfit {}",
        env!("CARGO_PKG_VERSION")
    )?;
    writeln!(out, "# spring_constant_N_per_m: {}", p.spring_constant)?;
    writeln!(out, "# tip_radius_m: {}", p.radius)?;
    writeln!(
        out,
        "# truth: E0_Pa={} E1_Pa={} eta_Pa_s={} lambda_s={} velocity_m_per_s={} Eapp_Pa={}",
        p.e0,
        p.e1,
        p.eta,
        p.lambda,
        p.velocity,
        true_apparent_modulus(p, curve)
    )?;
    writeln!(
        out,
        "time_s,height_measured_m,tip_position_m,force_N,segment"
    )?;
    for (k, seg) in curve.segments.iter().enumerate() {
        for i in 0..seg.len() {
            writeln!(
                out,
                "{},{},{},{},{}",
                seg.time[i], seg.height_measured[i], seg.tip_position[i], seg.force[i], k
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_round_trips_and_is_absent_elsewhere() {
        let p = SynthParams::varied(3);
        let curve = synthesize(&p, 3);
        let mut csv = Vec::new();
        write_csv(&mut csv, &p, &curve).unwrap();
        let t = read_truth(&csv).unwrap();
        assert_eq!(
            (t.e0_pa, t.e1_pa, t.eta_pa_s, t.lambda_s, t.velocity_m_per_s),
            (p.e0, p.e1, p.eta, p.lambda, p.velocity)
        );
        assert_eq!(t.eapp_pa, true_apparent_modulus(&p, &curve));
        // A shipped example: its header's values.
        let shipped = include_bytes!("../examples/data/synth_001.csv");
        let t = read_truth(shipped).unwrap();
        assert!((t.eapp_pa - 2824.0433446974253).abs() < 1e-9);
        // No truth line, a truth line with a value missing, binary data.
        assert_eq!(read_truth(b"# tip_radius_m: 1e-6\ntime_s,force_N\n"), None);
        assert_eq!(read_truth(b"# truth: E0_Pa=1 E1_Pa=2\nt\n"), None);
        assert_eq!(read_truth(b"PK\x03\x04\xff\xfe"), None);
        // A truth line past the header row is not the file's.
        assert_eq!(read_truth(b"t,f\n# truth: E0_Pa=1\n"), None);
    }
}
