#!/usr/bin/env python3
"""Benchmark of the sweep backends: the same sweep with `quell sweep` on every core (rayon) and
with scripts/sweep_dask.py on a local Dask cluster of as many single-threaded workers; samples
per second, the cluster's overhead per sample, and whether both wrote the same files.

Examples:
  scripts/bench_sweep.py                                   the 10 000-sample conical MAADC sweep
  scripts/bench_sweep.py --samples 200                     a quick run of the same sweep
  scripts/bench_sweep.py my_sweep.toml --workers 8 --shards 64
"""

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import sweep_dask  # noqa: E402

FILES = ["samples.csv", "summary.json", "summary.md"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog=__doc__[__doc__.index("Examples:"):],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", nargs="?", default=str(ROOT / "validate/sweeps/conical_maadc_mc.toml"))
    parser.add_argument("--samples", type=int, help="another number of Monte-Carlo samples")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 2,
                        help="rayon threads and Dask workers (default: one per core)")
    parser.add_argument("--shards", type=int, help="Dask shards (default: 4 per worker)")
    args = parser.parse_args()
    quell = ROOT / "target/release/quell"
    work = pathlib.Path(tempfile.mkdtemp(prefix="quell-bench-sweep-"))
    spec = pathlib.Path(args.spec).resolve()
    if args.samples:
        text = spec.read_text()
        scenario = (spec.parent / tomllib.loads(text)["scenario"]).resolve()
        lines = []
        for line in text.splitlines():
            if line.startswith("samples ="):
                line = f"samples = {args.samples}"
            elif line.startswith("scenario ="):
                line = f'scenario = "{scenario}"'
            lines.append(line)
        spec = work / spec.name
        spec.write_text("\n".join(lines) + "\n")
    samples = int(subprocess.run([quell, "sweep", spec, "--count"], capture_output=True,
                                 text=True, check=True).stdout)

    started = time.perf_counter()
    local = subprocess.run([quell, "--quiet", "sweep", spec, "--out", work / "local",
                            "--jobs", str(args.workers)])
    t_local = time.perf_counter() - started
    if local.returncode not in (0, 1):
        sys.exit(f"bench_sweep: the local run failed ({local.returncode})")

    from dask.distributed import Client, LocalCluster
    started = time.perf_counter()
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)
    t_start = time.perf_counter() - started
    started = time.perf_counter()
    code, shards = sweep_dask.sweep(spec, work / "dask", client, args.shards, quiet=True)
    t_dask = time.perf_counter() - started
    client.close()
    cluster.close()
    if code not in (0, 1):
        sys.exit(f"bench_sweep: the Dask run failed ({code})")
    same = all((work / "local" / f).read_bytes() == (work / "dask" / f).read_bytes() for f in FILES)
    print(f"sweep: {spec.name}, {samples} samples (+3 nominal-accuracy runs), "
          f"{args.workers} workers, {len(shards)} Dask shards")
    print("| backend | wall s | samples/s | overhead per sample vs local |")
    print("|---|---:|---:|---:|")
    print(f"| local (rayon, {args.workers} threads) | {t_local:.1f} | {samples / t_local:.1f} | – |")
    print(f"| Dask local cluster ({args.workers} workers), cluster start excluded | {t_dask:.1f} | "
          f"{samples / t_dask:.1f} | {1e3 * (t_dask - t_local) / samples:.2f} ms |")
    print(f"| Dask, cluster start ({t_start:.1f} s) included | {t_dask + t_start:.1f} | "
          f"{samples / (t_dask + t_start):.1f} | {1e3 * (t_dask + t_start - t_local) / samples:.2f} ms |")
    print(f"files identical: {same}")
    shutil.rmtree(work)
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
