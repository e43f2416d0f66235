#!/usr/bin/env python3
"""Closed loops side by side: the same controller + plant FMU pair run by Quell's harness
(`quell case`), by libcosim (libcosimpy) and by a tight fmpy FMU2Slave loop.

Every run is a separate process pinned to one core (taskset -c 1); the runners are
interleaved, repeated (3 times by default) and the median wall time is reported, process
FMU loading included for all three (the Python packages imported before the clock starts;
for Quell the whole process, its CSV trace written). All three masters use the same algorithm
(Jacobi exchange, inputs held over the step, values recorded after each step, as libcosim
samples), and their traces are compared with the harness's so the comparison is fair.

Usage: scripts/venv.sh && .venv/bin/python scripts/bench_loops.py [--reps N]
Needs target/release/quell and target/fmus (scripts/package.sh)."""
import argparse
import csv
import json
import math
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
QUELL = ROOT / "target" / "release" / "quell"
FMUS = ROOT / "target" / "fmus"
PAIRS = {
    "SISO MAADC + FOPDT plant": ROOT / "tests" / "scenarios" / "bench_conical.toml",
    "MIMO 2×2 direct decoupling + four-tank": ROOT / "tests" / "scenarios" / "bench_four_tank.toml",
    "nonlinear MAADC + CSTR": ROOT / "tests" / "scenarios" / "bench_cstr.toml",
}


def signal(spec, t):
    """The scenario signal kinds the benchmark scenarios use."""
    kind = spec["type"]
    if kind == "constant":
        return spec["value"]
    if kind == "step":
        return spec["after"] if t >= spec["time"] else spec.get("before", 0.0)
    if kind == "sum":
        return sum(signal(s, t) for s in spec["terms"])
    raise ValueError(f"signal type {kind} is not used by the benchmark scenarios")


def config(scenario):
    s = tomllib.loads(Path(scenario).read_text())
    case = s["cases"][0]
    return {
        "fmus": {k: str(FMUS / v) for k, v in s["fmus"].items()},
        "parameters": {**s.get("parameters", {}), **case.get("parameters", {})},
        "signals": {**s.get("signals", {}), **case.get("signals", {})},
        "connections": s["connections"] + case.get("connections", []),
        "record": s["record"],
        "step": s["step"],
        "steps": int(round((s["stop"] - s.get("start", 0.0)) / s["step"])),
    }


def run_fmpy(cfg):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    slaves, dirs = {}, []
    for name, path in cfg["fmus"].items():
        md = read_model_description(path)
        d = extract(path)
        dirs.append(d)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=d,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        slaves[name] = (fmu, {v.name: v for v in md.modelVariables})

    def ref(q):
        fmu, var = q.split(".")
        f, vars_ = slaves[fmu]
        return f, vars_[var]

    def put(q, value):
        f, v = ref(q)
        if v.type == "Real":
            f.setReal([v.valueReference], [float(value)])
        elif v.type == "Integer":
            f.setInteger([v.valueReference], [int(value)])
        else:
            f.setBoolean([v.valueReference], [bool(value)])

    for q, v in cfg["parameters"].items():
        put(q, v)
    for f, _ in slaves.values():
        f.enterInitializationMode()
    for q, spec in cfg["signals"].items():
        put(q, signal(spec, 0.0))
    # Jacobi initialization: every connected input from its source at t0.
    for a, b in cfg["connections"]:
        fa, va = ref(a)
        put(b, fa.getReal([va.valueReference])[0])
    for f, _ in slaves.values():
        f.exitInitializationMode()
    sources = [(ref(a), ref(b)) for a, b in cfg["connections"]]
    signals = [(ref(q), spec) for q, spec in cfg["signals"].items()]
    record = [ref(q) for q in cfg["record"]]
    h, rows = cfg["step"], []
    for n in range(cfg["steps"]):
        t = n * h
        values = [fa.getReal([va.valueReference])[0] for (fa, va), _ in sources]
        for (f, v), spec in signals:
            f.setReal([v.valueReference], [float(signal(spec, t))])
        for ((_, _), (fb, vb)), value in zip(sources, values):
            fb.setReal([vb.valueReference], [value])
        for f, _ in slaves.values():
            f.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        rows.append([(n + 1) * h] + [f.getReal([v.valueReference])[0] for f, v in record])
    for f, _ in slaves.values():
        f.terminate()
        f.freeInstance()
    for d in dirs:
        shutil.rmtree(d, ignore_errors=True)
    return rows


