#!/usr/bin/env python3
"""Runs a Quell parameter sweep on a Dask cluster.

The sweep is cut into shards by sample index; each shard is one Dask task that runs
`quell sweep SPEC --shard K/N --out OUT` on a worker, which writes OUT/shards/shard-K-of-N.csv
(atomically: a file there is always complete). When every shard is in, `quell sweep SPEC
--merge --out OUT` writes the same samples.csv, summary.json, summary.md and plots that a local
`quell sweep` writes, byte for byte.

Failures: a shard whose quell process fails (or whose worker dies) is retried by Dask
(`--retries`, default 2); a shard file that already exists (an earlier attempt, a run that was
interrupted, a worker lost after writing) is kept and not run again, so rerunning the same
command resumes a sweep. Shards of another split in OUT are refused (pass --fresh to drop them).

Workers must see the same paths as this script (a shared file system): the quell binary, the
spec, the FMU folder and OUT.

Examples:
  scripts/sweep_dask.py validate/sweeps/conical_maadc_mc.toml --local-workers 2
  scripts/sweep_dask.py my_sweep.toml --scheduler tcp://10.0.0.5:8786 --shards 64 --out /shared/run1

Exit codes: those of the merge (0 ok, 1 an assertion fails for too many samples, 2 error).
"""

import argparse
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent


def run_shard(quell, spec, fmus, out, k, n, jobs, fail_once=None):
    """One shard on a worker: ('kept' | 'ran', k, seconds, worker pid)."""
    target = pathlib.Path(out) / "shards" / f"shard-{k}-of-{n}.csv"
    if target.is_file():
        return ("kept", k, 0.0, os.getpid())
    # Test hook: the first attempt of this shard fails after its marker file is removed, as
    # a crashed quell process would.
    if fail_once is not None and os.path.exists(fail_once):
        os.remove(fail_once)
        raise RuntimeError(f"shard {k}/{n}: injected failure")
    started = time.perf_counter()
    result = subprocess.run(
        [quell, "--quiet", "sweep", spec, "--fmus", fmus, "--out", out,
         "--shard", f"{k}/{n}", "--jobs", str(jobs)],
        capture_output=True, text=True,
    )
    if result.returncode != 0:
        raise RuntimeError(
            f"shard {k}/{n}: quell exited {result.returncode}: {result.stderr.strip()}")
    return ("ran", k, time.perf_counter() - started, os.getpid())


def count_samples(quell, spec):
    result = subprocess.run([quell, "sweep", spec, "--count"], capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"sweep_dask: {result.stderr.strip()}")
    return int(result.stdout.strip())


def check_shard_folder(out, n, fresh):
    folder = pathlib.Path(out) / "shards"
    if not folder.is_dir():
        return
    others = [p.name for p in folder.glob("shard-*-of-*.csv") if not p.name.endswith(f"-of-{n}.csv")]
    if others and not fresh:
        sys.exit(f"sweep_dask: {folder} holds shards of another split ({', '.join(sorted(others)[:3])}…); "
                 "pass --fresh to drop them or use another --out")
    if fresh:
        for p in folder.iterdir():
            p.unlink()


def sweep(spec, out, client, shards=None, jobs=1, retries=2, quell=None, fmus=None,
          fresh=False, fail_once=None, quiet=False):
    """Runs the sweep's shards on `client`'s cluster and merges them; returns quell's exit code
    of the merge and the per-shard results."""
    from dask.distributed import as_completed

    quell = str(quell or ROOT / "target/release/quell")
    fmus = str(fmus or ROOT / "target/fmus")
    spec, out = str(pathlib.Path(spec).resolve()), str(pathlib.Path(out).resolve())
    samples = count_samples(quell, spec)
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    n = max(1, min(shards or 4 * workers, samples or 1))
    check_shard_folder(out, n, fresh)
    futures = [
        client.submit(run_shard, quell, spec, fmus, out, k, n, jobs,
                      fail_once if k == 1 else None,
                      retries=retries, pure=False)
        for k in range(n)
    ]
    done = []
    for future in as_completed(futures):
        done.append(future.result())
        if not quiet:
            print(f"sweep_dask: {len(done)}/{n} shards", file=sys.stderr, flush=True)
    merge = subprocess.run([quell] + (["--quiet"] if quiet else []) +
                           ["sweep", spec, "--fmus", fmus, "--out", out, "--merge"])
    return merge.returncode, sorted(done, key=lambda d: d[1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog=__doc__[__doc__.index("Examples:"):],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", help="the sweep file")
    parser.add_argument("--out", help="output folder, seen by every worker (default sweeps/<name>)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", help="address of a running Dask scheduler, e.g. tcp://host:8786")
    where.add_argument("--local-workers", type=int, default=2,
                       help="start a local cluster of this many single-threaded worker processes (default 2)")
    parser.add_argument("--shards", type=int, help="number of shards (default: 4 per worker)")
    parser.add_argument("--jobs", type=int, default=1, help="threads per shard (default 1)")
    parser.add_argument("--retries", type=int, default=2, help="retries of a failed shard (default 2)")
    parser.add_argument("--quell", help="the quell binary (default target/release/quell)")
    parser.add_argument("--fmus", help="FMU folder (default target/fmus)")
    parser.add_argument("--fresh", action="store_true", help="drop shard files already in OUT")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()

    from dask.distributed import Client, LocalCluster

    out = args.out
    if out is None:
        import tomllib
        with open(args.spec, "rb") as f:
            out = os.path.join("sweeps", tomllib.load(f)["name"])
    if args.scheduler:
        client = Client(args.scheduler)
    else:
        cluster = LocalCluster(n_workers=args.local_workers, threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        code, _ = sweep(args.spec, out, client, args.shards, args.jobs, args.retries, args.quell,
                        args.fmus, args.fresh, quiet=args.quiet)
    finally:
        client.close()
    sys.exit(code)


if __name__ == "__main__":
    main()
