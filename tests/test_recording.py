"""Recording loader (every format, every documented error), `gearjax spectrum`, and the
real PHM09 helical-gearbox recordings in ../shared (skipped when that folder is absent)."""

import json
import zipfile

import numpy as np
import pytest
from conftest import SHARED

import gearjax as gj
from gearjax.cli import main
from gearjax.files.recording import RecordingError

FS = 5000.0
PHM = SHARED / "data" / "phm09-helical"
PHM_FS = 66666.67  # README of the data set
PHM_FILES = {"helical_1_30hz_High_1.zip": 30.0, "helical_1_40hz_High_1.zip": 40.0,
             "helical_1_50hz_High_1.zip": 50.0, "helical_2_40hz_High_1.zip": 40.0}


@pytest.fixture(scope="module")
def table():
    """Three channels, 2000 samples: two signals and a 4-pulse-per-rev tachometer at 25 rev/s."""
    t = np.arange(2000) / FS
    a = np.sin(2 * np.pi * 100 * t)
    b = 0.5 * np.cos(2 * np.pi * 310 * t) + 0.01
    tach = (np.mod(25 * t * 4, 1.0) < 0.5) * 5.0
    return np.stack([a, b, tach], axis=1)


def write_text(path, arr, sep=" ", header=None):
    lines = [sep.join(header)] if header else []
    lines += [sep.join(f"{v:.17g}" for v in row) for row in arr]
    path.write_text("\n".join(lines) + "\n")


def write_mat73(path, **arrays):
    """A MATLAB v7.3 file as MATLAB writes it: HDF5 with a 512-byte MAT header, arrays transposed."""
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        for k, v in arrays.items():
            f.create_dataset(k, data=np.asarray(v).T)
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Dec 14 00:00:00 2026 HDF5 schema 1.00 ."
    with open(path, "r+b") as f:
        f.write(header.ljust(116) + b"\x00" * 8 + b"\x00\x02" + b"IM")


def writers(tmp_path, arr):
    import scipy.io

    files = {}
    p = tmp_path / "rec.csv"
    write_text(p, arr, sep=",", header=["acc_a", "acc_b", "tach"])
    files["csv with header"] = (p, ("acc_a", "acc_b", "tach"), {})
    p = tmp_path / "rec.txt"
    write_text(p, arr, sep="   ")
    files["whitespace text"] = (p, None, {})
    p = tmp_path / "rec.tsv"
    write_text(p, arr, sep="\t")
    files["tab text"] = (p, None, {})
    p = tmp_path / "rec.zip"
    with zipfile.ZipFile(p, "w") as z:
        z.write(tmp_path / "rec.txt", "inside/rec.txt")
    files["zip of text"] = (p, None, {})
    p = tmp_path / "rec.npy"
    np.save(p, arr)
    files["npy"] = (p, None, {})
    p = tmp_path / "rec_t.npy"
    np.save(p, arr.T)  # channels along rows: read transposed
    files["npy transposed"] = (p, None, {})
    p = tmp_path / "rec.npz"
    np.savez(p, acc_a=arr[:, 0], acc_b=arr[:, 1], tach=arr[:, 2], fs=FS)
    files["npz per channel"] = (p, ("acc_a", "acc_b", "tach"), {"no_fs": True})
    p = tmp_path / "rec2.npz"
    np.savez(p, data=arr)
    files["npz 2-D"] = (p, None, {})
    p = tmp_path / "rec.mat"
    scipy.io.savemat(p, {"data": arr, "fs": FS})
    files["mat v5"] = (p, None, {"no_fs": True})
    p = tmp_path / "rec73.mat"
    write_mat73(p, acc_a=arr[:, 0], acc_b=arr[:, 1], tach=arr[:, 2], fs=np.array([[FS]]))
    files["mat v7.3"] = (p, ("acc_a", "acc_b", "tach"), {"no_fs": True})
    return files


def test_every_format_round_trips(tmp_path, table):
    for label, (path, names, opt) in writers(tmp_path, table).items():
        rec = gj.load_recording(path, fs=None if opt.get("no_fs") else FS, tach_channel=2, ppr=4)
        np.testing.assert_allclose(rec.data, table[:, :2].T, rtol=1e-15, atol=0, err_msg=label)
        np.testing.assert_allclose(rec.tach, table[:, 2], err_msg=label)
        assert rec.fs == FS, label
        assert rec.names == (names[:2] if names else ("ch0", "ch1")), label
        assert rec.shaft_speed() == pytest.approx(25.0, rel=1e-3), label
        assert rec.duration == pytest.approx(2000 / FS)


