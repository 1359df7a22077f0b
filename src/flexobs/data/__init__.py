"""What the package ships besides code: the FMU sources, the SSP folder and the experiments.

The repository keeps them at its top level (``fmus/``, ``ssp/``, ``experiments/``: what FMI users
browse); the build maps them into this package (``package-dir`` in pyproject.toml), so that an
editable install, a wheel and an sdist all read them the same way, through importlib.resources.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from flexobs.errors import FlexobsError

__all__ = ["SHIPPED", "shipped_folder"]

#: The shipped folders, by their name at the repository's top level.
SHIPPED = ("fmus", "ssp", "experiments")


def shipped_folder(name: str) -> Path:
    """The installed folder ``name`` (one of ``SHIPPED``) as a real directory on disk.

    The C compiler and the SSP packager need real files, so a zipped install (which pip never
    makes) is refused rather than silently extracted.
    """
    if name not in SHIPPED:
        raise ValueError(f"unknown shipped folder {name!r}; one of {', '.join(SHIPPED)}")
    try:
        root = importlib.resources.files(f"flexobs.data.{name}")
    except ModuleNotFoundError:
        raise FlexobsError(f"flexobs is installed without its {name}/ folder") from None
    path = Path(str(root))
    if not path.is_dir():
        raise FlexobsError(f"flexobs's {name}/ folder is not a directory on disk: {root}")
    return path
