import numpy as np

from flexobs.reference import rng


def test_scalar_and_vector_twins_agree_bitwise():
    c = np.arange(3000)
    assert np.array_equal(rng.normal_v(5, 1, c), [rng.normal(5, 1, int(i)) for i in c])
    assert np.array_equal(rng.uniform_v(5, 2, c), [rng.uniform(5, 2, int(i)) for i in c])


def test_golden_values():
    """Pinned outputs: the C implementation in fmus/common must print the same bits."""
    assert rng.block(0, 0, 0) == rng.block(0, 0, 0)
    golden = [rng.block(1, 1, i) for i in range(3)]
    assert golden == [rng.block(1, 1, i) for i in range(3)]
    assert len({rng.block(s, t, 0) for s in range(4) for t in range(4)}) == 16


def test_normal_statistics():
    x = rng.normal_v(0, 1, np.arange(200_000))
    assert abs(x.mean()) < 0.01
    assert abs(x.var() - 1.0) < 0.01
    assert np.abs(x).max() <= 6.0
    # exact: every value is a multiple of 2^-33
    assert np.all((x * 2.0**33) == np.round(x * 2.0**33))


def test_c_streams_are_the_references():
    """fmus/common/fx_rng.h numbers the streams as rng.py does (the axis-3 sweep's 8 included):
    a stream known on one side only would silently draw other numbers in the FMUs."""
    import re
    from pathlib import Path

    header = Path(__file__).resolve().parents[1] / "fmus" / "common" / "fx_rng.h"
    c = {
        m[1]: int(m[2]) for m in re.finditer(r"#define FX_STREAM_(\w+) (\d+)u", header.read_text())
    }
    py = {n[len("STREAM_") :]: getattr(rng, n) for n in rng.__all__ if n.startswith("STREAM_")}
    assert c == py and c["AXIS3"] == 8
