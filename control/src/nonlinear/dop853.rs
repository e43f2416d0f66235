//! The Dormand-Prince 8(5,3) embedded Runge-Kutta method with error control (Hairer,
//! Nørsett & Wanner, *Solving ODEs I*, §II.10, code DOP853): twelve stages of order 8, an
//! error estimate from embedded solutions of orders 5 and 3. At a tight tolerance it takes
//! far longer steps than the 5(4) pair of [`super::integrate`] (about 20 against 150 a period
//! of a sinusoid at rtol 1e-10), which pays for its twelve stages where the solution is
//! smooth. Same contract as [`Integrator::advance`](super::integrate::Integrator::advance):
//! bounded effort, non-finite states refused, no allocation once sized.

// The coefficients as published, digit for digit (rounded to f64 by the compiler).
#![allow(clippy::excessive_precision)]

use super::integrate::{first_n, first_step_of, IntegrationError, Stats, Tolerance};

/// Stages of a step (the thirteenth evaluation, at the new state, starts the next step).
const STAGES: usize = 12;

/// A step that would end less than a tenth of its length before h is stretched to end on
/// h, as MATLAB's ode45 does: the sliver step it would leave costs a full step's
/// evaluations, and the stretched step stays under error control (rejected and shortened if
/// its error is too large).
const STRETCH: f64 = 1.1;

/// Stage times as fractions of the step.
const C: [f64; STAGES] = [
    0.0,
    0.526001519587677318785587544488e-01,
    0.789002279381515978178381316732e-01,
    0.118350341907227396726757197510,
    0.281649658092772603273242802490,
    0.333333333333333333333333333333,
    0.25,
    0.307692307692307692307692307692,
    0.651282051282051282051282051282,
    0.6,
    0.857142857142857142857142857142,
    1.0,
];

/// Stage coefficients, row s holding the weights of stages 0..s.
const A: [[f64; STAGES]; STAGES] = {
    let mut a = [[0.0; STAGES]; STAGES];
    a[1][0] = 5.26001519587677318785587544488e-2;
    a[2][0] = 1.97250569845378994544595329183e-2;
    a[2][1] = 5.91751709536136983633785987549e-2;
    a[3][0] = 2.95875854768068491816892993775e-2;
    a[3][2] = 8.87627564304205475450678981324e-2;
    a[4][0] = 2.41365134159266685502369798665e-1;
    a[4][2] = -8.84549479328286085344864962717e-1;
    a[4][3] = 9.24834003261792003115737966543e-1;
    a[5][0] = 3.7037037037037037037037037037e-2;
    a[5][3] = 1.70828608729473871279604482173e-1;
    a[5][4] = 1.25467687566822425016691814123e-1;
    a[6][0] = 3.7109375e-2;
    a[6][3] = 1.70252211019544039314978060272e-1;
    a[6][4] = 6.02165389804559606850219397283e-2;
    a[6][5] = -1.7578125e-2;
    a[7][0] = 3.70920001185047927108779319836e-2;
    a[7][3] = 1.70383925712239993810214054705e-1;
    a[7][4] = 1.07262030446373284651809199168e-1;
    a[7][5] = -1.53194377486244017527936158236e-2;
    a[7][6] = 8.27378916381402288758473766002e-3;
    a[8][0] = 6.24110958716075717114429577812e-1;
    a[8][3] = -3.36089262944694129406857109825;
    a[8][4] = -8.68219346841726006818189891453e-1;
    a[8][5] = 2.75920996994467083049415600797e1;
    a[8][6] = 2.01540675504778934086186788979e1;
    a[8][7] = -4.34898841810699588477366255144e1;
    a[9][0] = 4.77662536438264365890433908527e-1;
    a[9][3] = -2.48811461997166764192642586468;
    a[9][4] = -5.90290826836842996371446475743e-1;
    a[9][5] = 2.12300514481811942347288949897e1;
    a[9][6] = 1.52792336328824235832596922938e1;
    a[9][7] = -3.32882109689848629194453265587e1;
    a[9][8] = -2.03312017085086261358222928593e-2;
    a[10][0] = -9.3714243008598732571704021658e-1;
    a[10][3] = 5.18637242884406370830023853209;
    a[10][4] = 1.09143734899672957818500254654;
    a[10][5] = -8.14978701074692612513997267357;
    a[10][6] = -1.85200656599969598641566180701e1;
    a[10][7] = 2.27394870993505042818970056734e1;
    a[10][8] = 2.49360555267965238987089396762;
    a[10][9] = -3.0467644718982195003823669022;
    a[11][0] = 2.27331014751653820792359768449;
    a[11][3] = -1.05344954667372501984066689879e1;
    a[11][4] = -2.00087205822486249909675718444;
    a[11][5] = -1.79589318631187989172765950534e1;
    a[11][6] = 2.79488845294199600508499808837e1;
    a[11][7] = -2.85899827713502369474065508674;
    a[11][8] = -8.87285693353062954433549289258;
    a[11][9] = 1.23605671757943030647266201528e1;
    a[11][10] = 6.43392746015763530355970484046e-1;
    a
};

