"""Measured recordings: `Recording` and `load_recording`.

Formats (chosen by the file's suffix):

- text: `.csv`, `.txt`, `.dat`, `.tsv`, `.asc` (comma-, tab- or whitespace-separated;
  an optional first row of column names; `#` comments), also as the one member (or the
  named `member`) of a `.zip`;
- NumPy: `.npy` (a 1-D or 2-D array), `.npz` (one 2-D array, or one 1-D array per
  channel, named by key);
- MATLAB: `.mat` v4-v7 through `scipy.io.loadmat`, v7.3 (HDF5) through `h5py`
  (optional dependencies: `pip install gearjax[io]`); a 2-D variable or one 1-D variable
  per channel, as for `.npz`.

Channels are the columns of the file (samples along rows); a 2-D array with more columns
than rows is read transposed. Sample rate, channel names and units, which channel is a
tachometer and its pulses per revolution come from the arguments of `load_recording` or
from a sidecar TOML file next to the data, `<file>.toml` (e.g. `run1.zip.toml`):

    fs_hz = 66666.67
    channels = ["acc_input", "acc_output", "tach"]   # names of the file's columns
    units = ["V", "V", "V"]
    tach_channel = "tach"                            # or its index
    ppr = 10
    [metadata]
    load = "high"

Arguments override the sidecar. A scalar variable `fs` (or `Fs`, `fs_hz`,
`sample_rate`) inside a .npz or .mat file is used when neither gives the sample rate.
Every problem raises `RecordingError` naming the file.
"""

from __future__ import annotations

import dataclasses
import io
import math
import tomllib
import zipfile
from pathlib import Path

import numpy as np

TEXT_SUFFIXES = (".csv", ".txt", ".dat", ".tsv", ".asc")
FS_KEYS = ("fs", "Fs", "FS", "fs_hz", "sample_rate", "sampling_rate")
SIDECAR_KEYS = {"fs_hz", "channels", "units", "tach_channel", "ppr", "member", "variable", "metadata"}


