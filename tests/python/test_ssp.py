"""`quell ssp export` proven in third-party SSP tools: the archive is valid against the SSP 1.0
schemas (fmpy's validating reader), libcosim loads it and its trace equals `quell case` in the
matching exchange order (Jacobi, inputs held, recorded after each step) to 1e-9, and fmpy's
simulate_ssp reproduces it too once its quirks are accounted for (see the test)."""
import json
import subprocess
import sys
import textwrap
import types

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd

from conftest import FMU_DIR, ROOT, SCENARIO, harness, harness_case, read_csv

RECORD = ["plant.y", "plant.y_measured", "controller.u", "controller.d_hat"]
JACOBI = ("--order", "jacobi", "--coupling", "hold", "--recording", "after-step")

LIBCOSIM = textwrap.dedent("""
    import json, sys
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    ssp, record, steps = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
    ex = CosimExecution.from_ssp_file(ssp)
    slaves = {s.name.decode(): s.index for s in ex.slave_infos()}
    def ref(q):
        fmu, var = q.split(".")
        for v in ex.slave_variables(slaves[fmu]):
            if v.name.decode() == var:
                return slaves[fmu], v.reference
        raise KeyError(q)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = [ref(q) for q in record]
    rows = []
    for n in range(steps):
        assert ex.step(), "libcosim step failed"
        rows.append([ex.status().current_time * 1e-9] + [obs.last_real_values(s, [r])[0] for s, r in refs])
    print(json.dumps({"slaves": sorted(slaves), "rows": rows}))
""")


def export(case, tmp_path, scenario=SCENARIO):
    ssp = tmp_path / f"{case}.ssp"
    harness("--quiet", "ssp", "export", scenario, "--case", case, "-o", ssp, "--fmus", FMU_DIR)
    return ssp


def libcosim(ssp, steps):
    result = subprocess.run(["taskset", "-c", "0", sys.executable, "-c", LIBCOSIM, str(ssp),
                             json.dumps(RECORD), str(steps)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_the_exported_archive_is_valid_ssp_1_0(tmp_path):
    ssp = export("aadc", tmp_path)
    ssd = read_ssd(str(ssp), validate=True)  # raises on a schema violation
    names = sorted(c.name for c in ssd.system.elements)
    assert names == ["controller", "plant", "signals"]
    connections = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
                   for c in ssd.system.connections}
    assert ("signals", "controller_r", "controller", "r") in connections
    assert ("controller", "u", "plant", "u") in connections
    plant = next(c for c in ssd.system.elements if c.name == "plant")
    values = {p.name: p.value for p in plant.parameterBindings[0].parameterValues[0].parameters}
    assert values == {"theta": "0.5"}


@pytest.mark.parametrize("case", ["imc", "maadc"])
def test_libcosim_runs_the_exported_archive_as_quell_case_runs(tmp_path, case):
    ours = harness_case(case, tmp_path, *JACOBI)
    steps = len(ours["time"]) - 1
    result = libcosim(export(case, tmp_path), steps)
    assert result["slaves"] == ["controller", "plant", "signals"]
    reference = np.array(result["rows"])
    np.testing.assert_allclose(ours["time"][1:], reference[:, 0], rtol=0, atol=1e-9)
    for i, name in enumerate(RECORD, start=1):
        scale = max(1.0, float(np.max(np.abs(reference[:, i]))))
        err = float(np.max(np.abs(ours[name][1:] - reference[:, i])))
        assert err <= 1e-9 * scale, f"{case} {name}: max difference {err}"


def test_fmpy_simulate_ssp_runs_the_exported_archive(tmp_path):
    """fmpy 0.3.32's simulate_ssp has four quirks, each accounted for here:
    it ignores the archive's parameter bindings (they are passed as its parameter_set, with
    names qualified by the component and Booleans as Python booleans, since it converts
    'false' to True); every connection starts at 0 instead of the outputs at t0 (so the case
    is shifted to start at rest: every signal is 0 at t0); each row is labelled with the
    time at the start of the step but holds the values after it; and it advances time by
    repeated addition, so after 500 steps of 0.01 s it stands at 4.999999999999938 s and the
    disturbance step at t = 5 s reaches the plant one step late. The traces are compared up
    to that step, and the late step is checked to be the only cause of the later difference."""
    text = SCENARIO.read_text()
    text = text.replace('{ type = "constant", value = 0.5 }', '{ type = "step", time = 1.0, after = 0.5 }')
    scenario = tmp_path / "at_rest.toml"
    scenario.write_text(text.replace('name = "closed_loop_short"', 'name = "closed_loop_at_rest"'))
    ssp = export("maadc", tmp_path, scenario)
    ssd = read_ssd(str(ssp), validate=True)
    parameters = []
    for component in ssd.system.elements:
        for binding in component.parameterBindings:
            for p in binding.parameterValues[0].parameters:
                value = {"true": True, "false": False}.get(p.value, p.value)
                parameters.append(types.SimpleNamespace(name=f"{component.name}.{p.name}", value=value))
    rows = simulate_ssp(str(ssp), stop_time=20.0, step_size=0.01,
                        parameter_set=types.SimpleNamespace(parameters=parameters))
    out = tmp_path / "ours.csv"
    harness("case", scenario, "maadc", "--fmus", FMU_DIR, "--out", out, *JACOBI)
    ours = read_csv(out)
    assert len(rows) >= 2000
    time = 0.0
    for _ in range(500):
        time += 0.01
    assert time < 5.0
    # Row k of fmpy holds the values at t_(k+1): ours[k + 1]. Up to the step at 5 s (row 499,
    # t = 5.0) and through the plant's dead time of 0.5 s after it, the traces agree.
    n = 549
    for name in ["plant.y", "controller.u", "controller.d_hat", "plant.y_measured"]:
        theirs = rows[name][:n]
        err = float(np.max(np.abs(ours[name][1:n + 1] - theirs)))
        assert err <= 1e-9 * max(1.0, float(np.max(np.abs(theirs)))), f"{name}: {err}"
    # The disturbance d1 = 0.3 from t = 5 s: in row 499 (t_500 = 5.0) fmpy's is still 0, one
    # step late; from row 500 on it is 0.3.
    assert rows["plant.d1"][499] == 0.0 and rows["plant.d1"][500] == 0.3
    assert float(np.max(np.abs(ours["plant.y"][1:2001] - rows["plant.y"][:2000]))) > 1e-3


def test_the_signal_source_fmu_passes_fmpy_validation_and_gives_the_signals(tmp_path):
    import zipfile
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    ssp = export("maadc", tmp_path)
    with zipfile.ZipFile(ssp) as z:
        name = next(n for n in z.namelist() if n.startswith("resources/Signals_"))
        fmu = tmp_path / "signals.fmu"
        fmu.write_bytes(z.read(name))
    assert validate_fmu(str(fmu)) == []
    result = simulate_fmu(str(fmu), stop_time=20.0, output_interval=0.01)
    t = result["time"]
    np.testing.assert_allclose(result["controller_r"], np.where(t >= 10.0 - 1e-9, 0.3, 0.5), atol=1e-12)
    np.testing.assert_allclose(result["plant_d1"], np.where(t >= 5.0 - 1e-9, 0.3, 0.0), atol=1e-12)
    np.testing.assert_allclose(result["plant_d2"], 0.1 * np.sin(0.5 * t), atol=1e-12)