/// Eighth-order weights.
const B: [f64; STAGES] = [
    5.42937341165687622380535766363e-2,
    0.0,
    0.0,
    0.0,
    0.0,
    4.45031289275240888144113950566,
    1.89151789931450038304281599044,
    -5.8012039600105847814672114227,
    3.1116436695781989440891606237e-1,
    -1.52160949662516078556178806805e-1,
    2.01365400804030348374776537501e-1,
    4.47106157277725905176885569043e-2,
];

/// Weights of the fifth-order error estimate over the twelve stages and the evaluation at
/// the new state (last).
const E5: [f64; STAGES + 1] = [
    0.1312004499419488073250102996e-1,
    0.0,
    0.0,
    0.0,
    0.0,
    -0.1225156446376204440720569753e1,
    -0.4957589496572501915214079952,
    0.1664377182454986536961530415e1,
    -0.3503288487499736816886487290,
    0.3341791187130174790297318841,
    0.8192320648511571246570742613e-1,
    -0.2235530786388629525884427845e-1,
    0.0,
];

/// Weights of the third-order error estimate: B less the third-order weights
/// (0.2440944881889764, 0.7338466882816119 at stage 8, 0.0220588235294118 at stage 11).
const E3: [f64; STAGES + 1] = [
    B[0] - 0.244094488188976377952755905512,
    0.0,
    0.0,
    0.0,
    0.0,
    B[5],
    B[6],
    B[7],
    B[8] - 0.733846688281611857341361741547,
    B[9],
    B[10],
    B[11] - 0.220588235294117647058823529412e-1,
    0.0,
];

/// The stages whose error weights (E5, E3) are not zero: the others add nothing.
const ERROR_STAGES: [usize; 8] = [0, 5, 6, 7, 8, 9, 10, 11];

/// Times of the three extra stages of the interpolant, as fractions of the step.
const C_EXTRA: [f64; 3] = [0.1, 0.2, 0.777777777777777777777777777778];

/// Weights of the extra stages over the twelve stages, the derivative at the new state
/// (index 12) and the extra stages before them.
const A_EXTRA: [[f64; 15]; 3] = {
    let mut a = [[0.0; 15]; 3];
    a[0][0] = 5.61675022830479523392909219681e-2;
    a[0][6] = 2.53500210216624811088794765333e-1;
    a[0][7] = -2.46239037470802489917441475441e-1;
    a[0][8] = -1.24191423263816360469010140626e-1;
    a[0][9] = 1.5329179827876569731206322685e-1;
    a[0][10] = 8.20105229563468988491666602057e-3;
    a[0][11] = 7.56789766054569976138603589584e-3;
    a[0][12] = -8.298e-3;
    a[1][0] = 3.18346481635021405060768473261e-2;
    a[1][5] = 2.83009096723667755288322961402e-2;
    a[1][6] = 5.35419883074385676223797384372e-2;
    a[1][7] = -5.49237485713909884646569340306e-2;
    a[1][10] = -1.08347328697249322858509316994e-4;
    a[1][11] = 3.82571090835658412954920192323e-4;
    a[1][12] = -3.40465008687404560802977114492e-4;
    a[1][13] = 1.41312443674632500278074618366e-1;
    a[2][0] = -4.28896301583791923408573538692e-1;
    a[2][5] = -4.69762141536116384314449447206;
    a[2][6] = 7.68342119606259904184240953878;
    a[2][7] = 4.06898981839711007970213554331;
    a[2][8] = 3.56727187455281109270669543021e-1;
    a[2][12] = -1.39902416515901462129418009734e-3;
    a[2][13] = 2.9475147891527723389556272149;
    a[2][14] = -9.15095847217987001081870187138;
    a
};

