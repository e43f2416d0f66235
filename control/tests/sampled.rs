//! Sampled controllers against difference equations computed here, independently of the
//! network: the FOPDT IMC (K = 2, T = 10 s, θ = 1 s, λ = 3 s) sampled every 0.5 s, exact
//! zero-order hold (closed-form solution of the held-input ODEs over a period) and Tustin
//! (the bilinear transfer functions of c and of the internal model as recursions), both to
//! 10⁻¹².

use quell_control::sampled::Discretization;
use quell_control::siso::{Applied, SisoMaadc, SisoMaadcDesign};
use quell_control::tf::TransferFunction;

const K: f64 = 2.0;
const T: f64 = 10.0;
const THETA: f64 = 1.0;
const LAMBDA: f64 = 3.0;
const TS: f64 = 0.5;
const D: usize = 2; // θ/Ts

fn controller(method: Discretization) -> SisoMaadc {
    let design = SisoMaadcDesign {
        model: TransferFunction::fopdt(K, T, THETA).unwrap(),
        lambda: LAMBDA,
        imc_order: None,
        dob: false,
        q_tau: 1.0,
        q_order: 1,
        feedback_from_model: false,
        invert_origin_zeros: false,
    };
    let mut c = SisoMaadc::new(design).unwrap();
    c.set_sampling(TS, method).unwrap();
    c
}

fn inputs(k: usize) -> (f64, f64) {
    let kf = k as f64;
    (
        1.0 + 0.2 * (0.05 * kf).sin(),
        0.3 * (0.7 * kf).sin() + 0.01 * kf,
    )
}

/// The sampled controller's plant inputs u_k for k < n.
fn run(method: Discretization, n: usize) -> Vec<f64> {
    let mut c = controller(method);
    (0..n)
        .map(|k| {
            let t = k as f64 * TS;
            let (r, y) = inputs(k);
            let out = c.sample_outputs(t, r, y);
            let applied = Applied {
                model_input: (out.u_c, 0.0),
                plant_input: (out.u, 0.0),
            };
            c.sample_advance(t, TS, r, y, applied);
            out.u
        })
        .collect()
}

/// Asserts the controller's u_k equal the recursion's to 10⁻¹².
fn assert_same(got: &[f64], want: &[f64]) {
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-12 * (1.0 + w.abs()),
            "k = {k}: {g} vs {w}"
        );
    }
}

#[test]
fn exact_zero_order_hold_matches_the_closed_form_recursion() {
    // States m (internal model) and x (c = T/(Kλ) + (1 − T/λ)/(K(λ s + 1))): over a period
    // with r, y and v = u_{k−d} held, m' = (K v − m)/T and x' = (r − y + m − x)/λ.
    let n = 200;
    let (mut m, mut x) = (0.0f64, 0.0f64);
    let mut u = vec![0.0; n];
    let (a, b) = ((-TS / T).exp(), (-TS / LAMBDA).exp());
    for k in 0..n {
        let (r, y) = inputs(k);
        u[k] = T / (K * LAMBDA) * (r - y + m) + (1.0 - T / LAMBDA) / K * x;
        let v = if k >= D { u[k - D] } else { 0.0 };
        let f = r - y + K * v;
        let mm = m - K * v;
        let c = mm * T / (T - LAMBDA);
        x = f + c * a + (x - f - c) * b;
        m = K * v + mm * a;
    }
    assert_same(&run(Discretization::Zoh, n), &u);
}

#[test]
fn tustin_matches_the_bilinear_recursions() {
    // c(z) = ((2T/Ts + 1) z + 1 − 2T/Ts)/(K((2λ/Ts + 1) z + 1 − 2λ/Ts)),
    // G(z) = K (z + 1)/((2T/Ts + 1) z + 1 − 2T/Ts), v_k = u_{k−d}; zero past.
    let n = 200;
    let (n1, n0) = (2.0 * T / TS + 1.0, 1.0 - 2.0 * T / TS);
    let (d1, d0) = (2.0 * LAMBDA / TS + 1.0, 1.0 - 2.0 * LAMBDA / TS);
    let mut u = vec![0.0; n];
    let (mut e_prev, mut u_prev, mut ym_prev, mut v_prev) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..n {
        let (r, y) = inputs(k);
        let v = if k >= D { u[k - D] } else { 0.0 };
        let ym = (K * (v + v_prev) - n0 * ym_prev) / n1;
        let e = r - y + ym;
        u[k] = (n1 * e + n0 * e_prev - K * d0 * u_prev) / (K * d1);
        (e_prev, u_prev, ym_prev, v_prev) = (e, u[k], ym, v);
    }
    assert_same(&run(Discretization::Tustin, n), &u);
}

#[test]
fn tustin_refuses_a_dead_time_between_samples() {
    let mut c = controller(Discretization::Zoh);
    assert!(c.set_sampling(0.3, Discretization::Tustin).is_err());
}