class RecordingError(ValueError):
    """A recording could not be loaded or used; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True)
class Recording:
    """A measured multichannel record.

    `data` (n_channels, n_samples) float64 signal channels; `fs` sample rate (Hz);
    `names`, `units` one per channel; `tach` (n_samples,) the tachometer channel or
    None, with `ppr` its pulses per revolution; `source` the file; `metadata` free-form.
    """

    data: np.ndarray
    fs: float
    names: tuple
    units: tuple
    tach: np.ndarray | None = None
    ppr: int | None = None
    source: str = ""
    metadata: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        d = np.asarray(self.data, dtype=float)
        if d.ndim == 1:
            d = d[None, :]
        object.__setattr__(self, "data", d)
        where = self.source or "recording"
        if d.ndim != 2 or d.shape[1] < 2:
            raise RecordingError(f"{where}: data must be (n_channels, n_samples) with >= 2 samples, got {d.shape}")
        if not (isinstance(self.fs, (int, float, np.floating, np.integer)) and math.isfinite(self.fs) and self.fs > 0):
            raise RecordingError(f"{where}: sample rate fs = {self.fs!r} Hz is not allowed: it must be a finite number > 0")
        object.__setattr__(self, "fs", float(self.fs))
        if len(self.names) != d.shape[0] or len(self.units) != d.shape[0]:
            raise RecordingError(f"{where}: {d.shape[0]} channels but {len(self.names)} names and {len(self.units)} units")
        _check_finite(d, self.names, where)
        if self.tach is not None:
            t = np.asarray(self.tach, dtype=float)
            if t.shape != (d.shape[1],):
                raise RecordingError(f"{where}: tachometer has shape {t.shape}, expected ({d.shape[1]},)")
            _check_finite(t[None], ("tachometer",), where)
            if not isinstance(self.ppr, (int, np.integer)) or self.ppr < 1:
                raise RecordingError(f"{where}: a tachometer channel needs ppr (pulses per revolution, an integer >= 1); "
                                     f"got ppr = {self.ppr!r}")
            object.__setattr__(self, "tach", t)

    @property
    def n_samples(self) -> int:
        return self.data.shape[1]

    @property
    def duration(self) -> float:
        """Record length (s)."""
        return self.n_samples / self.fs

    def channel(self, key) -> np.ndarray:
        """One signal channel by index or name."""
        return self.data[_channel_index(key, self.names, self.source or "recording")]

    def pulse_times(self, threshold: float | None = None) -> np.ndarray:
        """Rising-edge times (s) of the tachometer (`gearjax.signal.synchronous.tach_pulses`)."""
        from ..signal.synchronous import tach_pulses

        if self.tach is None:
            raise RecordingError(f"{self.source or 'recording'}: no tachometer channel; give tach_channel and ppr "
                                 "when loading, or pass the shaft speed instead")
        try:
            return tach_pulses(self.tach, self.fs, self.ppr, threshold, name=f"{self.source or 'recording'}: tachometer")
        except ValueError as e:
            raise RecordingError(str(e)) from None

    def shaft_speed(self, threshold: float | None = None) -> float:
        """Mean rotation frequency (Hz) of the tachometer shaft over the record."""
        t = self.pulse_times(threshold)
        return (len(t) - 1) / self.ppr / (t[-1] - t[0])

    def shaft_angle(self, ratio: float = 1.0, threshold: float | None = None):
        """Angle (rad) of a shaft turning at `ratio` times the tachometer shaft's speed,
        at the samples between the first and last tachometer pulse.
        **Returns:** `(angle, start, stop)`, angle for samples `start <= i < stop`."""
        from ..signal.synchronous import angle_from_pulses

        if not (math.isfinite(ratio) and ratio > 0):
            raise RecordingError(f"ratio = {ratio!r} is not allowed: the speed ratio must be a finite number > 0")
        angle, start, stop = angle_from_pulses(self.pulse_times(threshold), self.ppr, self.fs, self.n_samples)
        return angle * ratio, start, stop


def _check_finite(d, names, where):
    bad = ~np.isfinite(d)
    if bad.any():
        c, i = np.argwhere(bad)[0]
        raise RecordingError(f"{where}: channel {c} ({names[c]!r}) has {int(bad[c].sum())} NaN or inf samples, the first "
                             f"at sample {i} (row {i + 1}); remove or repair them before analysis")
    big = np.abs(d) > MAX_SAMPLE
    if big.any():  # the spectra sum squared samples: beyond this float64 overflows to inf
        c, i = np.argwhere(big)[0]
        raise RecordingError(f"{where}: channel {c} ({names[c]!r}) holds samples up to {float(np.abs(d[c]).max()):.3g} "
                             f"(the first at row {i + 1}), beyond {MAX_SAMPLE:g}, too large to square and sum in float64; "
                             "rescale the data (e.g. to m/s^2 or g)")


# largest sample magnitude: N squared samples with N up to 1e8 stay below float64's 1.8e308
MAX_SAMPLE = 1e100


def _channel_index(key, names, where) -> int:
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        if -len(names) <= key < len(names):
            return int(key) % len(names)
        raise RecordingError(f"{where}: channel index {key} is out of range: the file has {len(names)} columns "
                             f"(0 to {len(names) - 1}): {list(names)}")
    if isinstance(key, str):
        if key in names:
            return names.index(key)
        if key.lstrip("-").isdigit():
            return _channel_index(int(key), names, where)
        raise RecordingError(f"{where}: no channel named {key!r}; channels: {list(names)}")
    raise RecordingError(f"{where}: channel {key!r} must be an index (int) or a name (str)")


# ---------------------------------------------------------------------------- readers


def _read_text(text: str, where: str):
    """(columns (n, c), names or None) from delimited text; errors name the row."""
    lines = text.splitlines()
    body = [(k, ln) for k, ln in enumerate(lines, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise RecordingError(f"{where}: no data rows")
    first = body[0][1]
    delim = "," if "," in first else ("\t" if "\t" in first else None)

    def split(ln):
        return [p.strip() for p in ln.split(delim)] if delim else ln.split()

    names = None
    try:
        [float(p) for p in split(first)]
    except ValueError:
        names = tuple(p.strip().strip('"') for p in split(first))
        body = body[1:]
        if not body:
            raise RecordingError(f"{where}: a header row but no data rows") from None
    ncol = len(names) if names else len(split(body[0][1]))
    try:
        arr = np.loadtxt(io.StringIO("\n".join(ln for _, ln in body)), delimiter=delim, ndmin=2)
    except ValueError:
        arr = None
    if arr is None or arr.shape[1] != ncol:
        for k, ln in body:  # find the offending row and say what is wrong with it
            parts = split(ln)
            if len(parts) != ncol:
                raise RecordingError(f"{where}: line {k} has {len(parts)} columns, expected {ncol} "
                                     f"(as in the first data row): {ln.strip()[:80]!r}") from None
            try:
                [float(p) for p in parts]
            except ValueError:
                raise RecordingError(f"{where}: line {k} is not numeric: {ln.strip()[:80]!r}") from None
        raise RecordingError(f"{where}: could not be read as a table of numbers")
    return arr, names


def _orient(a, where):
    """Samples along axis 0: a 2-D array with more columns than rows is transposed."""
    a = np.asarray(a)
    if not np.issubdtype(a.dtype, np.number):
        raise RecordingError(f"{where}: array of dtype {a.dtype} is not numeric")
    a = a.astype(float)
    if a.ndim == 1:
        return a[:, None]
    if a.ndim != 2:
        raise RecordingError(f"{where}: expected a 1-D or 2-D array, got shape {a.shape}")
    return a.T if a.shape[1] > a.shape[0] else a


def _from_mapping(items: dict, variable, where):
    """(columns, names, fs or None) from named arrays (.npz or .mat variables)."""
    fs = None
    for k in FS_KEYS:
        if k in items and np.size(items[k]) == 1:
            fs = float(np.asarray(items[k]).ravel()[0])
            break
    arrays = {k: v for k, v in items.items() if not k.startswith("__") and k not in FS_KEYS
              and isinstance(v, np.ndarray) and v.size > 1 and np.issubdtype(v.dtype, np.number)}
    if variable is not None:
        if variable not in arrays:
            raise RecordingError(f"{where}: no numeric variable {variable!r}; variables: {sorted(arrays)}")
        return _orient(arrays[variable], f"{where}:{variable}"), None, fs
    if not arrays:
        raise RecordingError(f"{where}: no numeric array variables found")
    two_d = {k: v for k, v in arrays.items() if v.ndim == 2 and min(v.shape) > 1}
    if len(two_d) == 1 and len(arrays) == 1:
        return _orient(next(iter(two_d.values())), where), None, fs
    if two_d:
        raise RecordingError(f"{where}: several array variables {sorted(arrays)}; choose one with variable=")
    cols = {k: np.asarray(v, dtype=float).ravel() for k, v in arrays.items()}
    n = {len(v) for v in cols.values()}
    if len(n) != 1:
        raise RecordingError(f"{where}: channel variables have different lengths "
                             f"{ {k: len(v) for k, v in cols.items()} }; they must match")
    return np.stack(list(cols.values()), axis=1), tuple(cols), fs


def _read_mat(path: Path, variable, where):
    try:
        import h5py
    except ImportError:
        h5py = None
    if h5py is not None and h5py.is_hdf5(path):
        with h5py.File(path, "r") as f:  # MATLAB v7.3 stores arrays transposed
            items = {k: np.asarray(f[k]).T for k in f.keys() if isinstance(f[k], h5py.Dataset)}
        return _from_mapping(items, variable, where)
    try:
        import scipy.io
    except ImportError:
        raise RecordingError(f"{where}: reading .mat files needs scipy (pip install gearjax[io])") from None
    try:
        items = scipy.io.loadmat(path, squeeze_me=True)
    except NotImplementedError:
        raise RecordingError(f"{where}: a MATLAB v7.3 file needs h5py (pip install gearjax[io])") from None
    except Exception as e:  # scipy raises several types for a corrupt file
        raise RecordingError(f"{where}: not a readable MATLAB file ({e})") from None
    return _from_mapping(items, variable, where)


def _read_any(path: Path, member, variable):
    where = str(path)
    suf = path.suffix.lower()
    if suf in TEXT_SUFFIXES:
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            raise RecordingError(f"{where}: not a text file, though its suffix {suf!r} says text; give a binary "
                                 "recording the suffix of its format (.npy, .npz, .mat)") from None
        a, names = _read_text(text, where)
        return a, names, None
    if suf == ".zip":
        try:
            z = zipfile.ZipFile(path)
        except zipfile.BadZipFile:
            raise RecordingError(f"{where}: not a valid zip archive") from None
        with z:
            files = [n for n in z.namelist() if not n.endswith("/")]
            if member is None:
                if len(files) != 1:
                    raise RecordingError(f"{where}: the archive holds {len(files)} files {files}; choose one with "
                                         "--member NAME (Python: member=, or member = \"NAME\" in the sidecar FILE.toml)")
                member = files[0]
            if member not in files:
                raise RecordingError(f"{where}: no member {member!r}; members: {files}")
            try:
                text = z.read(member).decode("utf-8", errors="strict")
            except UnicodeDecodeError:
                raise RecordingError(f"{where}:{member}: not a text file (a zip member must be delimited text)") from None
            a, names = _read_text(text, f"{where}:{member}")
        return a, names, None
    if suf == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except (ValueError, EOFError, OSError) as e:
            raise RecordingError(f"{where}: not a readable .npy file ({_why_not_numpy(e)})") from None
        return _orient(a, where), None, None
    if suf == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                items = {k: z[k] for k in z.files}
        except (ValueError, EOFError, OSError, zipfile.BadZipFile) as e:
            raise RecordingError(f"{where}: not a readable .npz file ({_why_not_numpy(e)})") from None
        return _from_mapping(items, variable, where)
    if suf == ".mat":
        return _read_mat(path, variable, where)
    raise RecordingError(f"{where}: unknown format {suf!r}; supported: {TEXT_SUFFIXES + ('.zip', '.npy', '.npz', '.mat')}")


def _why_not_numpy(e) -> str:
    """NumPy's reason, without its advice to load pickles (code from the file would run)."""
    if "allow_pickle" in str(e):
        return "it holds Python objects (a pickle), which gearjax does not load: save a numeric array"
    return str(e)