/// Coefficients of the interpolant's four highest terms over the sixteen evaluations.
const D: [[f64; 16]; 4] = {
    let mut d = [[0.0; 16]; 4];
    let rows: [[(usize, f64); 12]; 4] = [
        [
            (0, -0.84289382761090128651353491142e1),
            (5, 0.56671495351937776962531783590),
            (6, -0.30689499459498916912797304727e1),
            (7, 0.23846676565120698287728149680e1),
            (8, 0.21170345824450282767155149946e1),
            (9, -0.87139158377797299206789907490),
            (10, 0.22404374302607882758541771650e1),
            (11, 0.63157877876946881815570249290),
            (12, -0.88990336451333310820698117400e-1),
            (13, 0.18148505520854727256656404962e2),
            (14, -0.91946323924783554000451984436e1),
            (15, -0.44360363875948939664310572000e1),
        ],
        [
            (0, 0.10427508642579134603413151009e2),
            (5, 0.24228349177525818288430175319e3),
            (6, 0.16520045171727028198505394887e3),
            (7, -0.37454675472269020279518312152e3),
            (8, -0.22113666853125306036270938578e2),
            (9, 0.77334326684722638389603898808e1),
            (10, -0.30674084731089398182061213626e2),
            (11, -0.93321305264302278729567221706e1),
            (12, 0.15697238121770843886131091075e2),
            (13, -0.31139403219565177677282850411e2),
            (14, -0.93529243588444783865713862664e1),
            (15, 0.35816841486394083752465898540e2),
        ],
        [
            (0, 0.19985053242002433820987653617e2),
            (5, -0.38703730874935176555105901742e3),
            (6, -0.18917813819516756882830838328e3),
            (7, 0.52780815920542364900561016686e3),
            (8, -0.11573902539959630126141871134e2),
            (9, 0.68812326946963000169666922661e1),
            (10, -0.10006050966910838403183860980e1),
            (11, 0.77771377980534432092869265740),
            (12, -0.27782057523535084065932004339e1),
            (13, -0.60196695231264120758267380846e2),
            (14, 0.84320405506677161018159903784e2),
            (15, 0.11992291136182789328035130030e2),
        ],
        [
            (0, -0.25693933462703749003312586129e2),
            (5, -0.15418974869023643374053993627e3),
            (6, -0.23152937917604549567536039109e3),
            (7, 0.35763911791061412378285349910e3),
            (8, 0.93405324183624310003907691704e2),
            (9, -0.37458323136451633156875139351e2),
            (10, 0.10409964950896230045147246184e3),
            (11, 0.29840293426660503123344363579e2),
            (12, -0.43533456590011143754432175058e2),
            (13, 0.96324553959188282948394950600e2),
            (14, -0.39177261675615439165231486172e2),
            (15, -0.14972683625798562581422125276e3),
        ],
    ];
    let mut i = 0;
    while i < 4 {
        let mut j = 0;
        while j < 12 {
            d[i][rows[i][j].0] = rows[i][j].1;
            j += 1;
        }
        i += 1;
    }
    d
};

/// The DOP853 integrator with its work buffers: once sized for a state dimension, a call
/// allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Dop853 {
    /// The twelve stage derivatives and the derivative at the new state.
    k: [Vec<f64>; STAGES + 1],
    stage: Vec<f64>,
    x: Vec<f64>,
    x8: Vec<f64>,
    /// The last call's only accepted step, if it took one: its length.
    single: Option<f64>,
    /// The extra stages and the interpolant's terms (see [`Dop853::prepare_dense`]).
    extra: [Vec<f64>; 3],
    dense: [Vec<f64>; 7],
}

