"""The examples in python/examples run as scripts (with --quick: a small fit)."""
import os
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = sorted((pathlib.Path(__file__).resolve().parent.parent / "examples").glob("*.py"))


def test_there_are_examples():
    assert EXAMPLES


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda path: path.name)
def test_the_example_runs(script, tmp_path):
    run = subprocess.run([sys.executable, str(script), "--quick", "--out", str(tmp_path)], capture_output=True,
                         text=True, env=dict(os.environ, MPLBACKEND="Agg"), timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert (tmp_path / "model.json").is_file()
    assert (tmp_path / "reproductions.png").stat().st_size > 1000
    assert "1 kHz loop" in run.stdout
