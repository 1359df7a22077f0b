"""The flexobs SSP system: SystemStructure.ssd and its parameter sets (ARCHITECTURE Sec. 5).

A flat SSP 1.0 system of four components — Excitation, Plant, Observer, DisturbanceObserver —
so that libcosim/ecos and OMSimulator read it too. Parameter bindings sit at component level
with unprefixed names; each observer variant is a pair of .ssv files, never a rebuild.

The axis-3 signals are always wired (Excitation.Iref3 -> Plant.Iref3, Plant.q3m ->
Observer.q3m): in the one-axis scenario the sweep is off (Iref3 = 0), the Plant's axis 3 is
braked and the Observer's LPV tables are off, so the wires carry zeros nobody reads. The
two-axis scenario (issue 18) is parameter sets only: ``two-axis.ssv`` (the Plant with axis 3
moving), ``two-axis.Excitation.ssv`` (the multisine plus the axis-3 sweep) and the ``+lpv``
variants; ``two-axis.ssd`` binds them by default (``flexobs-two-axis-<flavour>.ssp``).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import fields
from pathlib import Path

from lxml import etree

from flexobs.constants import TS
from flexobs.cosim.xsd import NS
from flexobs.design import design_observer
from flexobs.design.fmu_parameters import disturbance_parameters, observer_parameters
from flexobs.errors import DesignError
from flexobs.model.params import IDENTIFIED, NOMINAL, PlantParams
from flexobs.model.two_link import NOMINAL_ARM, NOMINAL_MOTOR3, Axis3Motor, TwoLinkArm
from flexobs.model.variants import COMPENSATIONS, TABLE_VARIANTS, Variant
from flexobs.reference import ExcitationConfig
from flexobs.reference.axis3_sweep import Axis3SweepConfig
from flexobs.ssp.ssv import write_ssv

__all__ = [
    "COMPONENT_NAMES",
    "components",
    "CONNECTIONS",
    "DEFAULT_VARIANT",
    "write_ssd",
    "write_parameter_sets",
    "variant_names",
    "plant_parameters",
    "excitation_parameters",
    "MAX_SPEEDS",
    "write_ssp_folder",
    "LPV_VARIANTS",
    "SSDS",
    "TWO_AXIS_VARIANT",
    "package_ssp",
]

NS_SSD, NS_SSC, NS_SSV = NS["ssd"], NS["ssc"], NS["ssv"]
NS_OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
NS_OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"

#: The variant bound by default (every component active).
DEFAULT_VARIANT = "6L+coulomb+do"
MAX_SPEEDS = 5

#: The system's components, in the order of the SSD (each an FMU of the same name).
COMPONENT_NAMES = ("Excitation", "Plant", "Observer", "DisturbanceObserver")

Connector = tuple[str, str, str]  # (name, kind, unit)


@functools.cache
def components() -> tuple[tuple[str, tuple[Connector, ...]], ...]:
    """(component, its SSD connectors) from the FMUs' own descriptions: every scalar input and
    output, in description order (vector outputs such as x_hat[i] stay FMU-level)."""
    from flexobs.fmu.build import discover_models
    from flexobs.fmu.spec import load_model

    specs = {s.name: s for s in map(load_model, discover_models())}
    out = []
    for name in COMPONENT_NAMES:
        variables = specs[name].variables
        out.append(
            (
                name,
                tuple(
                    (v.name, v.causality, v.unit or "")
                    for v in variables
                    if v.causality in ("input", "output") and not v.index
                ),
            )
        )
    return tuple(out)


CONNECTIONS = (
    ("Excitation", "Iref2", "Plant", "Iref2"),
    ("Excitation", "Iref2", "Observer", "Iref2"),
    ("Plant", "q2m", "Observer", "q2m"),
    ("Observer", "e", "DisturbanceObserver", "e"),
    ("DisturbanceObserver", "d_hat", "Observer", "d_hat"),
    ("Excitation", "Iref3", "Plant", "Iref3"),
    ("Plant", "q3m", "Observer", "q3m"),
)

#: the LPV variants shipped as parameter sets (issue 18 item 3's, and each with the q0 DO)
LPV_VARIANTS = tuple(f"{b}+coulomb{d}+lpv" for b in ("4L", "6L", "6K") for d in ("", "+do"))
#: what two-axis.ssd binds
TWO_AXIS_VARIANT = "6K+coulomb+lpv"
#: the SSDs of ssp/: name -> write_ssd keywords
SSDS = {
    "SystemStructure.ssd": {},
    "two-axis.ssd": {"plant": "two-axis", "excitation": "two-axis", "variant": TWO_AXIS_VARIANT},
}


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def write_ssd(
    path: str | Path,
    *,
    plant: str = "nominal",
    excitation: str = "multisine",
    variant: str = DEFAULT_VARIANT,
    stop_time: float = 4.0,
) -> Path:
    """Write SystemStructure.ssd binding ``resources/<plant>.ssv`` etc. to the components."""
    bindings = {
        "Excitation": f"resources/{excitation}.Excitation.ssv",
        "Plant": f"resources/{plant}.ssv",
        "Observer": f"resources/{variant}.Observer.ssv",
        "DisturbanceObserver": f"resources/{variant}.DisturbanceObserver.ssv",
    }
    nsmap = {"ssd": NS_SSD, "ssc": NS_SSC, "ssv": NS_SSV, "oms": NS_OMS}
    root = etree.Element(_q(NS_SSD, "SystemStructureDescription"), nsmap=nsmap)
    root.set("version", "1.0")
    root.set("name", "flexobs")
    system = etree.SubElement(root, _q(NS_SSD, "System"), name="flexobs")
    system.set(
        "description",
        "Excitation -> Plant -> Observer <-> DisturbanceObserver"
        + (" (both axes moving)" if plant == "two-axis" else ""),
    )
    elements = etree.SubElement(system, _q(NS_SSD, "Elements"))
    for name, connectors in components():
        comp = etree.SubElement(
            elements,
            _q(NS_SSD, "Component"),
            name=name,
            type="application/x-fmu-sharedlibrary",
            source=f"resources/{name}.fmu",
        )
        conns = etree.SubElement(comp, _q(NS_SSD, "Connectors"))
        for cname, kind, unit in connectors:
            c = etree.SubElement(conns, _q(NS_SSD, "Connector"), name=cname, kind=kind)
            etree.SubElement(c, _q(NS_SSC, "Real"), unit=unit)
        pbs = etree.SubElement(comp, _q(NS_SSD, "ParameterBindings"))
        etree.SubElement(
            pbs,
            _q(NS_SSD, "ParameterBinding"),
            type="application/x-ssp-parameter-set",
            source=bindings[name],
        )
    cons = etree.SubElement(system, _q(NS_SSD, "Connections"))
    for a, ac, b, bc in CONNECTIONS:
        etree.SubElement(
            cons,
            _q(NS_SSD, "Connection"),
            startElement=a,
            startConnector=ac,
            endElement=b,
            endConnector=bc,
        )
    ann = etree.SubElement(system, _q(NS_SSD, "Annotations"))
    a = etree.SubElement(ann, _q(NS_SSC, "Annotation"), type="org.openmodelica")
    oa = etree.SubElement(a, _q(NS_OMS, "Annotations"))
    si = etree.SubElement(oa, _q(NS_OMS, "SimulationInformation"))
    etree.SubElement(
        si,
        _q(NS_OMS, "FixedStepMaster"),
        description="oms-ma",
        stepSize=f"{TS:.6f}",
        absoluteTolerance="0.000100",
        relativeTolerance="0.000100",
    )
    units = etree.SubElement(root, _q(NS_SSD, "Units"))
    for uname, base in (
        ("A", {"A": "1"}),
        ("rad", {"rad": "1"}),
        ("rad/s", {"rad": "1", "s": "-1"}),
        ("N.m", {"kg": "1", "m": "2", "s": "-2"}),
    ):
        u = etree.SubElement(units, _q(NS_SSC, "Unit"), name=uname)
        etree.SubElement(u, _q(NS_SSC, "BaseUnit"), **base)
    de = etree.SubElement(
        root, _q(NS_SSD, "DefaultExperiment"), startTime="0", stopTime=f"{stop_time}"
    )
    # libcosim takes its fixed step only from this OSP annotation (and crashes without one);
    # its namespace-blind parser needs the osp prefix declared on the Annotation itself
    osp = etree.SubElement(
        etree.SubElement(de, _q(NS_SSD, "Annotations")),
        _q(NS_SSC, "Annotation"),
        nsmap={"osp": NS_OSP},
        type="com.opensimulationplatform",
    )
    etree.SubElement(
        etree.SubElement(osp, _q(NS_OSP, "Algorithm")),
        _q(NS_OSP, "FixedStepAlgorithm"),
        baseStepSize=repr(TS),
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    etree.ElementTree(root).write(
        str(path), xml_declaration=True, encoding="UTF-8", pretty_print=True
    )
    return path


def plant_parameters(
    p: PlantParams, arm: TwoLinkArm | None = None, motor3: Axis3Motor = NOMINAL_MOTOR3
) -> dict[str, float | bool]:
    """The physical parameters of the Plant FMU (its other parameters keep their defaults) and
    ``axis3_moving``; with ``arm`` the two-axis plant of issue 18: ``axis3_moving`` on, the
    arm's and the axis-3 drive's fields (``TwoAxisPlant(p, arm=arm, motor3=motor3,
    axis3_moving=True)``)."""
    out: dict[str, float | bool] = dict(p.to_dict())
    # the switch in both cases, so that a braked set overrides a two-axis one bound before it
    out["axis3_moving"] = arm is not None
    if arm is not None:
        out.update({f.name: float(getattr(arm, f.name)) for f in fields(arm)})
        out.update({f.name: float(getattr(motor3, f.name)) for f in fields(motor3)})
    return out


def excitation_parameters(
    c: ExcitationConfig, axis3: Axis3SweepConfig | None = None
) -> dict[str, float | int | bool]:
    """ExcitationConfig as the Excitation FMU's scalar parameters (speeds as speed[i]); with
    ``axis3`` also the axis-3 sweep's (``axis3_sweep`` on, each field with the suffix 3;
    without, ``axis3_sweep`` off)."""
    if len(c.speeds) > MAX_SPEEDS:
        raise DesignError(f"the Excitation FMU holds at most {MAX_SPEEDS} profile speeds")
    out: dict[str, float | int] = {}
    for f in fields(c):
        v = getattr(c, f.name)
        if f.name == "kind":
            out["kind"] = 0 if v == "multisine" else 1
        elif f.name == "speeds":
            out["n_speeds"] = len(v)
            for i in range(MAX_SPEEDS):
                out[f"speed[{i + 1}]"] = float(v[i]) if i < len(v) else 0.0
        elif f.name in ("n_components", "seed"):
            out[f.name] = int(v)
        else:
            out[f.name] = float(v)
    out["axis3_sweep"] = axis3 is not None  # both cases: a set overrides one bound before it
    if axis3 is not None:
        for f in fields(axis3):
            v = getattr(axis3, f.name)
            out[f"{f.name}3"] = int(v) if f.name == "seed" else float(v)
    return out


def variant_names() -> list[str]:
    """Every feasible variant of the Table 7 observers (5- and 7-state DOs are infeasible)."""
    names = []
    for base in TABLE_VARIANTS:
        for comp in COMPENSATIONS:
            v = Variant.parse(base).with_compensation(comp)
            if v.do and v.n in (5, 7):
                continue
            names.append(str(v))
    return names


def write_parameter_sets(
    folder: str | Path,
    variants: Iterable[str] | None = None,
    lpv_variants: Iterable[str] = LPV_VARIANTS,
) -> list[Path]:
    """Write nominal/identified/two-axis plant sets, the three excitations and each variant's
    pair (``lpv_variants``: the LPV observer's tables, with the q0 DO for +do)."""
    from flexobs.ssp.simulation import variant_parameters

    folder = Path(folder)
    out = [
        write_ssv(folder / "nominal.ssv", plant_parameters(NOMINAL), "nominal"),
        write_ssv(folder / "identified.ssv", plant_parameters(IDENTIFIED), "identified"),
        write_ssv(folder / "two-axis.ssv", plant_parameters(NOMINAL, NOMINAL_ARM), "two-axis"),
        write_ssv(
            folder / "two-axis.Excitation.ssv",
            excitation_parameters(ExcitationConfig(), Axis3SweepConfig()),
            "two-axis.Excitation",
        ),
    ]
    for kind in ("multisine", "slow"):
        out.append(
            write_ssv(
                folder / f"{kind}.Excitation.ssv",
                excitation_parameters(ExcitationConfig(kind=kind)),
                f"{kind}.Excitation",
            )
        )
    for name in variants if variants is not None else variant_names():
        d = design_observer(name, NOMINAL)
        out.append(write_ssv(folder / f"{name}.Observer.ssv", observer_parameters(d), name))
        out.append(
            write_ssv(folder / f"{name}.DisturbanceObserver.ssv", disturbance_parameters(d), name)
        )
    for name in lpv_variants:
        sets = variant_parameters(name, set(), "nominal")
        for comp in ("Observer", "DisturbanceObserver"):
            out.append(write_ssv(folder / f"{name}.{comp}.ssv", sets[comp], name))
    return out


def write_ssp_folder(folder: str | Path) -> list[Path]:
    """(Re)generate the repository's ``ssp/`` folder: the .ssd files and every parameter set."""
    folder = Path(folder)
    ssds = [write_ssd(folder / name, **kw) for name, kw in SSDS.items()]
    return [*ssds, *write_parameter_sets(folder)]


def package_ssp(
    ssp_path: str | Path,
    fmu_dir: str | Path,
    ssp_folder: str | Path,
    ssd: str = "SystemStructure.ssd",
) -> Path:
    """Zip ``ssd`` of ``ssp_folder`` as SystemStructure.ssd, every .ssv of ``ssp_folder`` and the
    four FMUs of ``fmu_dir`` (``<Component>.fmu``) into ``ssp_path`` with the FMUs and parameter
    sets under resources/."""
    import zipfile

    ssp_path, fmu_dir, ssp_folder = Path(ssp_path), Path(fmu_dir), Path(ssp_folder)
    missing = [n for n in COMPONENT_NAMES if not (fmu_dir / f"{n}.fmu").is_file()]
    if missing:
        raise DesignError(f"cannot package {ssp_path.name}: missing FMU(s) {missing} in {fmu_dir}")
    from flexobs.outputs import write_atomic

    members = [(ssp_folder / ssd, "SystemStructure.ssd")]
    members += [(f, f"resources/{f.name}") for f in sorted(ssp_folder.glob("*.ssv"))]
    members += [(fmu_dir / f"{n}.fmu", f"resources/{n}.fmu") for n in COMPONENT_NAMES]

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for path, name in members:  # a fixed date: the same inputs, the same archive
                info = zipfile.ZipInfo(name, (1980, 1, 1, 0, 0, 0))
                info.compress_type, info.external_attr = zipfile.ZIP_DEFLATED, 0o644 << 16
                z.writestr(info, path.read_bytes())

    return write_atomic(ssp_path, write)


if __name__ == "__main__":  # python -m flexobs.ssp.system ssp
    import sys

    for p in write_ssp_folder(sys.argv[1] if len(sys.argv) > 1 else "ssp"):
        print(p)
