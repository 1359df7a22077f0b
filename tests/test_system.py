"""The SSP system files: schema-valid, and the committed ssp/ folder in sync with the design."""

from __future__ import annotations

from pathlib import Path

import fmpy
import pytest
from artefacts import assert_current
from lxml import etree

from flexobs.constants import TS
from flexobs.reference import ExcitationConfig
from flexobs.ssp.ssv import read_ssv
from flexobs.ssp.system import (
    CONNECTIONS,
    excitation_parameters,
    variant_names,
    write_ssp_folder,
)

SCHEMA = Path(fmpy.__file__).parent / "ssp" / "schema"
REPO_SSP = Path(__file__).resolve().parents[1] / "ssp"


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    d = tmp_path_factory.mktemp("ssp")
    write_ssp_folder(d)
    return d


def test_ssd_and_ssv_validate_against_xsd(generated):
    ssd = etree.XMLSchema(file=str(SCHEMA / "SystemStructureDescription.xsd"))
    ssv = etree.XMLSchema(file=str(SCHEMA / "SystemStructureParameterValues.xsd"))
    for folder in (generated, REPO_SSP):
        assert ssd.validate(etree.parse(str(folder / "SystemStructure.ssd"))), ssd.error_log
        for f in sorted(folder.glob("*.ssv")):
            assert ssv.validate(etree.parse(str(f))), (f.name, ssv.error_log)


def test_ssd_structure(generated):
    root = etree.parse(str(generated / "SystemStructure.ssd")).getroot()
    ns = {"ssd": root.nsmap["ssd"]}
    comps = [c.get("name") for c in root.iterfind(".//ssd:Component", ns)]
    assert comps == ["Excitation", "Plant", "Observer", "DisturbanceObserver"]
    cons = [
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in root.iterfind(".//ssd:Connection", ns)
    ]
    assert tuple(cons) == CONNECTIONS
    step = root.find(".//{*}FixedStepMaster")
    assert float(step.get("stepSize")) == TS


def test_committed_ssp_folder_is_in_sync(generated):
    """ssp/ is generated (python -m flexobs.ssp.system ssp); a stale copy would mislead users.
    Its matrices are compared to their norm (tests/artefacts.py: the last digits of a design
    depend on the CPU and BLAS that made it)."""

    def ssp_files(folder):  # the SSP files; ssp/ also holds its package-data marker
        return sorted(p.name for p in folder.iterdir() if p.suffix in (".ssd", ".ssv"))

    names = ssp_files(generated)
    assert names == ssp_files(REPO_SSP) and len(names) == len(list(generated.iterdir()))
    for name in names:
        if not name.endswith(".ssv"):
            continue
        a, b = read_ssv(generated / name), read_ssv(REPO_SSP / name)
        assert a.keys() == b.keys(), name
        assert_current(b, a, name, scalar_rtol=1e-12)


def test_variants_listed_are_the_feasible_ones():
    names = variant_names()
    assert "6L+coulomb+do" in names and "5L+do" not in names and "7K+coulomb+do" not in names
    assert len(names) == 6 * 2 + 3 * 2


def test_excitation_parameters_flatten_speeds():
    p = excitation_parameters(ExcitationConfig(kind="slow", speeds=(0.1, 0.3)))
    assert p["kind"] == 1 and p["n_speeds"] == 2 and p["speed[2]"] == 0.3 and p["speed[5]"] == 0
