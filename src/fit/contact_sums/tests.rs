//! Unit tests of the contact sums: the SIMD bodies against the portable one,
//! and the sums against direct evaluation.

use super::*;

#[test]
fn exponential_matches_std_to_a_few_ulp() {
    let mut worst = 0.0f64;
    for i in 0..200_000 {
        let x = -(i as f64) * 3.5e-3;
        let (a, b) = (exp_nonpositive(x), x.exp());
        worst = worst.max(((a - b) / b).abs());
    }
    assert!(worst < 1e-15, "worst relative error {worst:e}");
    assert_eq!(exp_nonpositive(0.0), 1.0);
    assert!(exp_nonpositive(-1e6) < 1e-300);
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // The four-lane exponential of the AVX2 bodies.
        for i in 0..1000 {
            let x = [0.0, 1.0, 2.0, 3.0].map(|k: f64| -(4.0 * i as f64 + k) * 0.17);
            // SAFETY: AVX2 and FMA checked above.
            let v = unsafe { avx2::exp4_lanes(x) };
            for l in 0..4 {
                let want = x[l].exp();
                assert!(((v[l] - want) / want).abs() < 1e-15, "{}", x[l]);
            }
        }
    }
}

#[test]
fn gauss_newton_sums_agree_with_the_portable_body() {
    let law = Law {
        hertz: 1.3e-3,
        ding: 0.15 / 5e-6,
        a: 3.0e6,
        visc: 7.25 * (5e-6f64).sqrt() * 2e-6,
    };
    let at = GnPoint {
        model: [800.0, 400.0, 3.0],
        off: 1e-10,
        slope: 1e-4,
        dlnl_dc: 2e6,
        delta_floor: 1e-9,
    };
    for n in 0..14 {
        let x: Vec<f64> = (0..n).map(|i| 1e-7 * i as f64).collect();
        let y: Vec<f64> = (0..n).map(|i| 1e-9 * ((i * 7 % 5) as f64)).collect();
        let c = 1.25e-6;
        let v = gauss_newton_sums(&x, &y, c, &law, &at);
        let p = gn_body(&x, &y, c, &law, &at);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300);
        for u in 0..3 {
            assert!(close(v.a1[u], p.a1[u]) && close(v.ax[u], p.ax[u]), "n={n}");
            for j in 0..2 {
                assert!(close(v.ad[u][j], p.ad[u][j]), "n={n} ad[{u}][{j}]");
            }
            for w in u..3 {
                assert!(close(v.aa[u][w], p.aa[u][w]), "n={n}");
            }
        }
        for j in 0..2 {
            assert!(close(v.d1[j], p.d1[j]) && close(v.dx[j], p.dx[j]), "n={n}");
            assert!(close(v.dr[j], p.dr[j]), "n={n} dr[{j}]");
        }
        assert!(close(v.dd[0][0], p.dd[0][0]) && close(v.dd[0][1], p.dd[0][1]));
        assert!(close(v.dd[1][1], p.dd[1][1]) && close(v.rr, p.rr), "n={n}");
        for j in 0..3 {
            assert!(close(v.n1x[j], p.n1x[j]), "n={n}");
        }
    }
}

#[test]
fn elastic_jacobian_sums_agree_with_the_portable_body() {
    let law = Law {
        hertz: 1.3e-3,
        ding: 0.15 / 5e-6,
        a: 0.0,
        visc: 0.0,
    };
    let at = GnPoint {
        model: [800.0, 0.0, 0.0],
        off: 1e-10,
        slope: 1e-4,
        dlnl_dc: 0.0,
        delta_floor: 0.0,
    };
    for n in 0..14 {
        let x: Vec<f64> = (0..n).map(|i| 1e-7 * i as f64).collect();
        let y: Vec<f64> = (0..n).map(|i| 1e-9 * ((i * 7 % 5) as f64)).collect();
        let v = elastic_jacobian_sums(&x, &y, 1.25e-6, &law, &at);
        let p = gn_body(&x, &y, 1.25e-6, &law, &at);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300);
        let pairs = [
            (v.aa[0][0], p.aa[0][0]),
            (v.a1[0], p.a1[0]),
            (v.ax[0], p.ax[0]),
            (v.ad[0][0], p.ad[0][0]),
            (v.d1[0], p.d1[0]),
            (v.dx[0], p.dx[0]),
            (v.dd[0][0], p.dd[0][0]),
            (v.rr, p.rr),
            (v.n1x[2], p.n1x[2]),
        ];
        for (k, (a, b)) in pairs.iter().enumerate() {
            assert!(close(*a, *b), "n={n} entry {k}: {a:e} vs {b:e}");
        }
    }
}

#[test]
fn sums_equal_a_plain_loop_for_every_tail_length() {
    let law = Law {
        hertz: 1.3e-3,
        ding: 0.15 / 5e-6,
        a: 3.0e6,
        visc: 7.25 * (5e-6f64).sqrt() * 2e-6,
    };
    for n in 0..12 {
        let x: Vec<f64> = (0..n).map(|i| 1e-7 * i as f64).collect();
        let y: Vec<f64> = (0..n).map(|i| 1e-9 * ((i * 7 % 5) as f64)).collect();
        let c = 1.3e-6;
        let s = contact_sums::<3>(&x, &y, c, &law);
        // The portable body (used without AVX2/FMA) agrees too.
        let portable = sums_body::<3>(&x, &y, c, &law);
        for a in 0..3 {
            let tol = 1e-12 * s.fy[a].abs().max(1e-300);
            assert!((portable.fy[a] - s.fy[a]).abs() <= tol, "n={n}");
        }
        let mut want = [0.0; 3];
        let mut want_ff01 = 0.0;
        for i in 0..n {
            let d = c - x[i];
            let fd = law.hertz * d * d.sqrt() * (1.0 - law.ding * d);
            let cols = [fd, fd * (-law.a * d).exp(), law.visc * d.sqrt()];
            want[0] += cols[0] * y[i];
            want[1] += cols[1] * x[i];
            want[2] += cols[2];
            want_ff01 += cols[0] * cols[1];
        }
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
        assert!(close(s.fy[0], want[0]), "n={n}");
        assert!(close(s.fx[1], want[1]), "n={n}");
        assert!(close(s.f1[2], want[2]), "n={n}");
        assert!(close(s.ff[0][1], want_ff01), "n={n}");
    }
}
