"""fmpy, the external referee, finds no problem in any FMU Quell builds."""
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from conftest import fmus, FMU_DIR


def test_every_fmu_is_packaged():
    names = {p.name for p in fmus()}
    assert {"FopdtImcMdob.fmu", "FopdtPlant.fmu", "ConicalTankMaadc.fmu", "TestProblemBAadc.fmu",
            "TestProblemBMaadc.fmu", "TestProblemB.fmu"} <= names


@pytest.mark.parametrize("fmu", fmus(), ids=lambda p: p.name)
def test_validate_fmu_reports_no_problems(fmu):
    assert validate_fmu(str(fmu)) == []


@pytest.mark.parametrize("fmu", fmus(), ids=lambda p: p.name)
def test_fmpy_validate_command_exits_zero(fmu):
    fmpy = Path(sys.executable).parent / "fmpy"
    result = subprocess.run([str(fmpy), "validate", str(fmu)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "No problems found" in result.stdout
