"""The public API: the README's Python example is examples/quickstart.py, and it runs."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import lugre_torch

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "quickstart.py"


def test_readme_example_is_the_quickstart_script():
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert EXAMPLE.read_text() in blocks


def test_public_names_resolve():
    for name in lugre_torch.__all__:
        assert getattr(lugre_torch, name) is not None, name


@pytest.mark.slow
def test_quickstart_runs_and_the_mbnn_compensates():
    proc = subprocess.run([sys.executable, str(EXAMPLE)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.strip().splitlines()
    assert re.match(r"E = [0-9.e+-]+ \(mm/s\)\^2 after 5 epochs", lines[-3])
    none, mbnn = (eval(line.split(" ", 1)[1]) for line in lines[-2:])  # {'emax': ..., 'erms': ...}
    assert lines[-2].startswith("none ") and lines[-1].startswith("mbnn_start ")
    # the paper's Table 4 reports 54.6 % (Emax) and 75.5 % (Erms) less error with the MBNN; even 5 epochs beat that
    assert mbnn["emax"] < (1 - 0.546) * none["emax"] and mbnn["erms"] < (1 - 0.755) * none["erms"]


def test_version_is_the_one_in_pyproject():
    """One version, from one source: pyproject.toml's, read through the installed metadata."""
    import tomllib
    from pathlib import Path

    import lugre_torch

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    assert lugre_torch.__version__ == project["version"]
