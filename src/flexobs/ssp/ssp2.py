"""Our FMI 3 clocked system as an SSP 2.0 archive (``flexobs-fmi3-ssp2.ssp``).

SSP 1.0 has no clock connectors, so in ``flexobs-fmi3.ssp`` the FMUs' input clocks are left to
the master's convention (ARCHITECTURE Sec. 5).  SSP 2.0 states them: the root system gets one
input clock connector per clock the FMUs declare (``tick``, every Ts, and the Observer's
``schedule``), ``ssc:Clock`` with the FMUs' interval; every component gets a connector for each
of its input clocks, and a clocked connection joins them; each clocked data connector names its
clock (``ssd:Clock``).  Components, connections, bindings and parameter sets are those of
``SystemStructure.ssd``, so a run equals flexobs-fmi3.ssp's bit for bit.
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

from lxml import etree

from flexobs.cosim.description import FmuDescription, read_fmu_description
from flexobs.cosim.xsd import NS
from flexobs.errors import DesignError

__all__ = ["ssd_2_0", "package_ssp2"]


def _q(prefix: str, local: str) -> str:
    return f"{{{NS[prefix]}}}{local}"


def ssd_2_0(ssd_1_0: bytes, fmus: dict[str, FmuDescription]) -> bytes:
    """The SSP 2.0 SSD of an SSP 1.0 SSD whose components are the FMI 3 ``fmus`` (by
    component name): version 2.0 and the clock connectors and clocked connections."""
    root = etree.fromstring(ssd_1_0)
    root.set("version", "2.0")
    system = root.find("ssd:System", NS)
    clocks: dict[str, tuple[str | None, str | None]] = {}  # name -> (variability, interval)
    for comp in system.iterfind("ssd:Elements/ssd:Component", NS):
        name = comp.get("name")
        fmu = fmus[name]
        cons = comp.find("ssd:Connectors", NS)
        for con in cons.iterfind("ssd:Connector", NS):
            var = fmu.variables[con.get("name")]
            for clock in var.clocks:  # SSP 2.0: a connector names the clocks it is clocked by
                etree.SubElement(con, _q("ssd", "Clock"), name=clock)
        for c in fmu.input_clocks:
            seen = clocks.setdefault(c.name, (c.interval_variability, c.interval_text))
            if seen != (c.interval_variability, c.interval_text):
                raise DesignError(
                    f"clock {c.name} of {name} ({c.interval_text} s) differs from another "
                    f"component's ({seen[1]} s)"
                )
            con = etree.SubElement(cons, _q("ssd", "Connector"), name=c.name, kind="input")
            etree.SubElement(con, _q("ssc", "Clock"), _attrs(c.interval_variability, None))
    own = etree.Element(_q("ssd", "Connectors"))
    for name, (variability, interval) in clocks.items():
        con = etree.SubElement(own, _q("ssd", "Connector"), name=name, kind="input")
        etree.SubElement(con, _q("ssc", "Clock"), _attrs(variability, interval))
    system.insert(0, own)  # TElement: Connectors come first
    links = system.find("ssd:Connections", NS)
    for comp in system.iterfind("ssd:Elements/ssd:Component", NS):
        for c in fmus[comp.get("name")].input_clocks:
            etree.SubElement(
                links,
                _q("ssd", "Connection"),
                startConnector=c.name,
                endElement=comp.get("name"),
                endConnector=c.name,
            )
    etree.indent(root, space="  ")
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8")


def _attrs(variability: str | None, interval: str | None) -> dict[str, str]:
    out = {"intervalVariability": variability or "constant"}
    if interval is not None:
        out["intervalDecimal"] = interval
    return out


def package_ssp2(ssp_path: str | Path, fmu_dir: str | Path, ssp_folder: str | Path) -> Path:
    """``flexobs-fmi3-ssp2.ssp``: :func:`flexobs.ssp.system.package_ssp` of the FMI 3 FMUs with
    its SystemStructure.ssd replaced by :func:`ssd_2_0` of it."""
    from flexobs.outputs import write_atomic
    from flexobs.ssp.system import COMPONENT_NAMES, package_ssp

    fmu_dir, ssp_folder = Path(fmu_dir), Path(ssp_folder)
    fmus = {n: read_fmu_description(fmu_dir / f"{n}.fmu", f"{n}.fmu") for n in COMPONENT_NAMES}
    if any(f.fmi_version != 3 for f in fmus.values()):
        raise DesignError(f"{ssp_path}: the SSP 2.0 system is the FMI 3 one ({fmu_dir})")
    text = ssd_2_0((ssp_folder / "SystemStructure.ssd").read_bytes(), fmus)
    with tempfile.TemporaryDirectory(prefix="flexobs-ssp2-") as tmp:
        one = package_ssp(Path(tmp) / "one.ssp", fmu_dir, ssp_folder)

        def write(target: Path) -> None:
            with zipfile.ZipFile(one) as zin, zipfile.ZipFile(target, "w") as zout:
                for item in zin.infolist():
                    data = zin.read(item.filename)
                    if item.filename == "SystemStructure.ssd":
                        data = text
                    zout.writestr(item, data)

        return write_atomic(Path(ssp_path), write)
