"""Property-based tests (hypothesis) of bad input at the edges: the gearbox file (every
registry name), the command-line flags, recordings and target files. For every generated
input the result is either a clear error of the project's own exception type, naming what
was wrong, or a finite result; never a traceback from a library. The number of inputs per
target is `EXAMPLES` (fixed, derandomised, so CI runs the same inputs every time)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import tempfile
import zipfile
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import gearjax as gj  # noqa: E402
from gearjax import cli, parameters  # noqa: E402
from gearjax.files.gearbox_file import GearboxFileError  # noqa: E402
from gearjax.files.recording import RecordingError, spectrum_analysis  # noqa: E402
from gearjax.files.targets import TargetsError, load_targets  # noqa: E402

EXAMPLES = {"gearbox": 200, "cli": 300, "recording": 120, "targets": 300}


def _settings(n):
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


# values a careless user might type for any key: numbers of every size and sign, NaN and
# infinities, booleans, text, lists, nothing
ANY_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**7, 10**7), st.booleans(), st.none(),
    st.text(max_size=6), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
    st.sampled_from([0, -1, 1, 0.5, 2.0, 1e-300, 1e300, 1e-3, 1e3, 1e6, 58, 99]),
)


@_settings(EXAMPLES["gearbox"])
@given(name=st.sampled_from(sorted(parameters.REGISTRY)), value=ANY_VALUE)
def test_gearbox_file_values(name, value):
    """`load_gearbox(values={name: value})` (what `--set name=value` does)."""
    try:
        gb, op = gj.load_gearbox(values={name: value})
    except GearboxFileError as e:
        assert str(e).strip()
        return
    for s in gb.stages:  # accepted: a gear pair that exists
        g = s.geometry()
        assert all(math.isfinite(float(x)) for x in (g.L_CD, g.eps_a, g.p_bt, g.r_bp, g.r_bg))
        assert float(g.eps_a) >= 1.0 and float(g.L_AC) > 0
    assert math.isfinite(float(op.speed)) and float(op.speed) > 0


NUMERIC_FLAGS = {  # command: flags that take a number
    "simulate": ["--dt", "--duration", "--settle", "--speed-rpm", "--load-nm", "--oil-temp-c", "--quality-grade",
                 "--error-seed"],
    "sweep": ["--dt", "--duration", "--settle", "--chunk", "--workers", "--quality-grade"],
    "calibrate": ["--dt", "--duration", "--settle", "--max-iter", "--starts", "--detect-ratio", "--cores", "--load-nm"],
    "spectrum": ["--fs", "--ppr", "--shaft-hz", "--harmonics", "--revs-per-segment", "--segment-s", "--channel",
                 "--teeth", "--order-ratio"],
}
REQUIRED = {"simulate": [], "sweep": ["--out", "OUT/s.nc", "--grid", "wear_ratio_1=0,0.01"],
            "calibrate": ["--targets", "t.json", "--fit", "mesh_damping_ratio"], "spectrum": ["r.csv", "--teeth", "20"]}
NUMBER_TEXT = st.one_of(st.sampled_from(["0", "-0", "-1", "1", "2.5", "nan", "inf", "-inf", "1e400", "1e-400", "abc", "",
                                         "3/4", "0x10", "1,5", "7"]),
                        st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**9, 10**9).map(str))


@_settings(EXAMPLES["cli"])
@given(command=st.sampled_from(sorted(NUMERIC_FLAGS)), data=st.data())
def test_command_line_numbers(command, data):
    """Every numeric flag of `simulate`, `sweep`, `calibrate` and `spectrum`, with any text:
    either a parse error that names the flag (exit 2, before any work), or the command
    starts with a value that is finite."""
    flag = data.draw(st.sampled_from(NUMERIC_FLAGS[command]))
    text = data.draw(NUMBER_TEXT)
    with tempfile.TemporaryDirectory() as d:
        argv = [command, *(a.replace("OUT", d) for a in REQUIRED[command]), flag, text]
        started = []
        err = io.StringIO()

        def start(args):  # what each command checks before its work: the gearbox and its flags
            if args.command != "spectrum":
                cli._load(args)
            started.append(args)

        fake = {f"cmd_{c}": start for c in ("simulate", "sweep", "calibrate", "spectrum")}
        with mock.patch.multiple(cli, **fake), contextlib.redirect_stderr(err):
            try:
                cli.main(argv)
            except SystemExit as e:
                if e.code == 2:  # argparse: the flag is named
                    assert flag in err.getvalue(), err.getvalue()
                else:  # the gearbox file's check: a message that names the parameter
                    assert isinstance(e.code, str) and e.code.startswith("gearjax: error:"), e.code
                    assert flag.lstrip("-").replace("-", "_") in e.code, e.code
                return
        assert started, argv
        v = getattr(started[0], flag.lstrip("-").replace("-", "_"))
        for x in np.atleast_1d(np.asarray(v, dtype=object)):
            assert isinstance(x, (int, str)) or math.isfinite(float(x)), (argv, v)


def _recording_bytes(kind, data):
    if kind == "text":
        rows = data.draw(st.lists(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                                                     st.sampled_from(["x", "", "1e999"])), min_size=1, max_size=4),
                                  min_size=0, max_size=40))
        return "\n".join(",".join(str(c) for c in r) for r in rows).encode()
    if kind == "bytes":
        return data.draw(st.binary(max_size=400))
    if kind == "npy":
        n = data.draw(st.sampled_from([0, 1, 7, 2000]))  # few lengths: each new one compiles the analysis
        arr = data.draw(st.sampled_from(["sine", "nan", "const", "huge"]))
        t = np.arange(n) / 2000.0
        a = {"sine": np.stack([np.sin(2 * np.pi * 100 * t), (np.mod(t * 10, 1) < 0.5) * 5.0], 1),
             "nan": np.full((n, 2), np.nan), "const": np.ones((n, 2)), "huge": np.full((n, 2), 1e300)}[arr]
        buf = io.BytesIO()
        np.save(buf, a)
        return buf.getvalue()
    buf = io.BytesIO()  # zip
    with zipfile.ZipFile(buf, "w") as z:
        for k in range(data.draw(st.integers(0, 2))):
            z.writestr(f"m{k}.csv", data.draw(st.sampled_from(["1,2\n3,4\n", "a,b\n", "", "1\n" * 50])))
    return buf.getvalue()


@_settings(EXAMPLES["recording"])
@given(kind=st.sampled_from(["text", "bytes", "npy", "zip"]), data=st.data())
def test_recordings(kind, data):
    """`load_recording` on generated files (text with NaN, words and ragged rows, random
    bytes, arrays of NaN or 1e300, zips of 0-2 members), then `spectrum_analysis`: a named
    `RecordingError` / `ValueError`, or finite lines."""
    suffix = {"text": ".csv", "bytes": data.draw(st.sampled_from([".csv", ".npy", ".npz", ".zip", ".txt"])),
              "npy": ".npy", "zip": ".zip"}[kind]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"rec{suffix}"
        p.write_bytes(_recording_bytes(kind, data))
        tach = data.draw(st.sampled_from([None, 1]))
        try:
            rec = gj.load_recording(p, fs=2000.0, tach_channel=tach, ppr=None if tach is None else 1)
        except RecordingError as e:
            assert p.name in str(e), str(e)
            return
        assert np.all(np.isfinite(rec.data))
        teeth = data.draw(st.sampled_from([[5], [20], [400]]))
        try:
            lines = spectrum_analysis(rec, 0, teeth, [1.0], 2, shaft_hz=None if rec.tach is not None else 10.0)[0]
        except ValueError as e:  # RecordingError is one
            assert str(e).strip()
            return
        assert np.all(np.isfinite(np.asarray(lines.harmonics))) and np.all(np.isfinite(np.asarray(lines.sidebands)))


ROW_KEYS = ("speed_rpm", "load_nm", "oil_temp_c", "stage", "harmonic", "sideband", "amplitude")
GOOD_ROW = {"speed_rpm": 1485.0, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": 1, "harmonic": 1, "sideband": 0,
            "amplitude": 1.0}
JSON_ANY = st.recursive(st.one_of(st.none(), st.booleans(), st.floats(allow_nan=False), st.integers(-10**6, 10**6),
                                  st.text(max_size=5)),
                        lambda c: st.one_of(st.lists(c, max_size=3), st.dictionaries(st.text(max_size=5), c, max_size=3)),
                        max_leaves=12)


@_settings(EXAMPLES["targets"])
@given(doc=st.one_of(
    JSON_ANY,
    st.lists(st.fixed_dictionaries({}, optional={k: ANY_VALUE for k in (*ROW_KEYS, "uncertainty_db", "floor", "upper_bound")}),
             max_size=3).map(lambda rows: {"targets": rows}),
    st.lists(st.builds(lambda k, v: GOOD_ROW | {k: v}, st.sampled_from([*ROW_KEYS, "uncertainty_db", "floor", "upper_bound"]),
                       ANY_VALUE), min_size=1, max_size=3).map(lambda rows: {"targets": rows}),
))
def test_target_files(doc):
    """`load_targets` on generated JSON (any structure, rows with any value in any key):
    a `TargetsError` that names the file, or targets that are finite and usable."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "t.json"
        try:
            p.write_text(json.dumps(doc))
        except ValueError:
            return  # not JSON (NaN): nothing to read
        try:
            t = load_targets(p)
        except TargetsError as e:
            assert "t.json" in str(e), str(e)
            return
        assert len(t) >= 1 and np.all(np.isfinite(t.amplitude)) and np.all(t.amplitude > 0)
        assert set(np.unique(t.stage)) <= {1, 2} and np.all(t.harmonic >= 1)
