"""fmpy referees what `quell identify` writes: the controller and model FMUs pass fmpy's
validation, and the controller's steady start (parameters from the spec's [start]) holds
the operating point when fmpy runs it alone."""
import numpy as np
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from conftest import ROOT, FMU_DIR, harness


def identify_tank(tmp_path):
    harness("package", "--plant", ROOT / "tests/identify/tank_plant.toml", "--out", tmp_path / "fmus")
    out = tmp_path / "id"
    harness("identify", "--plant-fmu", tmp_path / "fmus/SquareRootTank.fmu", "--input", "u",
            "--output", "y_measured", "--u0", "0.5", "--du", "0.001", "--step", "0.01",
            "--name", "TankMaadc", "--out", out)
    return out


def test_identified_fmus_pass_fmpy_validation(tmp_path):
    out = identify_tank(tmp_path)
    for name in ["TankMaadc.fmu", "TankMaadcModel.fmu"]:
        assert validate_fmu(str(out / name)) == [], name


def test_the_steady_start_holds_the_operating_point_in_fmpy(tmp_path):
    out = identify_tank(tmp_path)
    fmu = str(out / "TankMaadc.fmu")
    md = read_model_description(fmu)
    start = {v.name: v.start for v in md.modelVariables}
    assert start["steady_start"] == "true"
    u0, y0 = float(start["u_start"]), float(start["y_start"])
    assert abs(u0 - 0.5) < 1e-12 and abs(y0 - 1.0) < 1e-6
    signals = np.array([(0.0, y0, y0), (20.0, y0, y0)], dtype=[("time", float), ("r", float), ("y", float)])
    result = simulate_fmu(fmu, start_time=0.0, stop_time=20.0, output_interval=0.01, input=signals,
                          output=["u"])
    assert np.max(np.abs(result["u"] - u0)) < 1e-9


def test_the_worked_example_designs_a_controller_fmpy_accepts(tmp_path):
    out = tmp_path / "heater"
    harness("identify", "--data", ROOT / "examples/heater/step_test.csv", "--input", "u",
            "--output", "y_measured", "--plant-fmu", FMU_DIR / "FopdtPlant.fmu", "--set", "K=2",
            "--set", "T=10", "--set", "theta=1", "--u-min", "0", "--u-max", "100",
            "--name", "HeaterMaadc", "--out", out)
    assert validate_fmu(str(out / "HeaterMaadc.fmu")) == []
    md = read_model_description(str(out / "HeaterMaadc.fmu"))
    start = {v.name: v.start for v in md.modelVariables}
    assert float(start["u_min"]) == 0.0 and float(start["u_max"]) == 100.0