/// The state at stage `S`: x + dt·Σ_{j<S} A[S][j]·k_j, the terms summed in stage order.
fn stage_state<const S: usize>(k: &[Vec<f64>], x: &[f64], dt: f64, out: &mut [f64]) {
    let n = out.len();
    let row = &A[S];
    let ks: [&[f64]; S] = first_n(k, n);
    let x = &x[..n];
    for i in 0..n {
        let mut acc = 0.0;
        for j in 0..S {
            if row[j] != 0.0 {
                acc += row[j] * ks[j][i];
            }
        }
        out[i] = x[i] + dt * acc;
    }
}

impl Dop853 {
    fn size(&mut self, n: usize) {
        if self.x.len() != n {
            for k in &mut self.k {
                k.resize(n, 0.0);
            }
            self.stage.resize(n, 0.0);
            self.x.resize(n, 0.0);
            self.x8.resize(n, 0.0);
            for v in self.extra.iter_mut().chain(&mut self.dense) {
                v.resize(n, 0.0);
            }
        }
    }

    /// After a call of [`Dop853::advance`] (or `advance_controlled`) that took a single
    /// accepted step over its whole `h`: builds the seventh-order interpolant of that step
    /// (three more evaluations of `field`, the same field over the same step) and returns
    /// true; false, doing nothing, when the call took more than one step.
    pub fn prepare_dense(&mut self, mut field: impl FnMut(f64, &[f64], &mut [f64])) -> bool {
        let Some(h) = self.single else {
            return false;
        };
        let n = self.x.len();
        // The step's evaluations in their order: k[12] holds the derivative at the old
        // state and k[0] the one at the new state since the swap.
        let order = |j: usize| match j {
            0 => STAGES,
            12 => 0,
            _ => j,
        };
        for e in 0..3 {
            self.stage.copy_from_slice(&self.x8);
            for (j, a) in A_EXTRA[e].iter().enumerate().take(13 + e) {
                if *a == 0.0 {
                    continue;
                }
                let kj = if j >= 13 {
                    &self.extra[j - 13]
                } else {
                    &self.k[order(j)]
                };
                let w = h * a;
                for (st, kv) in self.stage.iter_mut().zip(kj) {
                    *st += w * kv;
                }
            }
            let mut out = std::mem::take(&mut self.extra[e]);
            field(C_EXTRA[e] * h, &self.stage, &mut out);
            self.extra[e] = out;
        }
        let [d0, d1, d2, rest @ ..] = &mut self.dense;
        for i in 0..n {
            let (old, new) = (self.x8[i], self.x[i]);
            let (f_old, f_new) = (self.k[STAGES][i], self.k[0][i]);
            let delta = new - old;
            d0[i] = delta;
            d1[i] = h * f_old - delta;
            d2[i] = 2.0 * delta - h * (f_new + f_old);
        }
        for (row, term) in D.iter().zip(rest.iter_mut()) {
            term.fill(0.0);
            for (j, d) in row.iter().enumerate() {
                if *d == 0.0 {
                    continue;
                }
                let kj = if j >= 13 {
                    &self.extra[j - 13]
                } else {
                    &self.k[order(j)]
                };
                let w = h * d;
                for (t, kv) in term.iter_mut().zip(kj) {
                    *t += w * kv;
                }
            }
        }
        true
    }