def test_channel_selection_units_and_sidecar(tmp_path, table):
    p = tmp_path / "run.csv"
    write_text(p, table, sep=",", header=["acc_a", "acc_b", "tach"])
    rec = gj.load_recording(p, fs=FS, channels=["acc_b"], units=["m/s^2", "g", "V"])
    assert rec.names == ("acc_b",) and rec.units == ("g",) and rec.tach is None
    np.testing.assert_allclose(rec.channel("acc_b"), table[:, 1])
    np.testing.assert_allclose(rec.channel(0), table[:, 1])
    (tmp_path / "run.csv.toml").write_text(
        'fs_hz = 5000.0\nchannels = ["x", "y", "tach"]\nunits = "g"\ntach_channel = "tach"\nppr = 4\n'
        '[metadata]\nload = "high"\n')
    rec = gj.load_recording(p)
    assert rec.fs == FS and rec.names == ("x", "y") and rec.units == ("g", "g") and rec.ppr == 4
    assert rec.metadata == {"load": "high"}
    assert rec.shaft_speed() == pytest.approx(25.0, rel=1e-3)
    rec = gj.load_recording(p, fs=2 * FS, channels=[1])  # arguments override the sidecar
    assert rec.fs == 2 * FS and rec.names == ("y",)


def bad_files(tmp_path):
    good = "\n".join(f"{i * 0.1} {np.sin(i)} 0.0" for i in range(50))
    cases = {}
    p = tmp_path / "short_row.txt"
    p.write_text(good + "\n1.0 2.0\n" + good)
    cases["short_row"] = (p, {}, "line 51 has 2 columns, expected 3")
    p = tmp_path / "text_row.csv"
    p.write_text("a,b\n1,2\n3,oops\n5,6\n")
    cases["non_numeric"] = (p, {}, "line 3 is not numeric: '3,oops'")
    p = tmp_path / "nan.txt"
    p.write_text(good.replace(f"{np.sin(7)}", "nan", 1))
    cases["nan"] = (p, {}, r"channel 1 \('ch1'\) has 1 NaN or inf samples, the first at sample 7")
    p = tmp_path / "inf.npy"
    a = np.ones((100, 2))
    a[40, 0] = np.inf
    np.save(p, a)
    cases["inf"] = (p, {}, r"channel 0 \('ch0'\) has 1 NaN or inf samples, the first at sample 40")
    p = tmp_path / "empty.csv"
    p.write_text("# only a comment\n")
    cases["empty"] = (p, {}, "no data rows")
    p = tmp_path / "rec.wav"
    p.write_bytes(b"RIFF")
    cases["format"] = (p, {}, "unknown format '.wav'")
    p = tmp_path / "two.zip"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("a.txt", good)
        z.writestr("b.txt", good)
    cases["zip members"] = (p, {}, "holds 2 files .*; choose one with --member NAME")
    p = tmp_path / "bin.txt"
    p.write_bytes(bytes(range(256)) * 4)
    cases["binary as text"] = (p, {}, "bin.txt: not a text file, though its suffix '.txt' says text")
    p = tmp_path / "binzip.zip"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("a.bin", bytes(range(256)))
    cases["binary zip member"] = (p, {}, "binzip.zip:a.bin: not a text file")
    p = tmp_path / "obj.npy"
    np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    cases["pickle"] = (p, {}, r"obj.npy: not a readable .npy file \(it holds Python objects \(a pickle\), which gearjax "
                       "does not load")
    p = tmp_path / "huge.npy"
    np.save(p, np.full((50, 2), 1e300))
    cases["huge"] = (p, {}, r"huge.npy: channel 0 \('ch0'\) holds samples up to 1e\+300 .* too large to square")
    cases["tach as signal"] = (tmp_path / "nofs.txt", {"tach_channel": 2, "ppr": 1, "channels": [2]},
                               "channel 'ch2' is the tachometer channel")
    p = tmp_path / "nofs.txt"
    p.write_text(good)
    cases["no fs"] = (p, {"fs": None}, "no sample rate: pass fs=")
    cases["bad fs"] = (p, {"fs": -5.0}, "sample rate fs = -5.0 Hz is not allowed")
    cases["channel range"] = (p, {"channels": [5]}, "channel index 5 is out of range: the file has 3 columns")
    cases["channel name"] = (p, {"channels": ["acc"]}, "no channel named 'acc'")
    cases["names count"] = (p, {"names": ["a", "b"]}, "3 columns but 2 channel names")
    cases["tach without ppr"] = (p, {"tach_channel": 2}, "given without ppr")
    cases["bad ppr"] = (p, {"tach_channel": 2, "ppr": 2.5}, "ppr = 2.5 is not allowed")
    cases["missing"] = (tmp_path / "nope.csv", {}, "nope.csv: file not found")
    p = tmp_path / "side.txt"
    p.write_text(good)
    (tmp_path / "side.txt.toml").write_text("fs = 10\n")
    cases["sidecar key"] = (p, {}, r"unknown keys \['fs'\]")
    return cases


