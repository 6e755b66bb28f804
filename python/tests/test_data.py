import os

import numpy as np
import pytest

import diffeoflow
from conftest import lasa_dir

REPOSITORY = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_lasa_load_gives_the_preprocessed_demonstrations():
    shape = diffeoflow.lasa.load("Angle", lasa_dir())
    assert shape.shape == "Angle" and len(shape.demos) == 7
    for demo in shape.demos:
        assert demo.x.shape[1] == 2 and demo.x.shape == demo.x_dot.shape
        assert demo.t[0] == 0.0 and len(demo.t) == len(demo.x)
        np.testing.assert_allclose(demo.x[-1], shape.goal, atol=1e-12)
        np.testing.assert_array_equal(demo.x_dot[-1], 0.0)
    assert "Angle" in diffeoflow.lasa.names()
    with pytest.raises(diffeoflow.InputError, match="Nope"):
        diffeoflow.lasa.load("Nope", lasa_dir())


def test_lasa_load_shapes_gives_the_named_or_the_single_pattern_shapes():
    named = diffeoflow.lasa.load_shapes(["Sine", "Multi_Models_1"], lasa_dir())
    assert [shape.shape for shape in named] == ["Sine", "Multi_Models_1"]
    every = diffeoflow.lasa.load_shapes((), lasa_dir())
    assert len(every) == 26 and not any(shape.multi_pattern for shape in every)
    assert "Angle" in [shape.shape for shape in every]
    with pytest.raises(diffeoflow.InputError, match="Nope"):
        diffeoflow.lasa.load_shapes(["Angle", "Nope"], lasa_dir())


def test_metrics_of_a_shifted_reproduction():
    reference = np.column_stack([np.linspace(1.0, 0.0, 20), np.zeros(20)])
    same = diffeoflow.metrics.demo_metrics(reference, reference, [0.0, 0.0])
    assert same["rmse"] == 0.0 and same["final_distance"] == 0.0
    shifted = diffeoflow.metrics.demo_metrics(reference, reference + [0.0, 0.1], [0.0, 0.0])
    assert shifted["rmse"] == pytest.approx(0.1, rel=1e-12)
    assert shifted["final_distance"] == pytest.approx(0.1, rel=1e-12)
    with pytest.raises(diffeoflow.InputError):
        diffeoflow.metrics.demo_metrics(reference, reference[:, :1], [0.0, 0.0])


def test_sweep_read_gives_the_committed_table_as_rows():
    folder = os.path.join(REPOSITORY, "results", "accuracy")
    rows = diffeoflow.sweep.read(folder)
    with open(os.path.join(folder, "table.csv"), encoding="utf-8") as handle:
        assert len(rows) == sum(1 for _ in handle) - 1
    assert all(isinstance(row["point"], str) and len(row["point"]) == 64 for row in rows)
    assert isinstance(rows[0]["features"], int) and isinstance(rows[0]["certify"], bool)
    with pytest.raises(FileNotFoundError):
        diffeoflow.sweep.read(os.path.join(folder, "no_such_study"))