def _sidecar(path: Path, sidecar):
    p = Path(sidecar) if sidecar is not None else path.with_name(path.name + ".toml")
    if not p.exists():
        if sidecar is not None:
            raise RecordingError(f"{p}: sidecar file not found")
        return {}
    try:
        d = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise RecordingError(f"{p}: not valid TOML ({e})") from None
    unknown = set(d) - SIDECAR_KEYS
    if unknown:
        raise RecordingError(f"{p}: unknown keys {sorted(unknown)}; allowed: {sorted(SIDECAR_KEYS)}")
    return d


def load_recording(path, *, fs: float | None = None, channels=None, names=None, units=None, tach_channel=None,
                   ppr: int | None = None, member: str | None = None, variable: str | None = None,
                   sidecar=None, metadata: dict | None = None) -> Recording:
    """Load a measured recording (formats and sidecar file: module docstring).

    **Arguments:** `path`; `fs` sample rate (Hz); `channels` the signal channels to keep
    (indices or names; default every column except the tachometer); `names`, `units`
    for the file's columns (default `ch0, ch1, ...` or the header row, and "V");
    `tach_channel` the tachometer column (index or name) and `ppr` its pulses per
    revolution; `member` the file inside a .zip; `variable` the array in a .npz/.mat;
    `sidecar` a TOML file (default `<path>.toml` if present); `metadata` extra entries.

    Raises `RecordingError` for a missing file, an unknown format, rows with the wrong
    number of columns or non-numeric entries (naming the line), NaN or inf samples
    (naming the channel and sample), a missing or invalid sample rate, an unknown
    channel, or a tachometer without `ppr`.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: file not found")
    if path.is_dir():
        raise RecordingError(f"{path}: is a directory, expected a recording file")
    side = _sidecar(path, sidecar)
    member = member if member is not None else side.get("member")
    variable = variable if variable is not None else side.get("variable")
    cols, file_names, file_fs = _read_any(path, member, variable)
    where = str(path)
    if cols.shape[0] < 2:
        raise RecordingError(f"{where}: only {cols.shape[0]} sample(s); a recording needs at least 2")
    n_col = cols.shape[1]
    names = names if names is not None else side.get("channels", file_names)
    names = tuple(str(s) for s in names) if names is not None else tuple(f"ch{i}" for i in range(n_col))
    if len(names) != n_col:
        raise RecordingError(f"{where}: the file has {n_col} columns but {len(names)} channel names were given "
                             f"{list(names)}; give one name per column")
    units = units if units is not None else side.get("units", "V")
    units = (units,) * n_col if isinstance(units, str) else tuple(units)
    if len(units) != n_col:
        raise RecordingError(f"{where}: the file has {n_col} columns but {len(units)} units were given")
    fs = fs if fs is not None else side.get("fs_hz", file_fs)
    if fs is None:
        raise RecordingError(f"{where}: no sample rate: pass fs= (Hz) or put fs_hz in the sidecar {path.name}.toml")
    try:
        fs = float(fs)
    except (TypeError, ValueError):
        raise RecordingError(f"{where}: sample rate fs = {fs!r} is not a number") from None
    if not (math.isfinite(fs) and fs > 0):
        raise RecordingError(f"{where}: sample rate fs = {fs!r} Hz is not allowed: it must be a finite number > 0")
    tach_channel = tach_channel if tach_channel is not None else side.get("tach_channel")
    ppr = ppr if ppr is not None else side.get("ppr")
    if ppr is not None and not (isinstance(ppr, (int, float, np.integer, np.floating)) and float(ppr).is_integer()
                                and ppr >= 1):
        raise RecordingError(f"{where}: ppr = {ppr!r} is not allowed: pulses per revolution must be an integer >= 1")
    tach = None
    t_idx = None
    if tach_channel is not None:
        t_idx = _channel_index(tach_channel, names, where)
        if ppr is None:
            raise RecordingError(f"{where}: tachometer channel {names[t_idx]!r} given without ppr (pulses per revolution)")
        tach = cols[:, t_idx]
    if channels is None:
        keep = [i for i in range(n_col) if i != t_idx]
    else:
        keep = [_channel_index(c, names, where) for c in ([channels] if isinstance(channels, (int, str)) else channels)]
        if t_idx is not None and t_idx in keep:
            raise RecordingError(f"{where}: channel {names[t_idx]!r} is the tachometer channel; choose a signal channel "
                                 "(the tachometer's pulses are not vibration)")
    if not keep:
        raise RecordingError(f"{where}: no signal channels left (the only column is the tachometer)")
    meta = dict(side.get("metadata", {}))
    meta.update(metadata or {})
    return Recording(data=cols[:, keep].T.copy(), fs=fs, names=tuple(names[i] for i in keep),
                     units=tuple(units[i] for i in keep), tach=tach, ppr=None if ppr is None else int(ppr),
                     source=where, metadata=meta)


def spectrum_analysis(rec, channel, teeth, order_ratio, harmonics: int = 3, shaft_hz=None, revs_per_segment=None,
                      segment_s=None):
    """Mesh lines of one channel of a `Recording`: in the angle domain when it has a
    tachometer (speed drift does not smear the lines), else in the time domain at
    `shaft_hz`. **Returns:** `(MeshLines, mesh_hz, shaft_hz (per stage pinion shaft),
    (f, amplitude) spectrum for plotting, domain)`."""
    from ..signal.spectrum import mesh_line_amplitudes, welch_spectrum
    from ..signal.synchronous import order_lines, order_spectrum

    teeth = np.asarray(teeth, dtype=float)
    ratio = np.asarray(order_ratio, dtype=float)
    x = rec.channel(channel)
    hs = tuple(range(1, harmonics + 1))
    # an option the chosen analysis does not use is an error, not silently dropped
    if rec.tach is not None and shaft_hz is not None:
        raise ValueError(f"{rec.source}: shaft_hz (--shaft-hz) = {shaft_hz} Hz is given beside a tachometer, which "
                         "measures the speed; give one of them")
    if rec.tach is not None and segment_s is not None:
        raise ValueError(f"{rec.source}: segment_s (--segment-s) is for a recording without a tachometer; with one, "
                         "give revs_per_segment (--revs-per-segment)")
    if rec.tach is None and revs_per_segment is not None:
        raise ValueError(f"{rec.source}: revs_per_segment (--revs-per-segment) needs a tachometer; without one, give "
                         "segment_s (--segment-s)")
    if segment_s is not None and not (math.isfinite(segment_s) and 0 < segment_s * rec.fs <= x.shape[-1]):
        raise ValueError(f"{rec.source}: segment_s (--segment-s) = {segment_s} s is not allowed: it must be > 0 and at "
                         f"most the record's length, {x.shape[-1] / rec.fs:.4g} s")
    if rec.tach is not None:
        f0 = rec.shaft_speed()
        angle, a, b = rec.shaft_angle()
        lines = order_lines(x[a:b], angle, teeth * ratio, ratio, hs, (1,), revs_per_segment=revs_per_segment)
        o, amp = order_spectrum(x[a:b], angle, revs_per_segment=revs_per_segment)
        f_plot = np.asarray(o) * f0
        lines = lines._replace(harmonic_frequency=np.asarray(lines.harmonic_frequency) * f0,  # NumPy: no eager program
                               sideband_frequency=np.asarray(lines.sideband_frequency) * f0)
        domain = "angle"
    else:
        if shaft_hz is None:
            raise ValueError(f"{rec.source}: no tachometer channel, so the shaft speed is unknown: "
                             "give --tach-channel and --ppr, or --shaft-hz")
        f0 = float(shaft_hz)
        nper = None if segment_s is None else int(round(segment_s * rec.fs))
        try:
            lines = mesh_line_amplitudes(x, rec.fs, teeth * ratio * f0, ratio * f0, hs, (1,), nperseg=nper)
        except ValueError as e:
            if segment_s is None or "nperseg" not in str(e):
                raise
            # the segment is too short for the noise floor (a few bins within f_r/2 of each line)
            # or for a spectrum at all: say so in the option's own terms
            need = 8.0 / float(np.min(ratio * f0))  # floor bins 3 bins to f_r/2 off the line: the
            # threshold lies between 7.2/f_r and 8.4/f_r (measured at f_r = 10 and 24 Hz)
            raise ValueError(f"{rec.source}: segment_s (--segment-s) = {segment_s} s is too short: the noise floor "
                             f"beside each line needs frequency bins finer than about f_r/8, i.e. segments of at "
                             f"least about 8/f_r = {need:.3g} s at the slowest sideband shaft ({float(np.min(ratio * f0)):.4g} Hz); "
                             "or leave segment_s out to analyse the whole record") from None
        f_plot, amp = welch_spectrum(x, rec.fs, nperseg=nper)
        domain = "time"
    return lines, teeth * ratio * f0, ratio * f0, (np.asarray(f_plot), np.asarray(amp)), domain
