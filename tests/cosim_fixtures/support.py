"""Builders for the co-simulation master's tests: small FMUs and SSP archives.

FMI 2.0 test FMUs come from the pythonfmu slaves in this directory; pythonfmu writes no output
dependencies, so :func:`patch_fmu` writes the true ones into the modelDescription (and can change
the DefaultExperiment stepSize).  FMI 3.0 (and C FMI 2.0) FMUs come from the C framework's toy
model ``tests/fixtures/counter`` through ``flexobs.fmu.build.build_fmus``.  Everything is built once
per test session (see :func:`session_fmus`).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from lxml import etree

HERE = Path(__file__).resolve().parent
COUNTER = HERE.parent / "fixtures" / "counter"

SSD_NS = (
    'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
    'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
    'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
    'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"'
)


# ----------------------------------------------------------------------------------------- FMUs


def build_pythonfmu(script: Path, dest: Path) -> Path:
    """``pythonfmu build -f script -d dest fixture_slave.py`` (the slaves' shared base class
    goes into the FMU's resources/ too); returns the .fmu."""
    dest.mkdir(parents=True, exist_ok=True)
    base = HERE / "fixture_slave.py"
    subprocess.run(
        [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(dest), str(base)],
        check=True,
        capture_output=True,
        cwd=dest,
    )
    (fmu,) = [p for p in dest.glob("*.fmu") if p.stem.lower() == script.stem.lower()]
    return fmu


def patch_fmu(
    src: Path,
    dst: Path,
    dependencies: Mapping[str, Sequence[str] | None] | None = None,
    step_size: float | None = None,
) -> Path:
    """Copy an FMI 2.0 FMU, writing ``<Outputs><Unknown dependencies=...>`` (None: leave the
    attribute out, i.e. "depends on everything") and/or the DefaultExperiment stepSize."""
    with zipfile.ZipFile(src) as zin:
        root = etree.fromstring(zin.read("modelDescription.xml"))
        index = {
            sv.get("name"): i
            for i, sv in enumerate(root.iterfind("ModelVariables/ScalarVariable"), 1)
        }
        for name, deps in (dependencies or {}).items():
            (unknown,) = [
                u
                for u in root.iterfind("ModelStructure/Outputs/Unknown")
                if int(u.get("index")) == index[name]
            ]
            if deps is None:
                unknown.attrib.pop("dependencies", None)
            else:
                unknown.set("dependencies", " ".join(str(index[d]) for d in deps))
        if step_size is not None:
            root.find("DefaultExperiment").set("stepSize", repr(step_size))
        dst.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
                zout.writestr(item, data)
    return dst


def build_counter(dest: Path, sample_time: float | None = None) -> dict[int, Path]:
    """The C framework's Counter fixture as {3: FMI 3 .fmu, 2: FMI 2 .fmu}; ``sample_time``
    builds a variant with another tick (for the disagreeing-clocks test)."""
    from flexobs.fmu.build import build_fmus

    model = COUNTER
    if sample_time is not None:
        model = dest / "counter-src"
        shutil.copytree(COUNTER, model, dirs_exist_ok=True)
        toml = (model / "description.toml").read_text()
        toml = toml.replace("sample_time = 0.0004", f"sample_time = {sample_time!r}")
        (model / "description.toml").write_text(toml)
    return build_fmus(dest / "out", [model])["Counter"]


@dataclass
class FmuSet:
    """Paths of the session's test FMUs."""

    source: Path  # FMI 2 ramp y = a*t + b, Integer n, Boolean even
    gain: Path  # FMI 2 y = k*u + c, declared y <- u, no <- ni, bo <- bi
    gain_all: Path  # the same without dependencies (depends on all inputs)
    gain_slow: Path  # the same with DefaultExperiment stepSize 0.001
    delay: Path  # FMI 2 unit delay, declared y <- nothing
    faulty: Path  # FMI 2, refuses doStep at tick fail_at
    counter3: Path | None = None  # FMI 3 clocked Counter (C)
    counter2: Path | None = None  # FMI 2 Counter (C), same model
    counter3_slow: Path | None = None  # FMI 3 Counter with a 1 ms clock
    counter_error: str = ""  # why the C Counter could not be built, if it could not
    extra: dict[str, Path] = field(default_factory=dict)


_CACHE: dict[str, FmuSet] = {}


def session_fmus(base: Path) -> FmuSet:
    """Build every test FMU once per session (``base`` from ``tmp_path_factory``)."""
    if "fmus" in _CACHE:
        return _CACHE["fmus"]
    raw = base / "raw"
    built = {
        s: build_pythonfmu(HERE / f"{s}.py", raw) for s in ("source", "gain", "delay", "faulty")
    }
    out = base / "fmus"
    fm = FmuSet(
        source=patch_fmu(built["source"], out / "Source.fmu", {"y": [], "n": [], "even": []}),
        gain=patch_fmu(built["gain"], out / "Gain.fmu", {"y": ["u"], "no": ["ni"], "bo": ["bi"]}),
        gain_all=patch_fmu(built["gain"], out / "GainAll.fmu", {"y": None, "no": None, "bo": None}),
        gain_slow=patch_fmu(
            built["gain"], out / "GainSlow.fmu", {"y": ["u"], "no": ["ni"], "bo": ["bi"]}, 0.001
        ),
        delay=patch_fmu(built["delay"], out / "Delay.fmu", {"y": []}),
        faulty=shutil.copy(built["faulty"], out / "Faulty.fmu"),
    )
    try:
        c = build_counter(base / "counter")
        fm.counter3, fm.counter2 = c[3], c[2]
        fm.counter3_slow = build_counter(base / "counter-slow", sample_time=0.001)[3]
    except Exception as exc:  # the C framework is another engineer's work in progress
        fm.counter_error = f"{type(exc).__name__}: {exc}"
    _CACHE["fmus"] = fm
    return fm


# ------------------------------------------------------------------------------------------ SSP


@dataclass
class Comp:
    """A component for :func:`ssd`: connectors as (name, kind) or (name, kind, ssc type)."""

    name: str
    source: str
    connectors: Sequence[tuple[str, ...]] = ()
    bindings: str = ""  # raw ssd:ParameterBinding elements


def ssd(
    components: Sequence[Comp],
    connections: Sequence[tuple[str, str] | tuple[str, str, str]] = (),
    *,
    system_bindings: str = "",
    name: str = "Test",
    stop_time: float | None = None,
) -> str:
    """An SSP 1.0 SystemStructure.ssd; connections as ("A.y", "B.u"[, transformation xml])."""
    elems = []
    for c in components:
        cons = []
        for con in c.connectors:
            typ = f"<ssc:{con[2]}/>" if len(con) > 2 else ""
            cons.append(
                f'<ssd:Connector name={quoteattr(con[0])} kind="{con[1]}">{typ}</ssd:Connector>'
            )
        cons_xml = f"<ssd:Connectors>{''.join(cons)}</ssd:Connectors>" if cons else ""
        bind = f"<ssd:ParameterBindings>{c.bindings}</ssd:ParameterBindings>" if c.bindings else ""
        elems.append(
            f"<ssd:Component name={quoteattr(c.name)} source={quoteattr(c.source)}>"
            f"{cons_xml}{bind}</ssd:Component>"
        )
    conns = []
    for conn in connections:
        a, b = conn[0], conn[1]
        tr = conn[2] if len(conn) > 2 else ""
        ae, ac = a.split(".", 1)
        be, bc = b.split(".", 1)
        conns.append(
            f"<ssd:Connection startElement={quoteattr(ae)} startConnector={quoteattr(ac)} "
            f"endElement={quoteattr(be)} endConnector={quoteattr(bc)}>{tr}</ssd:Connection>"
        )
    conns_xml = f"<ssd:Connections>{''.join(conns)}</ssd:Connections>" if conns else ""
    sysb = (
        f"<ssd:ParameterBindings>{system_bindings}</ssd:ParameterBindings>"
        if system_bindings
        else ""
    )
    de = f'<ssd:DefaultExperiment stopTime="{stop_time!r}"/>' if stop_time is not None else ""
    return (
        f'<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="{name}">'
        f'<ssd:System name="{name}">{sysb}<ssd:Elements>{"".join(elems)}</ssd:Elements>'
        f"{conns_xml}</ssd:System>{de}</ssd:SystemStructureDescription>"
    )


def ssv(values: Mapping[str, float | int | bool | str], name: str = "set") -> str:
    """An SSP 1.0 .ssv parameter set (bool -> Boolean, int -> Integer, float -> Real)."""
    params = []
    for k, v in values.items():
        if isinstance(v, bool):
            el = f'<ssv:Boolean value="{"true" if v else "false"}"/>'
        elif isinstance(v, int):
            el = f'<ssv:Integer value="{v}"/>'
        elif isinstance(v, str):
            el = f"<ssv:String value={quoteattr(v)}/>"
        else:
            el = f'<ssv:Real value="{v!r}"/>'
        params.append(f"<ssv:Parameter name={quoteattr(k)}>{el}</ssv:Parameter>")
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
        f' xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0"'
        f' name="{name}"><ssv:Parameters>{"".join(params)}</ssv:Parameters></ssv:ParameterSet>'
    )


