"""Packed tables (issue 27): a String parameter that carries double arrays of the model
(description.toml ``packs``; fmus/common/fmu_packed.c, flexobs.packed), on the toy model
tests/fixtures/packed in every native flavour: the values arrive in their places to the bit, a
get returns flexobs.packed's encoding of what is held, and a bad value is refused with the
reason, nothing taken."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_driver import Driver, Unzipped

from flexobs.errors import FMUError, ParameterError
from flexobs.fmu.build import FMI3_FIXED, build_fmus
from flexobs.fmu.spec import load_model
from flexobs.packed import pack, unpack

FIXTURE = __import__("pathlib").Path(__file__).parent / "fixtures" / "packed"
FLAVOURS = (3, 2, FMI3_FIXED)
A = np.array([0.1, -2.5, 1e-300])
B = np.array([[3.0, -0.0], [np.pi, 7e10]])


def weighted(a: np.ndarray, b: np.ndarray, scale: float = 1.0, u: float = 0.0) -> float:
    """The fixture's output, in model.c's order of operations."""
    s = 0.0
    for i in range(3):
        s += float(i + 1) * a[i]
    for i in range(2):
        for j in range(2):
            s += 10.0 * float(2 * i + j + 1) * b[i][j]
    return scale * s + u


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("packed")
    built = build_fmus(out, [FIXTURE], fmi_versions=FLAVOURS)["Packed"]
    return {f: Unzipped(p, tmp_path_factory.mktemp(f"packed{f}")) for f, p in built.items()}


def started(u: Unzipped, table: str | None = None) -> Driver:
    d = Driver(u, outputs=["y"])
    d.initialize({} if table is None else {"table": table})
    return d


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_the_tables_arrive_in_their_places_and_read_back_as_packed(unzipped, flavour):
    text = pack([A, B])
    d = started(unzipped[flavour], text)
    assert d.tick({"u": 0.5}) == [weighted(A, B, u=0.5)]
    assert d.get(["table"]) == [text]
    d.free()


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_the_start_value_is_all_zero_and_tunable_while_running(unzipped, flavour):
    d = started(unzipped[flavour])
    assert d.get(["table"]) == [""] and d.tick() == [0.0]
    d.set({"table": pack([A, B])})  # tunable: taken between ticks
    assert d.tick() == [weighted(A, B)]
    d.set({"table": ""})
    assert d.tick() == [0.0] and d.get(["table"]) == [""]
    d.free()


def _bad_values() -> list[tuple[str, str]]:
    good = pack([A, B])
    flipped = good[:-6] + ("A" if good[-6] != "A" else "B") + good[-5:]
    short = pack([A, B[0]])
    return [
        (good.replace("fxp1:", "fxp2:"), "not a packed table"),
        (flipped, "checksum does not match"),
        (short, "base64 characters, the FMU's 7 values need"),
        (good[:-2] + "!=", "not valid base64"),
        ("fxp1:zzzzzzzz:" + good[14:], "checksum is not 8 hex digits"),
    ]


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("value, reason", _bad_values())
def test_a_bad_value_is_refused_with_the_reason_and_nothing_taken(unzipped, flavour, value, reason):
    text = pack([A, B])
    d = started(unzipped[flavour], text)
    with pytest.raises(FMICallException):
        d.set({"table": value})
    assert any(reason in m for m in d.messages), d.messages
    assert d.get(["table"]) == [text]  # the FMI 3 and FMI 2 error states still allow getters
    d.free()


def test_a_non_finite_value_is_refused(unzipped):
    raw = np.concatenate([A, B.ravel()]).astype("<f8")
    raw[4] = np.inf
    import base64
    import zlib

    value = f"fxp1:{zlib.crc32(raw.tobytes()):08x}:{base64.b64encode(raw.tobytes()).decode()}"
    d = Driver(unzipped[2], outputs=["y"])
    with pytest.raises(FMICallException):
        d.set({"table": value})
    assert any("not finite" in m for m in d.messages)
    with pytest.raises(ParameterError, match="not finite"):
        unpack(value, [(3,), (2, 2)])
    d.free()


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_a_saved_state_restores_the_tables(unzipped, flavour):
    d = started(unzipped[flavour], pack([A, B]))
    state = d.fmu.getFMUState()
    d.set({"table": ""})
    d.fmu.setFMUState(state)
    assert d.get(["table"]) == [pack([A, B])] and d.tick() == [weighted(A, B)]
    d.fmu.freeFMUState(state)
    d.free()


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_the_fmus_validate(unzipped, flavour):
    assert validate_fmu(str(unzipped[flavour].path)) == []


def test_python_and_c_encode_alike_and_unpack_inverts_pack():
    for arrays in ([A, B], [np.zeros(3), np.zeros((2, 2))], [A, -0.0 * B]):
        back = unpack(pack(arrays), [(3,), (2, 2)])
        assert all(
            np.array_equal(x, y) and x.tobytes() == np.asarray(y, float).tobytes()
            for x, y in zip(back, arrays, strict=True)
        )
    assert pack([np.zeros(3), np.zeros((2, 2))]) == ""
    assert pack([np.zeros(3), -0.0 * np.ones((2, 2))]) != ""  # -0.0 is not +0.0: kept


def test_a_string_must_pack_internal_doubles(tmp_path):
    (tmp_path / "model.c").write_text((FIXTURE / "model.c").read_text())
    text = (
        (FIXTURE / "description.toml")
        .read_text()
        .replace('packs = ["a", "b"]', 'packs = ["a", "scale"]')
    )
    (tmp_path / "description.toml").write_text(text)
    with pytest.raises(FMUError, match="packs 'scale': no \\[\\[internal\\]\\] double"):
        load_model(tmp_path)


FMI3 = (3, FMI3_FIXED)


def _array_vrs(u: Unzipped) -> list[int]:
    return [u.vars["a"].valueReference, u.vars["b"].valueReference]


@pytest.mark.parametrize("flavour", FMI3)
def test_fmi3_sets_the_tables_as_arrays_with_one_call(unzipped, flavour):
    """FMI 3 declares each packed array as a Float64 array (fixed <Dimension>s): one
    fmi3SetFloat64 of all elements, row-major, sets the tables the String carries."""
    u = unzipped[flavour]
    assert [int(d.start) for d in u.vars["b"].dimensions] == [2, 2]
    d = Driver(u, outputs=["y"])
    d.fmu.setFloat64(_array_vrs(u), [*A, *B.ravel()])
    d.initialize()
    assert d.get(["table"]) == [pack([A, B])] and d.tick() == [weighted(A, B)]
    d.set({"table": pack([2 * A, 3 * B])})  # and the String sets what the arrays read
    assert d.fmu.getFloat64(_array_vrs(u), 7) == [*(2 * A), *(3 * B).ravel()]
    d.free()


@pytest.mark.parametrize("flavour", FMI3)
def test_fmi3_arrays_refuse_a_wrong_count_and_a_non_finite_element(unzipped, flavour):
    u = unzipped[flavour]
    d = Driver(u, outputs=["y"])
    with pytest.raises(FMICallException):
        d.fmu.setFloat64(_array_vrs(u), [*A, *B.ravel(), 0.0])
    assert any("differs from the 7 values of these 2 variables" in m for m in d.messages)
    d.free()
    d = Driver(u, outputs=["y"])
    with pytest.raises(FMICallException):
        d.fmu.setFloat64(_array_vrs(u), [*A, 1.0, np.nan, 2.0, 3.0])
    assert any("for 'b'" in m and "not finite" in m for m in d.messages), d.messages
    assert d.fmu.getFloat64(_array_vrs(u), 7) == [0.0] * 7  # nothing taken
    d.free()


def test_fmi2_declares_no_arrays(unzipped):
    assert "a" not in unzipped[2].vars and "b" not in unzipped[2].vars


@pytest.mark.parametrize("flavour", FMI3)
def test_the_fmi3_observer_runs_the_same_bits_with_its_tables_set_as_arrays(
    fmu, flavour, lpv_designs, two_axis_run
):
    """The product: the LPV Observer's 8 tables set as FMI 3 arrays (one fmi3SetFloat64) run
    the bits of the same tables set as the packed String."""
    from flexobs.design.fmu_parameters import lpv_observer_parameters
    from flexobs.reference.lpv_observer import LPV_TABLES, lpv_table_shapes

    _, run = two_axis_run
    params = lpv_observer_parameters(lpv_designs["6K+coulomb"])
    u = fmu("Observer", flavour)
    names = [f"{b}_lpv" for b in LPV_TABLES]
    tables = unpack(params["lpv_tables"], lpv_table_shapes())
    runs = []
    for as_arrays in (False, True):
        d = Driver(u, outputs=["dq2_hat", "e"])
        if as_arrays:
            vrs = [u.vars[n].valueReference for n in names]
            d.fmu.setFloat64(vrs, list(np.concatenate([t.ravel() for t in tables])))
            d.initialize({k: v for k, v in params.items() if k != "lpv_tables"})
            assert d.get(["lpv_tables"]) == [params["lpv_tables"]]
        else:
            d.initialize(params)
        inputs = zip(run.Iref2[:500], run.q2m[:500], run.q3m[:500], strict=True)
        runs.append([d.tick({"Iref2": a, "q2m": b, "q3m": c}) for a, b, c in inputs])
        d.free()
    assert runs[0] == runs[1]