@pytest.mark.parametrize("case", ["short_row", "non_numeric", "nan", "inf", "empty", "format", "zip members", "no fs",
                                  "bad fs", "channel range", "channel name", "names count", "tach without ppr", "bad ppr",
                                  "missing", "sidecar key", "binary as text", "binary zip member", "pickle",
                                  "tach as signal", "huge"])
def test_bad_input_raises_a_named_error(tmp_path, case):
    path, kw, match = bad_files(tmp_path)[case]
    kw = {"fs": 1000.0} | kw
    with pytest.raises(RecordingError, match=match) as e:
        gj.load_recording(path, **kw)
    assert str(path) in str(e.value) or path.name in str(e.value)


def test_tachometer_with_too_few_pulses(tmp_path, table):
    p = tmp_path / "few.npy"
    np.save(p, table[:150])  # 0.75 rev, starting high: rising edges at samples 50 and 100 only
    rec = gj.load_recording(p, fs=FS, tach_channel=2, ppr=4)
    with pytest.raises(RecordingError, match=r"few.npy: tachometer: found 2 pulses .* at least 9"):
        rec.shaft_speed()
    rec = gj.load_recording(p, fs=FS)
    with pytest.raises(RecordingError, match="no tachometer channel"):
        rec.shaft_angle()


# ------------------------------------------------------------------ gearjax spectrum

def gear_record(tmp_path, fs=20_000.0, f_shaft=24.0, seconds=4.0):
    """A synthetic 'gearbox': 20-tooth mesh on a drifting shaft, modulated once per turn, with a 1-ppr tachometer."""
    t = np.arange(int(seconds * fs)) / fs
    theta = 2 * np.pi * f_shaft * (t + 0.01 * t**2 / seconds)
    x = (1 + 0.2 * np.cos(theta)) * np.cos(20 * theta) + 0.3 * np.cos(40 * theta + 1)
    x = x + np.random.default_rng(5).normal(0, 0.5, t.size)
    tach = (np.mod(theta / (2 * np.pi), 1.0) < 0.5) * 5.0
    p = tmp_path / "gear.csv"
    write_text(p, np.stack([x, tach], 1), sep=",", header=["acc", "tach"])
    return p


def test_spectrum_cli_reads_a_recording_in_the_simulate_layout(tmp_path, capsys):
    p = gear_record(tmp_path)
    png = tmp_path / "spec.png"
    main(["spectrum", str(p), "--fs", "20000", "--channel", "acc", "--tach-channel", "tach", "--ppr", "1",
          "--teeth", "20", "--harmonics", "2", "--json", "--plot", str(png)])
    rep = json.loads(capsys.readouterr().out)
    assert set(rep) == {"operating_point", "mesh_frequency_hz", "shaft_frequency_hz", "sideband_shaft_hz", "harmonics", "sidebands",
                        "unresolved_harmonics", "noise_floor", "units"}
    assert rep["unresolved_harmonics"] == {}
    assert rep["harmonics"]["stage1"]["1"] == pytest.approx(1.0, rel=0.02)
    assert rep["harmonics"]["stage1"]["2"] == pytest.approx(0.3, rel=0.02)
    assert rep["sidebands"]["stage1"]["1"]["lower"] == pytest.approx(0.1, rel=0.05)
    assert rep["sidebands"]["stage1"]["1"]["upper"] == pytest.approx(0.1, rel=0.05)
    assert rep["noise_floor"]["harmonics"]["stage1"]["1"] < 0.05
    assert rep["shaft_frequency_hz"][0] == pytest.approx(24.24, rel=1e-3)  # mean speed of the 2 % ramp
    assert png.stat().st_size > 10_000


