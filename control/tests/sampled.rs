//! Sampled controllers against difference equations computed here, independently of the
//! network: the FOPDT IMC (K = 2, T = 10 s, θ = 1 s, λ = 3 s) sampled every 0.5 s, exact
//! zero-order hold (closed-form solution of the held-input ODEs over a period) and Tustin
//! (the bilinear transfer functions of c and of the internal model as recursions), both to
//! 10⁻¹²; and a 2×2 MIMO IMC with a coupling element, zero-order hold, to 10⁻¹².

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

#[test]
fn the_sampled_mimo_imc_matches_its_closed_form_recursion() {
    // A 2×2 IMC with a coupling element: G_m = [K1/(T1 s + 1), K12/(T12 s + 1); 0, K2/(T2 s + 1)],
    // C = [c11, c12; 0, c22] with c_ij = a_ij + b_ij/(λ_ij s + 1), held 0.5 s periods (the MIMO
    // FMU's zero-order hold: the network advanced exactly with r, y and u held). Over a period
    // the model outputs are m_ij(t) = K_ij u_j + (m_ij − K_ij u_j) e^{−t/T_ij}; e_j(t) is a
    // constant plus those exponentials, and each lag of C integrates them in closed form.
    use quell_control::mimo_imc::MimoImc;
    use quell_control::tfm::TfMatrix;
    let tf = |num: &[f64], den: &[f64]| TransferFunction::new("element", num, den, 0.0).unwrap();
    // (gain, time constant) of G11, G12, G22.
    let g = [(2.0, 10.0), (0.7, 4.0), (1.5, 6.0)];
    // (a, b, λ) of c11, c12, c22.
    let c = [(0.8, 0.3, 3.0), (-0.2, 0.1, 5.0), (1.1, -0.4, 2.0)];
    let lag = |(k, t): (f64, f64)| Some(tf(&[k], &[t, 1.0]));
    let element = |(a, b, l): (f64, f64, f64)| Some(tf(&[a * l, a + b], &[l, 1.0]));
    let model = TfMatrix::new(vec![vec![lag(g[0]), lag(g[1])], vec![None, lag(g[2])]]).unwrap();
    let cm = TfMatrix::new(vec![
        vec![element(c[0]), element(c[1])],
        vec![None, element(c[2])],
    ])
    .unwrap();
    let mut imc = MimoImc::new(&cm, &model).unwrap();
    // Model elements (output i, input j) and C elements (row i, column j).
    let model_at = [(0, 0), (0, 1), (1, 1)];
    let c_at = [(0, 0), (0, 1), (1, 1)];
    let (mut m, mut x) = ([0.0f64; 3], [0.0f64; 3]);
    let n = 200;
    for k in 0..n {
        let kf = k as f64;
        let r = [
            1.0 + 0.2 * (0.05 * kf).sin(),
            -0.5 + 0.1 * (0.11 * kf).cos(),
        ];
        let y = [0.3 * (0.7 * kf).sin() + 0.01 * kf, 0.2 * (0.3 * kf).cos()];
        let e0: Vec<f64> = (0..2)
            .map(|i| {
                r[i] - y[i]
                    + (0..3)
                        .filter(|&q| model_at[q].0 == i)
                        .map(|q| m[q])
                        .sum::<f64>()
            })
            .collect();
        let mut u = [0.0; 2];
        for q in 0..3 {
            let (i, j) = c_at[q];
            u[i] += c[q].0 * e0[j] + c[q].1 * x[q];
        }
        let got = imc.outputs(kf * TS, &r, &y).u.to_vec();
        for i in 0..2 {
            assert!(
                (got[i] - u[i]).abs() <= 1e-12 * (1.0 + u[i].abs()),
                "k = {k}, u{i}: {} vs {}",
                got[i],
                u[i]
            );
        }
        imc.advance(kf * TS, TS, &r, &y, &[], &[], None);
        // e_j(t) = f_j + Σ_{model q in row j} (m_q − K_q u_in(q)) e^{−t/T_q}.
        let steady: Vec<f64> = (0..3).map(|q| g[q].0 * u[model_at[q].1]).collect();
        for q in 0..3 {
            let (_, j) = c_at[q];
            let l = c[q].2;
            let decay = (-TS / l).exp();
            let mut next = x[q] * decay;
            let f = r[j] - y[j]
                + (0..3)
                    .filter(|&p| model_at[p].0 == j)
                    .map(|p| steady[p])
                    .sum::<f64>();
            next += f * (1.0 - decay);
            for p in (0..3).filter(|&p| model_at[p].0 == j) {
                let rate = -1.0 / g[p].1;
                next += (m[p] - steady[p]) * ((rate * TS).exp() - decay) / (l * rate + 1.0);
            }
            x[q] = next;
        }
        for q in 0..3 {
            m[q] = steady[q] + (m[q] - steady[q]) * (-TS / g[q].1).exp();
        }
    }
}
