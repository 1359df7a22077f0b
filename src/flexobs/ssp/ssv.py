"""SSP 1.0 parameter values (.ssv) files: read and write flat name -> value sets."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from lxml import etree

from flexobs.errors import SSPError

__all__ = ["read_ssv", "write_ssv", "NS_SSV", "NS_SSC"]

NS_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
NS_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"

Value = float | int | bool


def write_ssv(path: str | Path, values: Mapping[str, Value], name: str) -> Path:
    """Write ``values`` as an SSP 1.0 ParameterSet; reals keep all 17 significant digits."""
    path = Path(path)
    root = etree.Element(f"{{{NS_SSV}}}ParameterSet", nsmap={"ssv": NS_SSV, "ssc": NS_SSC})
    root.set("version", "1.0")
    root.set("name", name)
    params = etree.SubElement(root, f"{{{NS_SSV}}}Parameters")
    for key, v in values.items():
        el = etree.SubElement(params, f"{{{NS_SSV}}}Parameter", name=key)
        if isinstance(v, bool):
            etree.SubElement(el, f"{{{NS_SSV}}}Boolean", value="true" if v else "false")
        elif isinstance(v, int):
            etree.SubElement(el, f"{{{NS_SSV}}}Integer", value=str(v))
        else:
            etree.SubElement(el, f"{{{NS_SSV}}}Real", value=repr(float(v)))
    path.parent.mkdir(parents=True, exist_ok=True)
    etree.ElementTree(root).write(
        str(path), xml_declaration=True, encoding="UTF-8", pretty_print=True
    )
    return path


def read_ssv(path: str | Path | bytes) -> dict[str, Value]:
    """Parameters of an .ssv file (or its bytes) as name -> float/int/bool."""
    try:
        if isinstance(path, bytes):
            root = etree.fromstring(path)
            where = "inline parameter set"
        else:
            root = etree.parse(str(path)).getroot()
            where = str(path)
    except (OSError, etree.XMLSyntaxError) as exc:
        raise SSPError(f"cannot read parameter values {path}: {exc}") from None
    return parse_parameter_set(root, where)


def parse_parameter_set(root: etree._Element, where: str) -> dict[str, Value]:
    if etree.QName(root).localname != "ParameterSet" or etree.QName(root).namespace != NS_SSV:
        raise SSPError(f"{where}: root element is not an ssv:ParameterSet")
    out: dict[str, Value] = {}
    for p in root.iter(f"{{{NS_SSV}}}Parameter"):
        name = p.get("name")
        if not name:
            raise SSPError(f"{where}: a Parameter has no name")
        kids = [c for c in p if isinstance(c.tag, str)]
        kids = [c for c in kids if etree.QName(c).localname != "Annotations"]
        if len(kids) != 1:
            raise SSPError(f"{where}: parameter {name!r} needs exactly one value element")
        kind = etree.QName(kids[0]).localname
        raw = kids[0].get("value")
        if raw is None:
            raise SSPError(f"{where}: parameter {name!r} has no value attribute")
        try:
            if kind in ("Real", "Float64", "Float32"):
                out[name] = float(raw)
            elif kind in ("Integer", "Int32", "Int64", "Enumeration"):
                out[name] = int(raw)
            elif kind == "Boolean":
                if raw not in ("true", "false", "1", "0"):
                    raise ValueError(raw)
                out[name] = raw in ("true", "1")
            else:
                raise SSPError(f"{where}: parameter {name!r} has unsupported type {kind}")
        except ValueError:
            raise SSPError(f"{where}: parameter {name!r} has a bad {kind} value {raw!r}") from None
    return out
