"""The method benchmark's ceiling: the detail scaled in log space, worked by hand."""

import numpy as np

from brdf_usd.benchmarks.method import scaled_detail


def test_scaled_detail_spans_the_model_to_the_table_and_beyond():
    table = np.array([[2.0, 0.5, 0.0], [4.0, -1.0, 3.0]])
    model = np.array([[1.0, 2.0, 1.0], [1.0, 1.0, 0.0]])
    np.testing.assert_allclose(scaled_detail(table, model, 1.0), table)
    # k = 0: the edited analytic model wherever both are positive; the table elsewhere
    np.testing.assert_allclose(scaled_detail(table, model, 0.0), [[1.0, 2.0, 0.0],
                                                                  [1.0, -1.0, 3.0]])
    # k = 1/2: the geometric mean; k = 2: the detail doubled in log space
    np.testing.assert_allclose(scaled_detail(table, model, 0.5)[0, :2], [np.sqrt(2.0), 1.0])
    np.testing.assert_allclose(scaled_detail(table, model, 2.0)[0, :2], [4.0, 0.125])
    np.testing.assert_allclose(scaled_detail(table, model, 2.0)[1, 0], 16.0)