    /// The interpolated state at `theta` (0 to 1) of the step [`Dop853::prepare_dense`]
    /// prepared, into `out`.
    pub fn dense_at(&self, theta: f64, out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            let mut y = 0.0;
            for (r, term) in self.dense.iter().rev().enumerate() {
                y += term[i];
                y *= if r % 2 == 0 { theta } else { 1.0 - theta };
            }
            *o = self.x8[i] + y;
        }
    }

    /// The error norm of the step just taken (Hairer's combination of the fifth- and
    /// third-order estimates), ≤ 1 to accept.
    fn error(&self, dt: f64, tol: &Tolerance, controlled: &[bool]) -> f64 {
        let n = self.x.len();
        let ks: [&[f64]; STAGES + 1] = first_n(&self.k, n);
        let (mut e5, mut e3) = (0.0, 0.0);
        let mut counted = 0usize;
        for (i, (x, x8)) in self.x.iter().zip(&self.x8[..n]).enumerate() {
            if controlled.get(i) == Some(&false) {
                continue;
            }
            counted += 1;
            let (mut a, mut b) = (0.0, 0.0);
            for s in ERROR_STAGES {
                a += E5[s] * ks[s][i];
                b += E3[s] * ks[s][i];
            }
            let scale = tol.atol + tol.rtol * x.abs().max(x8.abs());
            e5 += (a / scale).powi(2);
            e3 += (b / scale).powi(2);
        }
        let denominator = e5 + 0.01 * e3;
        if denominator > 0.0 {
            dt.abs() * e5 / (denominator * counted.max(1) as f64).sqrt()
        } else {
            0.0
        }
    }

    /// Advances `x` by `h` along ẋ = `field`(τ, x) (τ from 0 to h; `field` writes ẋ into its
    /// last argument), taking at most `tol.max_steps` internal steps; `first_step` is a
    /// suggestion (0 lets the integrator choose). On error `x` is unchanged.
    pub fn advance(
        &mut self,
        field: impl FnMut(f64, &[f64], &mut [f64]),
        x: &mut [f64],
        h: f64,
        first_step: f64,
        tol: &Tolerance,
    ) -> Result<Stats, IntegrationError> {
        self.advance_controlled(field, x, h, first_step, tol, &[])
    }

    /// As [`Dop853::advance`], with only the components i where `controlled[i]` is true (or
    /// beyond its length) under error control: the others are quadratures (integrals of
    /// functions of the state that feed nothing back) whose integrand has no faster content
    /// than the state, integrated with the steps the state needs.
    pub fn advance_controlled(
        &mut self,
        mut field: impl FnMut(f64, &[f64], &mut [f64]),
        x: &mut [f64],
        h: f64,
        first_step: f64,
        tol: &Tolerance,
        controlled: &[bool],
    ) -> Result<Stats, IntegrationError> {
        let first = first_step_of(tol, h, first_step)?;
        let n = x.len();
        self.size(n);
        self.x.copy_from_slice(x);
        let mut t = 0.0;
        field(0.0, &self.x, &mut self.k[0]);
        if !finite(&self.k[0]) || !finite(&self.x) {
            return Err(IntegrationError::NonFinite {
                at: 0.0,
                state: x.to_vec(),
            });
        }
        let mut dt = first;
        let mut stats = Stats {
            last_step: dt,
            ..Stats::default()
        };
        let mut proposed = dt;
        // No stretch on the retry of a rejected step (it would undo the shortening).
        let mut stretch = STRETCH;
        self.single = None;
        while t < h {
            if stats.accepted + stats.rejected >= tol.max_steps {
                return Err(IntegrationError::TooManySteps(tol.max_steps));
            }
            let last = t + stretch * dt >= h * (1.0 - 1e-14);
            if last {
                proposed = dt;
                dt = h - t;
            }
            for (s, c) in C.iter().enumerate().skip(1) {
                match s {
                    1 => stage_state::<1>(&self.k, &self.x, dt, &mut self.stage),
                    2 => stage_state::<2>(&self.k, &self.x, dt, &mut self.stage),
                    3 => stage_state::<3>(&self.k, &self.x, dt, &mut self.stage),
                    4 => stage_state::<4>(&self.k, &self.x, dt, &mut self.stage),
                    5 => stage_state::<5>(&self.k, &self.x, dt, &mut self.stage),
                    6 => stage_state::<6>(&self.k, &self.x, dt, &mut self.stage),
                    7 => stage_state::<7>(&self.k, &self.x, dt, &mut self.stage),
                    8 => stage_state::<8>(&self.k, &self.x, dt, &mut self.stage),
                    9 => stage_state::<9>(&self.k, &self.x, dt, &mut self.stage),
                    10 => stage_state::<10>(&self.k, &self.x, dt, &mut self.stage),
                    _ => stage_state::<11>(&self.k, &self.x, dt, &mut self.stage),
                }
                let tau = if last && *c == 1.0 { h } else { t + dt * c };
                field(tau, &self.stage, &mut self.k[s]);
            }
            let ks: [&[f64]; STAGES] = first_n(&self.k, n);
            let (x, x8) = (&self.x[..n], &mut self.x8[..n]);
            for i in 0..n {
                let mut acc = 0.0;
                for (s, b) in B.iter().enumerate() {
                    if *b != 0.0 {
                        acc += b * ks[s][i];
                    }
                }
                x8[i] = x[i] + dt * acc;
            }
            let end = if last { h } else { t + dt };
            let ok = finite(&self.x8);
            if ok {
                field(end, &self.x8, &mut self.k[STAGES]);
            }
            let err = if ok && finite(&self.k[STAGES]) {
                self.error(dt, tol, controlled)
            } else {
                f64::NAN
            };
            if !err.is_finite() {
                stats.rejected += 1;
                stretch = 1.0;
                dt *= 0.25;
                if dt < h * 1e-14 {
                    return Err(IntegrationError::NonFinite {
                        at: t,
                        state: self.x.clone(),
                    });
                }
                continue;
            }
            if err <= 1.0 {
                let shortened = last && dt < proposed;
                t = end;
                std::mem::swap(&mut self.x, &mut self.x8);
                // The derivative at the new state starts the next step.
                self.k.swap(0, STAGES);
                stats.accepted += 1;
                stretch = STRETCH;
                stats.last_step = dt;
                self.single = (stats.accepted == 1 && t == h).then_some(dt);
                let grow = if err == 0.0 {
                    10.0
                } else {
                    (0.9 * err.powf(-1.0 / 8.0)).clamp(0.2, 10.0)
                };
                dt *= grow;
                // After a last step shortened to end on h, its (small) error says little about
                // a full step: the step proposed before shortening stands.
                stats.next_step = if shortened { proposed } else { dt };
            } else {
                stats.rejected += 1;
                stretch = 1.0;
                dt *= (0.9 * err.powf(-1.0 / 8.0)).clamp(0.2, 1.0);
            }
        }
        x.copy_from_slice(&self.x);
        Ok(stats)
    }
}

