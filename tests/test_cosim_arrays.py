"""FMI 3 array variables through the master: described with their shape, recorded and set
element-wise as ``name[i]`` / ``name[i,j]`` (1-based, row-major), on an FMU compiled here from
C sources written for the test (tests/fixtures/arrays: y = M[1,:] + u * M[2,:])."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from cosim_fixtures.support import Comp, ssd, ssv, write_ssp

from flexobs.cosim import Master, load_ssp
from flexobs.errors import FMUError, SSPError

SOURCES = Path(__file__).resolve().parent / "fixtures" / "arrays"


@pytest.fixture(scope="module")
def arrays_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from flexobs.toolchain import COMPILE_FLAGS, find_compiler

    try:
        cc = find_compiler()
    except FMUError as exc:
        pytest.skip(str(exc))
    out = tmp_path_factory.mktemp("arrays")
    lib = out / f"Arrays{fmpy.sharedLibraryExtension}"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        [cc.path, *COMPILE_FLAGS, f"-I{include}", "-o", str(lib)]
        + [str(SOURCES / "arrays.c"), str(SOURCES / "stubs.c")],
        check=True,
        capture_output=True,
    )
    fmu = out / "Arrays.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.write(SOURCES / "modelDescription.xml", "modelDescription.xml")
        zf.write(lib, f"binaries/{fmpy.platform_tuple}/{lib.name}")
    return fmu


def system(tmp_path: Path, fmu: Path, bindings: str = "") -> Path:
    text = ssd([Comp("A", "resources/Arrays.fmu", [], bindings)])
    return write_ssp(tmp_path / "a.ssp", text, {"resources/Arrays.fmu": fmu})


def test_array_elements_are_recorded(tmp_path: Path, arrays_fmu: Path) -> None:
    u = np.array([0.0, 1.0, 2.0, -1.0, 0.5])
    record = ["A.y[1]", "A.y[2]", "A.y[3]", "A.M[2,3]", "A.matrix[1,2]"]
    with Master(system(tmp_path, arrays_fmu), record=record, input_override={"A.u": u}) as m:
        r = m.run(0.005)
    assert list(r) == ["time", "A.y[1]", "A.y[2]", "A.y[3]", "A.M[2,3]", "A.M[1,2]"]
    for j, (top, bottom) in enumerate([(1, 4), (2, 5), (3, 6)], 1):
        assert np.array_equal(r[f"A.y[{j}]"], top + u * bottom)
    assert np.all(r["A.M[2,3]"] == 6.0) and np.all(r["A.M[1,2]"] == 2.0)


def test_array_elements_are_set_by_bindings_and_overrides(tmp_path: Path, arrays_fmu: Path) -> None:
    """A binding sets M[1,1] through the alias ``matrix``, a run-time override M[2,3]; the
    other elements keep their start values."""
    values = ssv({"matrix[1,1]": -1.0, "M[2,2]": 0.5})
    bind = '<ssd:ParameterBinding source="resources/m.ssv"/>'
    text = ssd([Comp("A", "resources/Arrays.fmu", [], bind)])
    p = write_ssp(
        tmp_path / "b.ssp", text, {"resources/Arrays.fmu": arrays_fmu, "resources/m.ssv": values}
    )
    with load_ssp(p) as s:
        assert s.parameters["A"]["M"].value == (-1.0, 2.0, 3.0, 4.0, 0.5, 6.0)
    u = np.full(3, 2.0)
    with Master(
        p,
        record=["A.y[1]", "A.y[2]", "A.y[3]"],
        input_override={"A.u": u},
        extra_parameters={"A": {"M[2,3]": 10.0}},
    ) as m:
        r = m.run(0.003)
    assert [r[f"A.y[{j}]"][0] for j in (1, 2, 3)] == [-1.0 + 2 * 4.0, 2.0 + 2 * 0.5, 3.0 + 2 * 10.0]


@pytest.mark.parametrize(
    ("record", "params", "message"),
    [
        (["A.y"], {}, r"record 'A.y': y is an array \(3\) of Float64; record its elements y\[i\]"),
        (["A.y[4]"], {}, r"y\[4\]: y has shape 3, indices are 1-based"),
        (["A.M[1]"], {}, r"M\[1\]: M has shape 2x3"),
        ([], {"M": 1.0}, r"A.M is an array; set its elements M\[i\] one by one"),
    ],
)
def test_arrays_are_refused_whole_and_out_of_range(
    tmp_path: Path, arrays_fmu: Path, record: list[str], params: dict, message: str
) -> None:
    with pytest.raises(SSPError, match=message):
        Master(system(tmp_path, arrays_fmu), record=record, extra_parameters={"A": params})


def test_array_elements_are_not_overridden(tmp_path: Path, arrays_fmu: Path) -> None:
    with pytest.raises(SSPError, match=r"'A.y\[1\]': elements of FMI 3 arrays are only recorded"):
        Master(system(tmp_path, arrays_fmu), input_override={"A.y[1]": np.ones(3)})


def test_the_native_engine_refuses_arrays_in_one_line(tmp_path: Path, arrays_fmu: Path) -> None:
    with Master(system(tmp_path, arrays_fmu), record=["A.y[1]"]) as m:
        assert np.all(m.run(0.002)["A.y[1]"] == 1.0)
        with pytest.raises(FMUError, match=r"the array y is recorded by the Python engine only"):
            m.run(0.002, engine="native")
