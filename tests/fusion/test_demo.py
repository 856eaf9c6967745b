"""python -m fusion.demo: the table of means and standard errors over seeds."""

from __future__ import annotations

import numpy as np

from fusion import demo


def test_mean_and_standard_error():
    """[1, 2, 3]: mean 2, sample standard deviation 1, standard error 1 / sqrt(3)."""
    assert demo._mean_se(np.array([1.0, 2.0, 3.0])) == "2.000 +- 0.577"
    assert demo._mean_se(np.array([0.25])) == "0.250"


def test_table_has_a_row_per_configuration_and_a_value_per_seed():
    rows = demo.table(10, [0, 1, 2])
    assert len(rows) == 1 + 3 * len(demo.SENSOR_SETS)
    assert rows[0][:2] == ("raw VO (integrated)", "-")
    for _, _, values in rows:
        assert values.shape == (3, 4) and np.all(np.isfinite(values))


def test_main_prints_means_over_the_seeds(capsys):
    demo.main(["--steps", "10", "--seeds", "2", "--seed", "5"])
    out = capsys.readouterr().out
    assert "mean +- standard error over seeds 5..6" in out
    assert "| imu+vo " in out and " +- " in out