/// Whether every component is finite (all of them looked at: no early exit to branch on).
fn finite(v: &[f64]) -> bool {
    v.iter().fold(true, |ok, c| ok & c.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_error_stages_hold_every_non_zero_error_weight() {
        for s in 0..=STAGES {
            let listed = ERROR_STAGES.contains(&s);
            assert_eq!(listed, E5[s] != 0.0 || E3[s] != 0.0, "stage {s}");
        }
    }

    #[test]
    fn the_coefficients_meet_the_order_conditions_of_the_quadrature_to_order_eight() {
        for (s, row) in A.iter().enumerate() {
            let sum: f64 = row.iter().sum();
            assert!(
                (sum - C[s]).abs() < 1e-13,
                "row {s}: Σ a = {sum}, c = {}",
                C[s]
            );
        }
        // Σ b c^(q−1) = 1/q for q = 1..8: the weights integrate polynomials of degree 7.
        for q in 1..=8 {
            let sum: f64 = B.iter().zip(&C).map(|(b, c)| b * c.powi(q - 1)).sum();
            assert!((sum - 1.0 / f64::from(q)).abs() < 1e-13, "q = {q}: {sum}");
        }
        // The error estimates vanish on constants.
        let e5: f64 = E5.iter().sum();
        let e3: f64 = E3.iter().sum();
        assert!(e5.abs() < 1e-13 && e3.abs() < 1e-13, "{e5} {e3}");
    }

    #[test]
    fn an_oscillator_over_ten_periods_meets_the_tolerance_with_few_steps() {
        // ẍ = −ω² x, exact x = cos ωt.
        let omega = 2.0 * std::f64::consts::PI;
        let mut x = [1.0, 0.0];
        let tol = Tolerance {
            rtol: 1e-10,
            atol: 1e-12,
            max_steps: 100_000,
        };
        let mut integrator = Dop853::default();
        let stats = integrator
            .advance(
                |_, x, dx| {
                    dx[0] = x[1];
                    dx[1] = -omega * omega * x[0];
                },
                &mut x,
                10.0,
                0.0,
                &tol,
            )
            .unwrap();
        assert!((x[0] - 1.0).abs() < 1e-8, "x(10) = {}", x[0]);
        assert!(x[1].abs() < 1e-7 * omega, "ẋ(10) = {}", x[1]);
        let steps = stats.accepted + stats.rejected;
        assert!(steps < 400, "{steps} steps for ten periods");
    }

    #[test]
    fn a_step_a_little_short_of_the_end_is_stretched_to_it_instead_of_leaving_a_sliver() {
        // ẋ = −x over 0.1 from a suggested step 5 % short: one step, not 0.095 and 0.005.
        let tol = Tolerance {
            rtol: 1e-10,
            atol: 1e-12,
            max_steps: 100,
        };
        let field = |_: f64, x: &[f64], dx: &mut [f64]| dx[0] = -x[0];
        let mut integrator = Dop853::default();
        let mut x = [1.0];
        let stats = integrator.advance(field, &mut x, 0.1, 0.095, &tol).unwrap();
        assert_eq!((stats.accepted, stats.rejected), (1, 0));
        assert!((x[0] - (-0.1f64).exp()).abs() < 1e-14, "x(0.1) = {}", x[0]);
        // A suggestion 20 % short is not stretched: it is the step the last call's error
        // control chose, and the rest of the interval is a step of its own.
        let mut x = [1.0];
        let stats = integrator.advance(field, &mut x, 0.1, 0.08, &tol).unwrap();
        assert_eq!(stats.accepted, 2);
        assert!((x[0] - (-0.1f64).exp()).abs() < 1e-14, "x(0.1) = {}", x[0]);
    }

    #[test]
    fn a_nonlinear_decay_converges_at_eighth_order_under_fixed_steps() {
        // ẋ = −x², x(0) = 1: x(t) = 1/(1 + t). One step of size h per call, error ∝ h⁸:
        // halving h divides the error over [0, 1] by about 2⁸ = 256.
        let tol = Tolerance {
            rtol: 1.0,
            atol: 1.0,
            max_steps: 100_000,
        };
        let error = |steps: usize| {
            let mut x = [1.0];
            let h = 1.0 / steps as f64;
            let mut integrator = Dop853::default();
            for _ in 0..steps {
                integrator
                    .advance(|_, x, dx| dx[0] = -x[0] * x[0], &mut x, h, h, &tol)
                    .unwrap();
            }
            (x[0] - 0.5).abs()
        };
        let (e1, e2) = (error(4), error(8));
        let ratio = e1 / e2;
        assert!(
            ratio > 150.0 && ratio < 450.0,
            "errors {e1:e}, {e2:e}: ratio {ratio}"
        );
    }

    #[test]
    fn the_interpolant_of_one_step_is_seventh_order_accurate_inside_it() {
        // One step of a twentieth of a period of ẍ = −ω² x: the interpolant within it is
        // as close to cos ωt as the step's end (a local error of order h⁸).
        let omega = 2.0 * std::f64::consts::PI;
        let field = |_: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = x[1];
            dx[1] = -omega * omega * x[0];
        };
        let h = 0.05;
        let loose = Tolerance {
            rtol: 1.0,
            atol: 1.0,
            max_steps: 10,
        };
        let mut integrator = Dop853::default();
        let mut x = [1.0, 0.0];
        integrator.advance(field, &mut x, h, h, &loose).unwrap();
        assert!(integrator.prepare_dense(field));
        let mut at = [0.0; 2];
        for k in 0..=10 {
            let theta = f64::from(k) / 10.0;
            integrator.dense_at(theta, &mut at);
            let exact = (omega * theta * h).cos();
            assert!(
                (at[0] - exact).abs() < 1e-9,
                "θ = {theta}: {} vs {exact}",
                at[0]
            );
        }
        integrator.dense_at(1.0, &mut at);
        assert!((at[0] - x[0]).abs() < 1e-14 && (at[1] - x[1]).abs() < 1e-13);
        // Two steps in one call: no interpolant.
        let mut x = [1.0, 0.0];
        integrator
            .advance(field, &mut x, 2.0 * h, h, &loose)
            .unwrap();
        assert!(!integrator.prepare_dense(field));
    }

    #[test]
    fn a_non_finite_field_is_refused_with_the_state_unchanged() {
        let mut x = [1.0];
        let before = x;
        let result = Dop853::default().advance(
            |_, x, dx| dx[0] = if x[0] > 1.05 { f64::NAN } else { 1.0 },
            &mut x,
            1.0,
            0.0,
            &Tolerance::default(),
        );
        assert!(result.is_err());
        assert_eq!(x, before);
    }
}
