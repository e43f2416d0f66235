"""A short Gauss-Seidel master written with fmpy's FMU2Slave co-simulates controller + plant;
its trace equals the Rust harness's trace to 1e-9."""
import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from conftest import BASE, CASES, FMU_DIR, STEP, STOP, harness_case, signals

RECORD = ["controller.r", "plant.y", "plant.y_measured", "controller.u", "controller.d_hat"]


class Slave:
    def __init__(self, path, name):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0, stopTime=STOP)

    def set(self, name, value):
        v = self.vars[name]
        if v.type == "Real":
            self.fmu.setReal([v.valueReference], [float(value)])
        elif v.type == "Integer":
            self.fmu.setInteger([v.valueReference], [int(value)])
        else:
            self.fmu.setBoolean([v.valueReference], [bool(value)])

    def get(self, name):
        return self.fmu.getReal([self.vars[name].valueReference])[0]

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def gauss_seidel(case):
    slaves = {"controller": Slave(FMU_DIR / "FopdtImcMdob.fmu", "controller"),
              "plant": Slave(FMU_DIR / "FopdtPlant.fmu", "plant")}

    def put(qualified, value):
        fmu, var = qualified.split(".")
        slaves[fmu].set(var, value)

    def get(qualified):
        fmu, var = qualified.split(".")
        return slaves[fmu].get(var)

    for k, v in {**BASE, **CASES[case]}.items():
        put(k, v)
    for s in slaves.values():
        s.fmu.enterInitializationMode()
    for k, v in signals(0.0).items():
        put(k, v)
    for s in slaves.values():
        s.fmu.exitInitializationMode()
    n_steps = int(round(STOP / STEP))
    rows = []
    for n in range(n_steps + 1):
        t = n * STEP
        for k, v in signals(t).items():
            put(k, v)
        put("controller.y", get("plant.y_measured"))
        put("plant.u", get("controller.u"))
        rows.append([t] + [get(r) for r in RECORD])
        if n < n_steps:
            for s in slaves.values():
                s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
    for s in slaves.values():
        s.close()
    return np.array(rows)


@pytest.mark.parametrize("case", sorted(CASES))
def test_fmu2slave_master_matches_harness(tmp_path, case):
    reference = gauss_seidel(case)
    ours = harness_case(case, tmp_path)
    assert len(ours["time"]) == len(reference)
    np.testing.assert_allclose(ours["time"], reference[:, 0], rtol=0, atol=1e-12)
    for i, name in enumerate(RECORD, start=1):
        scale = max(1.0, float(np.max(np.abs(reference[:, i]))))
        err = float(np.max(np.abs(ours[name] - reference[:, i])))
        assert err <= 1e-9 * scale, f"{case} {name}: max difference {err}"
    y = ours["plant.y"]
    assert abs(y[-1] - ours["controller.r"][-1]) < 0.1, "the loop must track"
