//! The parameter values of sample i, for each design; a function of the spec, the nominal
//! values and i alone, so that any split of the samples over workers gives the same values.

use super::spec::{Design, Distribution, ParameterSpec, SweepSpec};
use rand::SeedableRng;
use rand_distr::Distribution as _;

/// The values of every varied parameter in sample `index` (`nominal`: their nominal values,
/// in the spec's order).
pub fn sample(spec: &SweepSpec, nominal: &[f64], index: usize) -> Vec<f64> {
    match spec.design {
        Design::OneAtATime => one_at_a_time(&spec.parameters, nominal, index),
        Design::Grid => grid(&spec.parameters, nominal, index),
        Design::MonteCarlo => monte_carlo(&spec.parameters, nominal, spec.seed, index),
    }
}

fn level(p: &ParameterSpec, nominal: f64, k: usize) -> f64 {
    let x = p.levels().expect("checked")[k];
    if p.is_relative() {
        x * nominal
    } else {
        x
    }
}

fn one_at_a_time(parameters: &[ParameterSpec], nominal: &[f64], index: usize) -> Vec<f64> {
    let mut values = nominal.to_vec();
    let mut rest = index;
    if rest == 0 {
        return values;
    }
    rest -= 1;
    for (i, p) in parameters.iter().enumerate() {
        let n = p.levels().expect("checked").len();
        if rest < n {
            values[i] = level(p, nominal[i], rest);
            return values;
        }
        rest -= n;
    }
    unreachable!("sample {index} is past the design's end")
}

fn grid(parameters: &[ParameterSpec], nominal: &[f64], index: usize) -> Vec<f64> {
    let mut values = vec![0.0; parameters.len()];
    let mut rest = index;
    for (i, p) in parameters.iter().enumerate().rev() {
        let n = p.levels().expect("checked").len();
        values[i] = level(p, nominal[i], rest % n);
        rest /= n;
    }
    values
}

/// The seed of sample `index`'s generator: SplitMix64 of the sweep's seed and the index, so
/// that neighbouring samples get unrelated streams.
fn sample_seed(seed: u64, index: usize) -> u64 {
    let mut z = seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn monte_carlo(parameters: &[ParameterSpec], nominal: &[f64], seed: u64, index: usize) -> Vec<f64> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(sample_seed(seed, index));
    parameters
        .iter()
        .zip(nominal)
        .map(|(p, nominal)| {
            let x = match p.distribution.expect("checked") {
                Distribution::Uniform => {
                    rand_distr::Uniform::new(p.low.expect("checked"), p.high.expect("checked"))
                        .expect("checked")
                        .sample(&mut rng)
                }
                Distribution::Normal => {
                    rand_distr::Normal::new(p.mean.expect("checked"), p.sd.expect("checked"))
                        .expect("checked")
                        .sample(&mut rng)
                }
                Distribution::LogNormal => rand_distr::LogNormal::new(
                    p.median.expect("checked").ln(),
                    p.sigma.expect("checked"),
                )
                .expect("checked")
                .sample(&mut rng),
            };
            if p.relative {
                x * nominal
            } else {
                x
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> SweepSpec {
        SweepSpec::parse(text, "test.toml").unwrap()
    }

    const HEAD: &str =
        "name = \"s\"\ntitle = \"t\"\nscenario = \"x.toml\"\ncase = \"c\"\nmetrics = [\"m.iae\"]\n";

    #[test]
    fn one_at_a_time_starts_nominal_and_varies_one_parameter_each() {
        let s = spec(&format!(
            "{HEAD}design = \"one-at-a-time\"\n[[parameters]]\nname = \"a.x\"\nfactors = [0.9, 1.1]\n[[parameters]]\nname = \"a.y\"\nvalues = [5.0]\n"
        ));
        assert_eq!(s.count(), 4);
        let nominal = [2.0, 3.0];
        let all: Vec<Vec<f64>> = (0..4).map(|i| sample(&s, &nominal, i)).collect();
        assert_eq!(
            all,
            vec![
                vec![2.0, 3.0],
                vec![2.0 * 0.9, 3.0],
                vec![2.0 * 1.1, 3.0],
                vec![2.0, 5.0]
            ]
        );
    }

    #[test]
    fn grid_covers_every_combination_once() {
        let s = spec(&format!(
            "{HEAD}design = \"grid\"\n[[parameters]]\nname = \"a.x\"\nvalues = [1.0, 2.0, 3.0]\n[[parameters]]\nname = \"a.y\"\nvalues = [10.0, 20.0]\n"
        ));
        assert_eq!(s.count(), 6);
        let mut all: Vec<(u64, u64)> = (0..6)
            .map(|i| {
                let v = sample(&s, &[0.0, 0.0], i);
                (v[0] as u64, v[1] as u64)
            })
            .collect();
        assert_eq!(all[0], (1, 10));
        assert_eq!(all[1], (1, 20));
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 6);
    }

    #[test]
    fn monte_carlo_draws_depend_on_seed_and_index_only() {
        let text = |seed: u64| {
            format!(
                "{HEAD}design = \"monte-carlo\"\nsamples = 20000\nseed = {seed}\n[[parameters]]\nname = \"a.x\"\ndistribution = \"normal\"\nmean = 1.0\nsd = 0.1\nrelative = true\n[[parameters]]\nname = \"a.y\"\ndistribution = \"uniform\"\nlow = 2.0\nhigh = 4.0\n[[parameters]]\nname = \"a.z\"\ndistribution = \"log-normal\"\nmedian = 5.0\nsigma = 0.2\n"
            )
        };
        let s = spec(&text(7));
        let nominal = [10.0, 0.0, 0.0];
        let draws: Vec<Vec<f64>> = (0..20000).map(|i| sample(&s, &nominal, i)).collect();
        assert_eq!(draws[123], sample(&s, &nominal, 123));
        assert_ne!(draws[123], sample(&spec(&text(8)), &nominal, 123));
        let n = draws.len() as f64;
        let mean = |k: usize| draws.iter().map(|d| d[k]).sum::<f64>() / n;
        let sd = |k: usize| {
            let m = mean(k);
            (draws.iter().map(|d| (d[k] - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        // Sampling error of the mean: sd/sqrt(n) ≈ 0.007 for x; 5 of those.
        assert!((mean(0) - 10.0).abs() < 0.035, "{}", mean(0));
        assert!((sd(0) - 1.0).abs() < 0.03, "{}", sd(0));
        assert!(draws.iter().all(|d| (2.0..4.0).contains(&d[1])));
        assert!((mean(1) - 3.0).abs() < 0.03, "{}", mean(1));
        let mut logs: Vec<f64> = draws.iter().map(|d| d[2]).collect();
        logs.sort_by(f64::total_cmp);
        let median = logs[logs.len() / 2];
        assert!((median - 5.0).abs() < 0.05, "{median}");
    }
}
