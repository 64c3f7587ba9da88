"""The estimate writer (output.atomic_to_csv's fast path) writes what pandas writes, byte for
byte, with and without pyarrow."""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest

from pcc_estimation import output
from pcc_estimation.output import _plain_csv_columns, _write_csv_rows, atomic_to_csv

# Every layout of repr: positional and scientific on both sides of each switch, whole numbers,
# signed zeros, subnormals, the extremes, NaN and the infinities.
EDGES = [
    0.0, -0.0, 1.0, -2.0, 0.1, 1 / 3, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
    1e-4, 9.999999999999999e-05, 1e-5, 1e-6, 1e-7, 0.00012345678901234, 1e9, 1e10, 9999999999.5,
    1e15, 1e16, 9999999999999998.0, 123456789012345.67, 2.0**53, np.nan, np.inf, -np.inf,
]  # fmt: skip


def _frame(rows: int) -> pd.DataFrame:
    rng = np.random.default_rng(17)
    mag = 10.0 ** rng.uniform(-9, 18, rows)
    cols = {
        "t": 0.05 * np.arange(rows),
        "wide": rng.standard_normal(rows) * mag,
        "unit": rng.uniform(-1, 1, rows),
        "flag": rng.integers(0, 2, rows).astype(float),
        "count": rng.integers(-5, 10**12, rows),
        "edge": np.resize(np.array(EDGES), rows),
    }
    df = pd.DataFrame(cols)
    df.loc[rng.random(rows) < 0.05, "unit"] = np.nan
    return df


@pytest.mark.parametrize("arrow", [True, False])
def test_rows_are_pandas_bytes(arrow):
    if arrow:
        pytest.importorskip("pyarrow")
    df = _frame(3000)
    buf = io.BytesIO()
    cols = _plain_csv_columns(df)
    assert cols is not None
    # several chunks, the last one short
    old, output._CHUNK_ROWS = output._CHUNK_ROWS, 1000 - 7
    try:
        _write_csv_rows(cols, list(df.columns), buf, arrow=arrow)
    finally:
        output._CHUNK_ROWS = old
    assert buf.getvalue() == df.to_csv(index=False).encode()


def test_atomic_to_csv_writes_an_estimate_as_pandas_does(tmp_path):
    df = _frame(500)
    atomic_to_csv(df, tmp_path / "e.csv", index=False)
    assert (tmp_path / "e.csv").read_bytes() == df.to_csv(index=False).encode()


@pytest.mark.parametrize(
    "frame",
    [
        pd.DataFrame({"a": [1.0, np.nan]}),  # one column: pandas quotes the empty field
        pd.DataFrame({"a,b": [1.0], "c": [2.0]}),  # a name that needs quoting
        pd.DataFrame({"a": ["x"], "b": [2.0]}),  # text
        pd.DataFrame({"a": [True], "b": [2.0]}),
        pd.DataFrame({"a": np.array([1.5], np.float32), "b": [2.0]}),
        pd.DataFrame({"a": [], "b": []}),
        pd.DataFrame([[1.0, 2.0]], columns=pd.MultiIndex.from_tuples([("a", "x"), ("a", "y")])),
    ],
)
def test_other_frames_go_to_pandas(frame, tmp_path):
    assert _plain_csv_columns(frame) is None
    atomic_to_csv(frame, tmp_path / "x.csv", index=False)
    assert (tmp_path / "x.csv").read_bytes() == frame.to_csv(index=False).encode()
