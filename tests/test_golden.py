"""Every estimator's output equals the stored golden estimates (``tests/golden.py``) to 1e-9.

The golden file was made before a restructuring: this test is what says the maths did not move.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests import golden
from tests.conftest import TOL_GOLDEN


@pytest.fixture(scope="module")
def stored() -> dict[str, np.ndarray]:
    with np.load(golden.GOLDEN) as z:
        return dict(z)


@pytest.fixture(scope="module")
def recs():
    return golden.recordings()


@pytest.mark.parametrize("case", golden.cases(), ids=lambda c: golden.key(*c))
def test_estimates_equal_golden(case, stored, recs):
    rname, ename, params = case
    df = golden.estimate(recs[rname], ename, params)
    k = golden.key(*case)
    assert list(df.columns) == list(stored[k + ":columns"])
    ref = stored[k + ":values"]
    assert df.shape == ref.shape
    np.testing.assert_array_equal(np.isnan(df.to_numpy()), np.isnan(ref))
    np.testing.assert_allclose(df.to_numpy(), ref, rtol=0, atol=TOL_GOLDEN, equal_nan=True)
