"""Plant parameter sets by name or from a file: what ``--params`` and a sweep's ``params`` take."""

from __future__ import annotations

import json
from pathlib import Path

from flexobs.errors import ParameterError
from flexobs.model.params import NAMED, NOMINAL, PARAM_NAMES, PlantParams
from flexobs.ssp.ssv import read_ssv

__all__ = ["get_params"]


def get_params(spec: str | Path | PlantParams) -> PlantParams:
    """Resolve ``nominal``, ``identified``, a JSON file or an ``.ssv`` file to a parameter set.

    Files may hold a subset of the names; the rest come from ``NOMINAL``.
    """
    if isinstance(spec, PlantParams):
        return spec
    key = str(spec)
    if key in NAMED:
        return NAMED[key]
    path = Path(key)
    if not path.exists():
        raise ParameterError(
            f"unknown parameter set {key!r}: use 'nominal', 'identified' or a .json/.ssv file"
        )
    if path.suffix.lower() == ".ssv":
        values = {k: float(v) for k, v in read_ssv(path).items()}
        values = {k: v for k, v in values.items() if k in PARAM_NAMES}
    else:
        try:
            values = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ParameterError(f"cannot read parameter file {path}: {exc}") from None
        if not isinstance(values, dict):
            raise ParameterError(f"parameter file {path} must hold a JSON object of name: value")
    return PlantParams.from_dict(values, base=NOMINAL)
