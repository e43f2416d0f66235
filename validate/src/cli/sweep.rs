//! `quell sweep`: a parameter sweep over one case, on every core, as one shard of a cluster
//! run, or merging the shards a cluster wrote.

use super::Failure;
use quell_validate::sweep::spec::SweepSpec;
use quell_validate::sweep::summary::Summary;
use quell_validate::sweep::{Shard, Study};
use std::path::PathBuf;

/// Run a parameter sweep (one at a time, grid or Monte-Carlo) over one case of a scenario.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell sweep validate/sweeps/conical_maadc_mc.toml                 every sample, all cores
  quell sweep my_sweep.toml --out ci-sweep --jobs 2
  quell sweep my_sweep.toml --count                                 print the number of samples
  quell sweep my_sweep.toml --out shared/run1 --shard 3/16          one shard (a cluster worker)
  quell sweep my_sweep.toml --out shared/run1 --merge               merge the 16 shards

Writes samples.csv (one row per sample: parameters, metrics, assertion verdicts, error),
summary.json and summary.md (percentiles, worst sample, fraction failing each assertion, the
nominal sample's step error and its difference from the continuous-time reference) and one CDF
plot per metric. Sample i's parameters depend only
on the spec (and its seed) and i, so local, sharded and merged runs give the same files.
scripts/sweep_dask.py runs the shards on a Dask cluster. Exit 1 when a larger fraction of
samples fails an assertion than it allows.")]
pub struct Args {
    /// The sweep file.
    spec: PathBuf,
    /// Folder the scenario's FMU paths are relative to.
    #[arg(long, default_value = "target/fmus")]
    fmus: PathBuf,
    /// Output folder (default: sweeps/<name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run only shard K of N (writes <out>/shards/shard-K-of-N.csv; shard 0 also the nominal
    /// sample at h, at h/2 and by the continuous-time reference).
    #[arg(long, value_name = "K/N", conflicts_with = "merge")]
    shard: Option<Shard>,
    /// Merge the shard files in <out>/shards into the sweep's outputs.
    #[arg(long)]
    merge: bool,
    /// Print the number of samples and exit.
    #[arg(long, conflicts_with_all = ["shard", "merge"])]
    count: bool,
    /// Empty a non-empty output folder that no earlier run wrote.
    #[arg(long)]
    force: bool,
}

fn report(
    summary: &Summary,
    out: &std::path::Path,
    seconds: f64,
    quiet: bool,
) -> Result<(), Failure> {
    if !quiet {
        eprintln!(
            "{}: {} samples in {seconds:.1} s ({:.1} samples/s), {} runs failed, {:.2} % pass every assertion; summary: {}",
            summary.name,
            summary.samples,
            summary.samples as f64 / seconds.max(1e-9),
            summary.failed_runs,
            100.0 * summary.pass_fraction,
            out.join("summary.md").display()
        );
    }
    let failing: Vec<String> = summary
        .assertions
        .iter()
        .filter(|a| !a.holds)
        .map(|a| {
            format!(
                "{}: {} of {} samples fail ({:.4}; allowed {})",
                a.text, a.failed, summary.samples, a.fail_fraction, a.max_fail_fraction
            )
        })
        .collect();
    if failing.is_empty() {
        Ok(())
    } else {
        Err(Failure::check(format!(
            "sweep {}: {}",
            summary.name,
            failing.join("; ")
        )))
    }
}

pub fn run(args: Args, quiet: bool) -> Result<(), Failure> {
    let spec = SweepSpec::load(&args.spec)?;
    if args.count {
        println!("{}", spec.count());
        return Ok(());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("sweeps").join(&spec.name));
    let study = Study::open(spec, &args.fmus)?;
    for fmu in study.fmus() {
        super::simulate::check_description(fmu, false, quiet)?;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()
        .map_err(|e| Failure::error(format!("--jobs: {e}")))?;
    let started = std::time::Instant::now();
    if args.merge {
        let (rows, nominal) = study.read_shards(&out)?;
        let summary = study.write_outputs(&out, &rows, nominal.as_ref())?;
        return report(&summary, &out, started.elapsed().as_secs_f64(), quiet);
    }
    if let Some(shard) = args.shard {
        let range = shard.range(study.count());
        let progress = super::bar(quiet, range.len() as u64, "samples");
        pool.install(|| study.run_shard(shard, &out, &|| progress.inc(1)))?;
        progress.finish_and_clear();
        if !quiet {
            eprintln!(
                "{}: shard {}/{}, samples {}..{} in {:.1} s",
                study.spec.name,
                shard.k,
                shard.n,
                range.start,
                range.end,
                started.elapsed().as_secs_f64()
            );
        }
        return Ok(());
    }
    quell_validate::run::own_output_folder(&out, args.force)?;
    let progress = super::bar(quiet, study.count() as u64, "samples");
    let (rows, nominal) = pool.install(|| {
        rayon::join(
            || study.run_range(0..study.count(), &|| progress.inc(1)),
            || study.run_nominal(),
        )
    });
    progress.finish_and_clear();
    let summary = study.write_outputs(&out, &rows, Some(&nominal))?;
    report(&summary, &out, started.elapsed().as_secs_f64(), quiet)
}
