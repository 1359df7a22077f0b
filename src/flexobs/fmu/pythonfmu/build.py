"""Builds the pythonfmu flavour and corrects the modelDescription pythonfmu writes.

pythonfmu declares no output dependencies and no InitialUnknowns (so "depends on everything",
which turns the Observer-DO pair into a false algebraic loop, and fmpy's validation fails) and
no fixed step. This module rewrites those parts from the C flavour's own description
(``fmus/<name>/description.toml``) with the C flavour's writers (:mod:`flexobs.fmu.model_xml`),
so both flavours declare the same structure.
"""

from __future__ import annotations

import hashlib
import io
import os
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Iterable
from pathlib import Path
from xml.etree import ElementTree as ET

from flexobs.errors import FMUError
from flexobs.fmu.build import fmus_root
from flexobs.fmu.model_xml import default_experiment, fmi2_model_structure
from flexobs.fmu.spec import ModelSpec, load_model
from flexobs.outputs import write_atomic

__all__ = ["build_pythonfmus", "SLAVES", "fix_model_description"]

#: component directory -> FMU name (the slave script is fmus/<dir>/<dir>_slave.py)
SLAVES = {
    "excitation": "Excitation",
    "plant": "Plant",
    "observer": "Observer",
    "disturbance_observer": "DisturbanceObserver",
}


def _inputs_hash(directory: Path) -> str:
    """What a pythonfmu FMU is built from: its slave, description and the Python it runs."""
    import flexobs.reference

    h = hashlib.sha256()
    package = Path(flexobs.reference.__file__).parent
    files = [
        directory / f"{directory.name}_slave.py",
        directory / "description.toml",
        Path(__file__).with_name("slaves.py"),
        *sorted(package.glob("*.py")),
        Path(__file__),
    ]
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def fix_model_description(xml: bytes, spec: ModelSpec) -> bytes:
    """The pythonfmu modelDescription with the C flavour's structure and CoSimulation flags."""
    root = ET.fromstring(xml)
    cs = root.find("CoSimulation")
    if cs is None:
        raise FMUError("pythonfmu wrote no CoSimulation element")
    cs.set("canHandleVariableCommunicationStepSize", "false")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    variables = root.find("ModelVariables")
    names = [sv.get("name") for sv in variables.findall("ScalarVariable")]
    index = {n: i + 1 for i, n in enumerate(names)}
    missing = [v.name for v in spec.variables if v.name not in index]
    if missing:
        raise FMUError(f"pythonfmu {spec.name}: variables missing: {missing[:5]}")
    for sv in variables.findall("ScalarVariable"):
        v = spec.variable(sv.get("name"))
        if v.causality == "output":
            # outputs computed from state and inputs: FMI 2 requires initial="calculated"
            sv.attrib.pop("initial", None)
    for old in root.findall("DefaultExperiment"):
        root.remove(old)
    # FMI 2 element order: ... LogCategories, DefaultExperiment, VendorAnnotations, ModelVariables
    root.insert(list(root).index(variables), default_experiment(spec))
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    fmi2_model_structure(structure, spec, index)
    # this flavour has always left out an empty dependenciesKind (its FMUs stay byte-identical)
    for unknown in structure.iter("Unknown"):
        if not unknown.get("dependencies"):
            unknown.attrib.pop("dependenciesKind")
    buf = io.BytesIO()
    ET.ElementTree(root).write(buf, encoding="UTF-8", xml_declaration=True)
    return buf.getvalue()


def build_pythonfmus(
    out_dir: str | os.PathLike[str], components: Iterable[str] | None = None, force: bool = False
) -> dict[str, Path]:
    """Writes ``out_dir/pythonfmu/<Name>.fmu`` per component; rebuilds only what changed."""
    out = Path(out_dir) / "pythonfmu"
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Path] = {}
    for comp in components or SLAVES:
        if comp not in SLAVES:
            raise FMUError(f"unknown component {comp!r}; known: {sorted(SLAVES)}")
        directory = fmus_root() / comp
        target = out / f"{SLAVES[comp]}.fmu"
        stamp = target.with_name(target.name + ".sha256")
        digest = _inputs_hash(directory)
        if not force and target.is_file() and stamp.is_file() and stamp.read_text() == digest:
            result[SLAVES[comp]] = target
            continue
        spec = load_model(directory)
        with tempfile.TemporaryDirectory(prefix="flexobs_pyfmu_") as tmp:
            # in a fresh interpreter: once a pythonfmu FMU has run in this process, the
            # `pythonfmu` module may be the copy embedded in that FMU's resources/, which has
            # no binaries/ to package (the FMUs it builds would lack their shared library)
            r = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "pythonfmu",
                    "build",
                    "-f",
                    str(directory / f"{comp}_slave.py"),
                    "-d",
                    tmp,
                    # into resources/: the slave reads its variables from there at run time
                    str(directory / "description.toml"),
                ],
                capture_output=True,
                text=True,
                cwd=tmp,
            )
            built = Path(tmp) / f"{spec.name}.fmu"
            if r.returncode != 0 or not built.is_file():
                raise FMUError(f"pythonfmu could not build {spec.name}: {r.stderr.strip()[-500:]}")

            def repack(part: Path, built: Path = built, spec: ModelSpec = spec) -> None:
                with (
                    zipfile.ZipFile(built) as zin,
                    zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zout,
                ):
                    for item in zin.infolist():
                        data = zin.read(item.filename)
                        if item.filename == "modelDescription.xml":
                            data = fix_model_description(data, spec)
                        zout.writestr(item, data)

            write_atomic(target, repack)  # never half an FMU, also when two builds race
        write_atomic(stamp, digest.encode())
        result[SLAVES[comp]] = target
    return result
