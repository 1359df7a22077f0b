"""How many variables each FMU declares (issue 27): an importer pays per variable, per load
(fmpy parses every one) or per step (benchmarks/importer_variables.py, docs/fmus.md: ecos ran
the FMI 2 system 6.2x slower with the Observer's LPV tables as 3,234 scalars, 3,354 variables,
than with them packed in one String, 121). Counted as the children of <ModelVariables>: an
FMI 3 array counts once, FMI 3's `time` and clocks count too."""

from __future__ import annotations

import zipfile

import pytest
from lxml import etree

from flexobs.fmu.build import FMI3_FIXED

FLAVOURS = (3, 2, FMI3_FIXED, "py")
#: today's counts (2026-12-24) per flavour 3, 2, fmi3-fixed, pythonfmu: no more from here on
TODAY = {
    "Plant": (53, 51, 52, 51),
    "Excitation": (34, 32, 33, 32),
    "DisturbanceObserver": (104, 102, 103, 102),
}
OBSERVER_LIMIT = 150  # issue 27 part 1, in every flavour


def count(fmu) -> int:
    with zipfile.ZipFile(fmu) as z:
        root = etree.fromstring(z.read("modelDescription.xml"))
    return len(root.find("ModelVariables"))


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("name", sorted(TODAY))
def test_no_fmu_declares_more_variables_than_today(built_fmus, name, flavour):
    assert count(built_fmus[name][flavour]) <= TODAY[name][FLAVOURS.index(flavour)]


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_the_observer_declares_at_most_150_variables(built_fmus, flavour):
    assert count(built_fmus["Observer"][flavour]) <= OBSERVER_LIMIT
