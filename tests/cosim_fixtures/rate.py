"""Build the C test FMU ``rate.c`` (FMI 2.0 CS, no flexobs code in it) with a chosen
DefaultExperiment stepSize: the "vendor FMU" of the multi-rate, isolation and CLI tests."""

from __future__ import annotations

import functools
import subprocess
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "rate.c"
GUID = "{5f1b7a52-24a0-4c1e-9a11-rate00000024}"

_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Rate" guid="{guid}"
    generationTool="flexobs tests (hand-written)" variableNamingConvention="flat"
    numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="rate" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="{start!r}" stopTime="{stop!r}" stepSize="{step!r}"/>
  <ModelVariables>
    <ScalarVariable name="a" valueReference="0" causality="parameter" variability="tunable">
      <Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="1" causality="parameter"
        variability="fixed"><Real start="1e300"/></ScalarVariable>
    <ScalarVariable name="fail_mode" valueReference="2" causality="parameter"
        variability="fixed"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="hold" valueReference="6" causality="parameter"
        variability="fixed"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="3" causality="input"><Real start="0"/>
      </ScalarVariable>
    <ScalarVariable name="y" valueReference="4" causality="output" variability="discrete"
        initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="n" valueReference="5" causality="output" variability="discrete"
        initial="calculated"><Integer/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@functools.cache
def _library(directory: Path) -> Path:
    import fmpy

    from flexobs.toolchain import find_compiler

    directory.mkdir(parents=True, exist_ok=True)
    lib = directory / "rate.so"
    headers = Path(fmpy.__file__).parent / "c-code"
    cmd = [find_compiler().path, "-shared", "-fPIC", "-O2", f"-I{headers}", str(SOURCE), "-o"]
    subprocess.run([*cmd, str(lib), "-lm"], check=True, capture_output=True)
    return lib


def build_rate_fmu(
    dest: Path, step_size: float, *, start_time: float = 0.0, stop_time: float = 1.0
) -> Path:
    """``dest`` (a .fmu): rate.c compiled for this platform, DefaultExperiment ``step_size``."""
    lib = _library(dest.parent / "rate-build")
    xml = _XML.format(guid=GUID, start=start_time, stop=stop_time, step=step_size)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        z.write(lib, "binaries/linux64/rate.so")
    return dest
