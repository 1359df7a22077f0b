"""Whether the independent importers take a long String parameter from a bound .ssv (issue 27
part 1's FMI 2 candidate, docs/fmus.md: the LPV tables as one checksummed String of ~35 kB in
the place of 3,234 scalar parameters). A two-variable pythonfmu FMU made here reports the
length of its String parameter `s`; an SSP binds a 40,000-character value to it. Each importer
runs in a fresh process (tests/importer_cases/run_importer.py); skipped only where the importer
cannot be loaded."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent
LENGTH = 40_000

SLAVE = """
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String


class Probe(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.s = ""
        self.n = 0.0
        self.register_variable(
            String("s", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
        )
        self.register_variable(Real("n", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.n = float(len(self.s))
        return True
"""

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="probe"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">
  <ssd:System name="system">
    <ssd:Elements>
      <ssd:Component name="P" source="resources/Probe.fmu">
        <ssd:Connectors><ssd:Connector name="n" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings><ssd:ParameterBinding source="resources/p.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
</ssd:SystemStructureDescription>
"""

SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="p"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssv:Parameters><ssv:Parameter name="s"><ssv:String value="{value}"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


@pytest.fixture(scope="module")
def probe_ssp(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("probe")
    (tmp / "probe_slave.py").write_text(SLAVE)
    build = [sys.executable, "-m", "pythonfmu", "build", "-f", "probe_slave.py", "-d", "."]
    r = subprocess.run(build, cwd=tmp, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    ssp = tmp / "probe.ssp"
    value = "".join("0123456789abcdef"[i % 16] for i in range(LENGTH))
    with zipfile.ZipFile(ssp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", SSD)
        z.writestr("resources/p.ssv", SSV.format(value=value))
        z.write(tmp / "Probe.fmu", "resources/Probe.fmu")
    return ssp


@pytest.mark.parametrize("importer", ["libcosim", "ecos"])
def test_a_40_kb_string_parameter_from_a_bound_ssv_reaches_the_fmu(probe_ssp, importer, tmp_path):
    out = tmp_path / "out.npz"
    args = [sys.executable, str(HERE / "importer_cases" / "run_importer.py"), importer]
    args += [str(probe_ssp), "3", str(out), "--parameter-set", "p", "P.n"]
    env = dict(os.environ, TMPDIR=str(tmp_path))
    r = subprocess.run(args, capture_output=True, text=True, timeout=120, env=env)
    if r.returncode == 3 and r.stdout.startswith("UNAVAILABLE:"):
        pytest.skip(f"{importer}: {r.stdout.strip()}")
    assert r.returncode == 0, f"{r.stdout}\n{r.stderr[-3000:]}"
    with np.load(out) as z:
        n = z["P.n"]
    assert n[1:].tolist() == [LENGTH, LENGTH]  # sample 0 is before the first step
