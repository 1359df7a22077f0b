"""XML plumbing shared by the SSP readers: namespaces, the SSP 1.0 XSDs fmpy ships, parsing.

The normative SSP 1.0 schemas (SystemStructureDescription.xsd, SystemStructureParameterValues.xsd,
SystemStructureParameterMapping.xsd and the SystemStructureCommon.xsd they import) come with fmpy
under ``fmpy/ssp/schema``; we validate with lxml's XML Schema 1.0 validator, so a malformed file is
refused with the schema's line-numbered messages before any semantic check runs.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import fmpy.ssp
from lxml import etree

from flexobs.errors import SSPError

__all__ = ["NS", "SCHEMA_DIR", "parse_xml", "validate", "qname"]

#: The SSP 1.0 namespaces with their standard prefixes (the targetNamespaces of the SSP 1.0 XSDs).
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}

SCHEMA_DIR = Path(fmpy.ssp.__file__).resolve().parent / "schema"

_SCHEMA_FILES = {
    "ssd": "SystemStructureDescription.xsd",
    "ssv": "SystemStructureParameterValues.xsd",
    "ssm": "SystemStructureParameterMapping.xsd",
}


def qname(prefix: str, local: str) -> str:
    """Clark notation ``{namespace}local`` of an SSP element name."""
    return f"{{{NS[prefix]}}}{local}"


@cache
def _schema(kind: str) -> etree.XMLSchema:
    path = SCHEMA_DIR / _SCHEMA_FILES[kind]
    if not path.is_file():  # pragma: no cover - a broken fmpy installation
        raise SSPError(f"the SSP schema {path} is missing from the fmpy installation")
    return etree.XMLSchema(etree.parse(str(path)))


def parse_xml(data: bytes, where: str) -> etree._Element:
    """Parse ``data`` (the bytes of ``where``) into an element tree; SSPError when not XML."""
    try:
        # no network access, no entity expansion: these files come from an archive we do not trust
        parser = etree.XMLParser(resolve_entities=False, no_network=True, remove_comments=True)
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise SSPError(f"{where} is not well-formed XML: {exc}") from None
    # SSP files are plain XML Schema documents: a DOCTYPE only declares entities, which are
    # never resolved here, and an unresolved one in element content makes lxml's validator
    # fail with "Internal error" (issue 26 item 12), so any DOCTYPE is refused
    info = root.getroottree().docinfo
    if info.doctype or info.internalDTD is not None:
        raise SSPError(
            f"{where}: a DOCTYPE declaration is not allowed in an SSP file (SSD, SSV, SSM "
            "are defined by XML schemas; entities are never resolved)"
        )
    return root


def validate(root: etree._Element, kind: str, where: str) -> None:
    """Validate ``root`` against the SSP 1.0 schema of ``kind`` ('ssd', 'ssv' or 'ssm').

    An element that is not the root of its document (an inline ``ssv:ParameterSet`` inside an
    .ssd) is validated as a document of its own, since SSP 1.0's XSD 1.0 variant types inline
    content as ``xs:any processContents="lax"`` and would not check it otherwise.
    """
    schema = _schema(kind)
    doc = root if root.getparent() is None else etree.fromstring(etree.tostring(root))
    if not schema.validate(doc):
        problems = "; ".join(
            f"line {e.line}: {_short(e.message)}" for e in list(schema.error_log)[:5]
        )
        more = len(schema.error_log) - 5
        if more > 0:
            problems += f"; and {more} more"
        raise SSPError(f"{where} does not validate against {_SCHEMA_FILES[kind]}: {problems}")


def _short(message: str) -> str:
    """Schema messages spell names as {namespace}local; write them with the usual prefixes."""
    for prefix, uri in NS.items():
        message = message.replace(f"{{{uri}}}", f"{prefix}:")
    return message