def ssm(entries: Sequence[tuple[str, str] | tuple[str, str, str]]) -> str:
    """An SSP 1.0 .ssm parameter mapping; entries (source, target[, transformation xml])."""
    items = []
    for e in entries:
        tr = e[2] if len(e) > 2 else ""
        items.append(
            f"<ssm:MappingEntry source={quoteattr(e[0])} target={quoteattr(e[1])}>{tr}"
            f"</ssm:MappingEntry>"
        )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssm:ParameterMapping xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"'
        ' xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0">'
        f"{''.join(items)}</ssm:ParameterMapping>"
    )


def linear(factor: float = 1.0, offset: float = 0.0) -> str:
    return f'<ssc:LinearTransformation factor="{factor!r}" offset="{offset!r}"/>'


#: the connectors of the C Counter fixture (tests/fixtures/counter)
COUNTER_CONNECTORS = [
    ("u", "input"),
    ("y", "output"),
    ("offset", "input"),
    ("z_out", "output"),
    ("hold", "input"),
    ("count", "output"),
]
#: what the Counter chains of :func:`counters` record: outputs, a local, an unclocked pair
COUNTER_RECORD = ["A.y", "B.y", "C.y", "D.y", "D.count", "A.acc", "B.offset", "A.z_out"]


def counters(tmp_path: Path, fmus: FmuSet, sources: Mapping[str, str]) -> Path:
    """An .ssp of Counters (component -> "resources/C3.fmu", "resources/C2.fmu" or
    "resources/C3slow.fmu"), chained A -> B -> C -> D along y -> u, plus A.z_out -> B.offset
    (an unclocked pair)."""
    comps = [Comp(n, src, COUNTER_CONNECTORS) for n, src in sources.items()]
    names = list(sources)
    conns = [(f"{a}.y", f"{b}.u") for a, b in zip(names, names[1:], strict=False)]
    conns.append((f"{names[0]}.z_out", f"{names[1]}.offset"))
    files = {
        "resources/C3.fmu": fmus.counter3,
        "resources/C2.fmu": fmus.counter2,
        "resources/C3slow.fmu": fmus.counter3_slow,
    }
    return write_ssp(tmp_path / "counters.ssp", ssd(comps, conns), files)  # type: ignore[arg-type]


def counter_input(n: int) -> np.ndarray:
    """A varied input for Counter chains: samples 0..n-1."""
    return np.sin(0.37 * np.arange(n)) + 0.1 * (np.arange(n) % 5)


def write_ssp(path: Path, ssd_text: str, files: Mapping[str, Path | str | bytes]) -> Path:
    """A .ssp zip: SystemStructure.ssd plus ``files`` (archive name -> file, text or bytes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd_text)
        for arcname, content in files.items():
            if isinstance(content, Path):
                zf.write(content, arcname)
            else:
                zf.writestr(arcname, content)
    return path
