"""SSP 1.0 parameter values (.ssv) files: the writer, and flat name -> value reading.

Reading is the co-simulation master's one validating reader (``flexobs.cosim.parameters``:
schema check, one value per parameter); ``read_ssv`` only flattens its result.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from lxml import etree

from flexobs.cosim.parameters import parse_ssv_bytes
from flexobs.cosim.xsd import NS
from flexobs.errors import SSPError
from flexobs.outputs import write_atomic

__all__ = ["read_ssv", "write_ssv"]

Value = float | int | bool | str  # str: a String parameter (the packed LPV tables)


def write_ssv(path: str | Path, values: Mapping[str, Value], name: str) -> Path:
    """Write ``values`` as an SSP 1.0 ParameterSet; reals keep all 17 significant digits."""
    path = Path(path)
    ssv = NS["ssv"]
    root = etree.Element(f"{{{ssv}}}ParameterSet", nsmap={"ssv": ssv, "ssc": NS["ssc"]})
    root.set("version", "1.0")
    root.set("name", name)
    params = etree.SubElement(root, f"{{{ssv}}}Parameters")
    for key, v in values.items():
        el = etree.SubElement(params, f"{{{ssv}}}Parameter", name=key)
        if isinstance(v, bool):
            etree.SubElement(el, f"{{{ssv}}}Boolean", value="true" if v else "false")
        elif isinstance(v, int):
            etree.SubElement(el, f"{{{ssv}}}Integer", value=str(v))
        elif isinstance(v, str):
            etree.SubElement(el, f"{{{ssv}}}String", value=v)
        else:
            etree.SubElement(el, f"{{{ssv}}}Real", value=repr(float(v)))
    data = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, data)


def read_ssv(path: str | Path | bytes) -> dict[str, Value]:
    """Parameters of an .ssv file (or its bytes), schema-checked, as name -> float/int/bool/str."""
    where = "inline parameter set" if isinstance(path, bytes) else str(path)
    try:
        data = path if isinstance(path, bytes) else Path(path).read_bytes()
    except OSError as exc:
        raise SSPError(f"cannot read parameter values {path}: {exc.strerror}") from None
    out: dict[str, Value] = {}
    for name, pv in parse_ssv_bytes(data, where).values.items():
        if not isinstance(pv.value, float | int | bool) and pv.type != "String":
            raise SSPError(f"{where}: parameter {name!r} is a {pv.type}, not a number")
        out[name] = pv.value
    return out
