"""Benchmarks run in CI only in their quick smoke mode, with no timing assertions."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_forward_step_quick(tmp_path):
    spec = importlib.util.spec_from_file_location("forward_step", ROOT / "benchmarks" / "forward_step.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "fw.json"
    mod.main(["--quick", "--json", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [r["friction"] for r in rows] == ["ehl", "constant", "none"]
    assert all(r["us_per_rk4_step"] > 0 for r in rows)