def test_spectrum_cli_errors(tmp_path, capsys):
    p = gear_record(tmp_path, seconds=1.0)
    with pytest.raises(SystemExit, match="fs = 2000 Hz cannot resolve the requested lines"):
        main(["spectrum", str(p), "--fs", "2000", "--channel", "0", "--shaft-hz", "24", "--teeth", "20"])
    with pytest.raises(SystemExit, match="no tachometer channel, so the shaft speed is unknown"):
        main(["spectrum", str(p), "--fs", "20000", "--channel", "0", "--teeth", "20"])
    with pytest.raises(SystemExit, match="--order-ratio needs one value per --teeth value"):
        main(["spectrum", str(p), "--fs", "20000", "--teeth", "20", "24", "--shaft-hz", "24"])
    with pytest.raises(SystemExit, match="missing.csv: file not found"):
        main(["spectrum", str(tmp_path / "missing.csv"), "--fs", "20000", "--teeth", "20", "--shaft-hz", "24"])
    # options the analysis would not use, and the tachometer as the signal: errors, not ignored
    tach = ["--fs", "20000", "--tach-channel", "tach", "--ppr", "1", "--teeth", "20"]
    for extra, msg in [(["--channel", "acc", "--shaft-hz", "24"], "shaft_hz .--shaft-hz. = 24.0 Hz is given beside a "
                        "tachometer"),
                       (["--channel", "acc", "--segment-s", "0.5"], "segment_s .--segment-s. is for a recording without"),
                       (["--channel", "tach"], "channel 'tach' is the tachometer channel; choose a signal channel")]:
        with pytest.raises(SystemExit, match=msg):
            main(["spectrum", str(p), *tach, *extra])
    # a zip of several recordings: --member picks one
    z2 = tmp_path / "two.zip"
    with zipfile.ZipFile(z2, "w") as z:
        z.write(p, "a.csv")
        z.write(p, "b.csv")
    with pytest.raises(SystemExit, match="holds 2 files .*choose one with --member NAME"):
        main(["spectrum", str(z2), *tach, "--channel", "acc"])
    main(["spectrum", str(z2), *tach, "--channel", "acc", "--member", "b.csv", "--json"])
    assert json.loads(capsys.readouterr().out)["harmonics"]["stage1"]["1"] > 0
    notach = ["spectrum", str(p), "--fs", "20000", "--channel", "0", "--shaft-hz", "24", "--teeth", "20"]
    with pytest.raises(SystemExit, match="revs_per_segment .--revs-per-segment. needs a tachometer"):
        main([*notach, "--revs-per-segment", "4"])
    with pytest.raises(SystemExit, match=r"segment_s .--segment-s. = 5.0 s is not allowed: it must be > 0 and at most "
                       r"the record's length, 1 s"):
        main([*notach, "--segment-s", "5"])
    # too short for the floor beside the lines: said in the option's terms, not nperseg's
    for seg in ("0.0002", "0.1"):
        with pytest.raises(SystemExit, match=rf"segment_s .--segment-s. = {seg} s is too short: .* at least about "
                           r"8/f_r = 0.333 s at the slowest sideband shaft \(24 Hz\)"):
            main([*notach, "--segment-s", seg])


# ------------------------------------------------------------------ real recordings

needs_phm = pytest.mark.skipif(not PHM.is_dir(), reason=f"PHM09 recordings not found at {PHM} (they live in ../shared, "
                               "beside the repository, and are never copied into it)")


@needs_phm
@pytest.mark.parametrize("name", sorted(PHM_FILES))
def test_phm09_speed_and_mesh_lines_stand_above_the_floor(name):
    rec = gj.load_recording(PHM / name, fs=PHM_FS, names=["acc_input", "acc_output", "tach"], tach_channel="tach",
                            ppr=10)
    assert rec.n_samples == 266_656 and rec.names == ("acc_input", "acc_output")
    f0 = rec.shaft_speed()
    assert f0 == pytest.approx(PHM_FILES[name], rel=0.01)  # nominal 30/40/50 Hz; measured 29.93-49.89
    angle, a, b = rec.shaft_angle()
    x = rec.channel("acc_output")[a:b]
    # stage 1: 16T pinion on the input shaft, order 16; stage 2: 24T pinion on the idler (16/48), order 8
    ml = gj.order_lines(x, angle, [16.0, 8.0], [1.0, 16 / 48], harmonics=(1,))
    snr = np.asarray(ml.harmonics[:, 0] / ml.harmonic_floor[:, 0])
    assert np.all(snr > 6.0), snr  # measured 9.7-52 (20-34 dB) over the four files
    # a control order where no gear meshes reads at the floor
    ctrl = gj.order_lines(x, angle, [16.5], [1.0], harmonics=(1,))
    assert float(ctrl.harmonics[0, 0] / ctrl.harmonic_floor[0, 0]) < 3.0


@needs_phm
def test_phm09_through_the_cli(capsys):
    name = "helical_1_40hz_High_1.zip"
    main(["spectrum", str(PHM / name), "--fs", str(PHM_FS), "--channel", "1", "--tach-channel", "2", "--ppr", "10",
          "--teeth", "16", "24", "--order-ratio", "1", "16/48", "--json"])
    rep = json.loads(capsys.readouterr().out)
    fm1, fm2 = rep["mesh_frequency_hz"]
    assert fm1 == pytest.approx(16 * 39.92, rel=1e-3) and fm2 == pytest.approx(fm1 / 2)
    for st in ("stage1", "stage2"):
        assert rep["harmonics"][st]["1"] > 6 * rep["noise_floor"]["harmonics"][st]["1"]
