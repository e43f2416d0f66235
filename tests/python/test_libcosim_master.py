"""libcosim (through libcosimpy), an independent master, co-simulates controller + plant with
its Jacobi-type fixed-step algorithm; the harness in Jacobi mode (recording after each step,
as libcosim's observers sample) gives the same trace to 1e-9.

libcosim is run in a subprocess pinned to one core: its thread pool is erratic on two."""
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import BASE, CASES, FMU_DIR, STEP, STOP, harness_case

RECORD = ["plant.y", "plant.y_measured", "controller.u", "controller.d_hat"]

SCRIPT = textwrap.dedent("""
    import json, math, sys
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimManipulator import CosimManipulator
    log_output_level(CosimLogLevel.ERROR)
    cfg = json.loads(sys.argv[1])
    step_ns = int(round(cfg["step"] * 1e9))
    ex = CosimExecution.from_step_size(step_size=step_ns)
    slaves = {}
    for name, path in cfg["fmus"].items():
        local = CosimLocalSlave(fmu_path=path, instance_name=name)
        slaves[name] = ex.add_local_slave(local)
    def ref(q):
        fmu, var = q.split(".")
        for v in ex.slave_variables(slaves[fmu]):
            if v.name.decode() == var:
                return slaves[fmu], v.reference, v.type
        raise KeyError(q)
    for q, value in cfg["parameters"].items():
        s, r, ty = ref(q)
        if isinstance(value, bool):
            ex.boolean_initial_value(s, r, value)
        elif isinstance(value, int) and ty == 1:
            ex.integer_initial_value(s, r, value)
        else:
            ex.real_initial_value(s, r, float(value))
    for a, b in cfg["connections"]:
        sa, ra, _ = ref(a); sb, rb, _ = ref(b)
        ex.connect_real_variables(sa, ra, sb, rb)
    def signals(t):
        return {"controller.r": 0.5 + (-0.2 if t >= 10.0 else 0.0),
                "plant.d1": 0.3 if t >= 5.0 else 0.0,
                "plant.d2": 0.1 * math.sin(0.5 * t)}
    for q, v in signals(0.0).items():
        s, r, _ = ref(q)
        ex.real_initial_value(s, r, v)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    man = CosimManipulator.create_override()
    ex.add_manipulator(man)
    record = [ref(q) for q in cfg["record"]]
    rows = []
    for n in range(int(round(cfg["stop"] / cfg["step"]))):
        for q, v in signals(n * cfg["step"]).items():
            s, r, _ = ref(q)
            man.slave_real_values(s, [r], [v])
        assert ex.step(), "libcosim step failed"
        rows.append([ex.status().current_time * 1e-9] + [obs.last_real_values(s, [r])[0] for s, r, _ in record])
    print(json.dumps(rows))
""")


def libcosim(case):
    params = {**BASE, **CASES[case]}
    cfg = {
        "step": STEP, "stop": STOP, "record": RECORD, "parameters": params,
        "fmus": {"controller": str(FMU_DIR / "FopdtImcMdob.fmu"), "plant": str(FMU_DIR / "FopdtPlant.fmu")},
        "connections": [["plant.y_measured", "controller.y"], ["controller.u", "plant.u"]],
    }
    result = subprocess.run(["taskset", "-c", "0", sys.executable, "-c", SCRIPT, json.dumps(cfg)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    return np.array(json.loads(result.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("case", sorted(CASES))
def test_libcosim_matches_harness_in_jacobi_mode(tmp_path, case):
    reference = libcosim(case)
    ours = harness_case(case, tmp_path, "--order", "jacobi", "--recording", "after-step")
    # libcosim's observer samples after each step; the harness's first row is t0.
    assert len(ours["time"]) == len(reference) + 1
    np.testing.assert_allclose(ours["time"][1:], reference[:, 0], rtol=0, atol=1e-9)
    for i, name in enumerate(RECORD, start=1):
        scale = max(1.0, float(np.max(np.abs(reference[:, i]))))
        err = float(np.max(np.abs(ours[name][1:] - reference[:, i])))
        assert err <= 1e-9 * scale, f"{case} {name}: max difference {err}"


def test_jacobi_and_gauss_seidel_differ(tmp_path):
    """The two orders are different algorithms: the comparison above is not trivially met."""
    jacobi = harness_case("aadc", tmp_path, "--order", "jacobi")
    gs = harness_case("aadc", tmp_path)
    assert np.max(np.abs(jacobi["controller.u"] - gs["controller.u"])) > 1e-3
