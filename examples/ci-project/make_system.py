"""Build this project's system: our Filter FMU from its C sources, wired into flexobs's SSP.

    python make_system.py --flexobs-ssp build/flexobs-fmi2.ssp --out build/system.ssp

1. compiles filter/filter.c against the FMI 2.0 headers that fmpy ships (``$CC``, default
   ``cc``) and packs build/Filter.fmu (modelDescription.xml, the binary, the sources);
2. copies flexobs's FMI 2.0 system and adds the Filter as a component fed by the Observer's
   link-velocity estimate: Observer.dq2_hat -> Filter.u.

A user's project does the same with its own FMUs (plant, controller) and its own SSD.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
#: FMI 2.0 binary folder and suffix per platform
PLATFORMS = {"Linux": ("linux64", ".so"), "Darwin": ("darwin64", ".dylib")}


def build_filter_fmu(out: Path) -> Path:
    import fmpy

    if platform.system() not in PLATFORMS:
        sys.exit(f"make_system.py: no recipe for {platform.system()} (Linux or macOS)")
    folder, suffix = PLATFORMS[platform.system()]
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / f"Filter{suffix}"
        cc = shlex.split(os.environ.get("CC", "cc"))
        cmd = [*cc, "-shared", "-fPIC", "-O2", "-I", str(headers), str(HERE / "filter/filter.c")]
        subprocess.run([*cmd, "-o", str(lib), "-lm"], check=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(HERE / "filter/modelDescription.xml", "modelDescription.xml")
            z.write(lib, f"binaries/{folder}/Filter{suffix}")
            z.write(HERE / "filter/filter.c", "sources/filter.c")
    return out


def add_filter(ssd: bytes) -> bytes:
    ET.register_namespace("ssd", SSD)
    ET.register_namespace("ssc", SSC)
    root = ET.fromstring(ssd)
    system = root.find(f"{{{SSD}}}System")
    comp = ET.SubElement(
        system.find(f"{{{SSD}}}Elements"),
        f"{{{SSD}}}Component",
        name="Filter",
        type="application/x-fmu-sharedlibrary",
        source="resources/Filter.fmu",
    )
    connectors = ET.SubElement(comp, f"{{{SSD}}}Connectors")
    for name, kind in (("u", "input"), ("y", "output")):
        c = ET.SubElement(connectors, f"{{{SSD}}}Connector", name=name, kind=kind)
        ET.SubElement(c, f"{{{SSC}}}Real", unit="rad/s")
    ET.SubElement(
        system.find(f"{{{SSD}}}Connections"),
        f"{{{SSD}}}Connection",
        startElement="Observer",
        startConnector="dq2_hat",
        endElement="Filter",
        endConnector="u",
    )
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flexobs-ssp", required=True, type=Path, help="flexobs build's FMI 2.0 .ssp")
    p.add_argument("--out", required=True, type=Path, help="the system .ssp to write")
    args = p.parse_args()
    fmu = build_filter_fmu(args.out.parent / "Filter.fmu")
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    with zipfile.ZipFile(args.flexobs_ssp) as src, zipfile.ZipFile(tmp, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "SystemStructure.ssd":
                data = add_filter(data)
            dst.writestr(item, data, zipfile.ZIP_DEFLATED)
        dst.write(fmu, "resources/Filter.fmu", zipfile.ZIP_DEFLATED)
    os.replace(tmp, args.out)  # never half an archive
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
