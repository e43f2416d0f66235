"""Every packaged FMU, controllers and plants, run alone by fmpy's simulate_fmu and by the
harness from the same input table: every output agrees to 1e-9 (relative to its scale)."""
import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from conftest import FMU_DIR, fmus, harness, read_csv

STEPS = 300


def real_variables(md, causality):
    return [v.name for v in md.modelVariables if v.causality == causality and v.type == "Real"]


def input_table(names, step):
    """Smooth, distinct signals (no jumps, so interpolation conventions cannot matter)."""
    t = np.arange(STEPS + 1) * step
    stop = STEPS * step
    table = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    table["time"] = t
    for k, n in enumerate(names):
        omega = 2.0 * np.pi * (k + 1.5) / stop
        table[n] = 0.3 * (k + 1) * (1.0 - np.exp(-3.0 * t / stop)) + 0.05 * np.sin(omega * t)
    return table


@pytest.mark.parametrize("fmu", fmus(), ids=lambda p: p.stem)
def test_fmu_alone_matches_fmpy(tmp_path, fmu):
    md = read_model_description(str(fmu))
    step = float(md.defaultExperiment.stepSize)
    inputs, outputs = real_variables(md, "input"), real_variables(md, "output")
    assert outputs, "every Quell FMU has real outputs"
    stop = STEPS * step
    # A signal source has no inputs: both run it without an input table.
    table = input_table(inputs, step) if inputs else None
    reference = simulate_fmu(str(fmu), stop_time=stop, step_size=step, output_interval=step,
                             input=table, output=outputs)
    given = []
    if inputs:
        inp = tmp_path / "input.csv"
        with open(inp, "w") as f:
            f.write(",".join(f'"{n}"' for n in ["time"] + inputs) + "\n")
            for row in table:
                f.write(",".join(repr(float(row[n])) for n in ["time"] + inputs) + "\n")
        given = ["--input", inp]
    out = tmp_path / "harness.csv"
    harness("simulate", fmu, *given, "--stop", stop, "--step", step,
            "--record", ",".join(outputs), "--recording", "after-step", "--out", out)
    ours = read_csv(out)
    assert len(ours["time"]) == len(reference)
    moved = False
    for name in outputs:
        scale = max(1.0, float(np.max(np.abs(reference[name]))))
        err = np.max(np.abs(ours[name] - reference[name]))
        assert err <= 1e-9 * scale, f"{name}: max difference {err}"
        moved |= float(np.ptp(reference[name])) > 1e-6
    assert moved, "the inputs (or the source's own signals) must move some output"