def run_libcosim(cfg):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    h = cfg["step"]
    ex = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    slaves = {}
    for name, path in cfg["fmus"].items():
        slaves[name] = ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name=name))
    variables = {name: {v.name.decode(): v for v in ex.slave_variables(s)} for name, s in slaves.items()}

    def ref(q):
        fmu, var = q.split(".")
        v = variables[fmu][var]
        return slaves[fmu], v.reference, v.type

    for q, value in cfg["parameters"].items():
        s, r, ty = ref(q)
        if isinstance(value, bool):
            ex.boolean_initial_value(s, r, value)
        elif isinstance(value, int) and ty == 1:
            ex.integer_initial_value(s, r, value)
        else:
            ex.real_initial_value(s, r, float(value))
    for a, b in cfg["connections"]:
        sa, ra, _ = ref(a)
        sb, rb, _ = ref(b)
        ex.connect_real_variables(sa, ra, sb, rb)
    signals = [(ref(q), spec) for q, spec in cfg["signals"].items()]
    for (s, r, _), spec in signals:
        ex.real_initial_value(s, r, float(signal(spec, 0.0)))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    man = CosimManipulator.create_override()
    ex.add_manipulator(man)
    record = [ref(q) for q in cfg["record"]]
    rows = []
    for n in range(cfg["steps"]):
        for (s, r, _), spec in signals:
            man.slave_real_values(s, [r], [float(signal(spec, n * h))])
        if not ex.step():
            raise RuntimeError("libcosim step failed")
        rows.append([ex.status().current_time * 1e-9]
                    + [obs.last_real_values(s, [r])[0] for s, r, _ in record])
    return rows


def read_quell(out):
    with open(out) as f:
        rows = list(csv.reader(f))
    return [[float(v) for v in r] for r in rows[2:]]  # after-step rows, without t0


def timed(args, out):
    subprocess.run(["taskset", "-c", "1", sys.executable, __file__, *args, "--trace", str(out)],
                   check=True)
    result = json.loads(out.read_text())
    return result["seconds"], result["rows"]


def largest_difference(a, b):
    if len(a) != len(b):
        return math.inf
    return max(abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra[1:], rb[1:]))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--runner", help=argparse.SUPPRESS)
    p.add_argument("--scenario", help=argparse.SUPPRESS)
    p.add_argument("--trace", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.runner:
        # One run in its own process, timed from loading the FMUs to the last step (the
        # Python packages already imported; for Quell the whole `quell case` process,
        # its CSV trace included).
        cfg = config(a.scenario)
        if a.runner == "fmpy":
            import fmpy.fmi2  # noqa: F401
        elif a.runner == "libcosim":
            import libcosimpy.CosimExecution  # noqa: F401
        started = time.perf_counter()
        if a.runner == "quell":
            csv_out = Path(a.trace).with_suffix(".csv")
            subprocess.run([str(QUELL), "--quiet", "case", str(a.scenario), "loop", "--fmus", str(FMUS),
                            "--order", "jacobi", "--recording", "after-step", "--out", str(csv_out)],
                           check=True)
            seconds = time.perf_counter() - started
            rows = read_quell(csv_out)
        else:
            rows = run_fmpy(cfg) if a.runner == "fmpy" else run_libcosim(cfg)
            seconds = time.perf_counter() - started
        Path(a.trace).write_text(json.dumps({"seconds": seconds, "rows": rows}))
        return
    print("| loop | steps | Quell s | libcosim s | fmpy s | libcosim / Quell | fmpy / Quell | max trace difference (libcosim, fmpy) |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for label, scenario in PAIRS.items():
            times = {"quell": [], "libcosim": [], "fmpy": []}
            traces = {}
            for rep in range(a.reps):
                for runner in times:  # interleaved
                    out = Path(tmp) / f"{runner}.json"
                    seconds, traces[runner] = timed(["--runner", runner, "--scenario", str(scenario)], out)
                    times[runner].append(seconds)
            med = {k: statistics.median(v) for k, v in times.items()}
            d_lib = largest_difference(traces["quell"], traces["libcosim"])
            d_fmpy = largest_difference(traces["quell"], traces["fmpy"])
            print(f"| {label} | {config(scenario)['steps']} | {med['quell']:.3f} | {med['libcosim']:.3f} | "
                  f"{med['fmpy']:.3f} | {med['libcosim'] / med['quell']:.1f}× | {med['fmpy'] / med['quell']:.1f}× | "
                  f"{d_lib:.1e}, {d_fmpy:.1e} |", flush=True)


if __name__ == "__main__":
    main()
