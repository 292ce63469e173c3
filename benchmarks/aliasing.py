"""How the sample rate of the sensor signal folds the model's high mesh harmonics onto the
band of the 1x-3x lines.

The sensor signal of `gj.simulate` is the simulated acceleration sampled point by point
at `fs` (no anti-aliasing filter). One run of the embedded thesis gearbox (reference
speed and load, `init="loaded"`, 1.6 s) is sampled at 200 kHz, the 5 us step's own
rate; the script then

- finds the largest spectral content above 25 kHz, and the 34th harmonic of f_m1, from
  the 200 kHz samples over 1.6 s (Hann window, amplitude-correct);
- reads the 1x-3x lines of both stages (`gj.mesh_line_amplitudes`) from every 4th, 5th,
  2nd and every sample (50, 40, 100 and 200 kHz) and from the 200 kHz samples low-passed
  and decimated to 50 kHz (`scipy.signal.decimate`, FIR, zero phase; and `gj.decimate`,
  the library's Kaiser-window FIR), in windows of 0.1
  and 0.2 s starting at 0.05-0.4 s, against a 1 s window after 0.6 s at the same rate:
  the largest relative deviation of each line over the windows. Lines free of folded
  content keep their amplitude from window to window;
- runs the same 1.6 s again at 50 kHz with `sensor_filter="sinc2"` (the triangular mean
  of the acceleration, flattened: `gj.simulate`) and reads it the same way;
- against a converged reference (0.05 s + 0.1 s at dt = 1.25 us sampled at 800 kHz, where
  nothing of note folds), the relative error of the six lines of the same 0.05 s + 0.1 s
  read at 50 kHz by point sampling, by `gj.decimate` from 200 kHz and by
  `sensor_filter="sinc2"` (dt = 5 us and 1.25 us), and at 200 kHz by point sampling.

    python benchmarks/aliasing.py [--quick] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import gearjax as gj

FS = 200_000.0
STARTS = (0.05, 0.1, 0.2, 0.3, 0.4)
LENGTHS = (0.1, 0.2)
LINE_NAMES = ("S1 1x", "S1 2x", "S1 3x", "S2 1x", "S2 2x", "S2 3x")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: a 0.5 s run, two windows")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    total, starts, lengths, ref_window = (0.5, (0.05, 0.1), (0.1,), (0.2, 0.3)) if a.quick else (
        1.6, STARTS, LENGTHS, (0.6, 1.0))
    from scipy import signal as ss

    gb, op = gj.load_gearbox()
    r = gj.simulate(gb, op, duration=total, settle=0.0, fs=FS, sensor_filter="none")
    x200, t200 = np.asarray(r.sensor), np.asarray(r.t)
    fm = np.asarray(r.mesh_frequency)
    fr = jnp.stack([r.shaft_frequency[0], r.shaft_frequency[1]])

    n = len(x200)
    amp = np.abs(np.fft.rfft(x200 * np.hanning(n))) * 4.0 / n  # Hann: coherent gain 1/2
    f = np.fft.rfftfreq(n, 1.0 / FS)
    hi = f > 25e3
    k_hi = int(np.argmax(amp[hi]))
    near34 = np.abs(f - 34 * fm[0]) < 2.0
    content = {"largest_above_25khz_hz": float(f[hi][k_hi]), "largest_above_25khz_m_s2": float(amp[hi][k_hi]),
               "h34_fm1_hz": float(34 * fm[0]), "h34_fm1_m_s2": float(amp[near34].max()),
               "h34_fm1_folded_at_50khz_hz": float(abs(50e3 - 34 * fm[0]))}
    print(f"largest content above 25 kHz: {content['largest_above_25khz_m_s2']:.3g} m/s^2 at "
          f"{content['largest_above_25khz_hz']:.0f} Hz; 34x f_m1 ({content['h34_fm1_hz']:.0f} Hz): "
          f"{content['h34_fm1_m_s2']:.3g} m/s^2, at 50 kHz folded onto {content['h34_fm1_folded_at_50khz_hz']:.1f} Hz")

    cases = {"50 kHz": (x200[::4], t200[::4], 50e3), "40 kHz": (x200[::5], t200[::5], 40e3),
             "100 kHz": (x200[::2], t200[::2], 100e3), "200 kHz": (x200, t200, FS),
             "50 kHz, FIR-decimated from 200 kHz": (ss.decimate(x200, 4, ftype="fir", zero_phase=True),
                                                    t200[::4], 50e3),
             "50 kHz, gj.decimate from 200 kHz": (np.asarray(gj.decimate(x200, FS, 4)[0]), t200[::4], 50e3)}
    out = {"content": content, "line_names": LINE_NAMES, "starts_s": starts, "lengths_s": lengths,
           "reference_window_s": ref_window, "cases": {}}
    for name, (x, t, fs) in cases.items():
        def lines(start, length, x=x, t=t, fs=fs):
            keep = (t >= start - 1e-9) & (t < start + length - 1e-9)
            return np.asarray(gj.mesh_line_amplitudes(jnp.asarray(x[keep]), fs, r.mesh_frequency, fr,
                                                      floor=False).harmonics).ravel()

        ref = lines(*ref_window)
        dev = np.max([np.abs(lines(s, d) / ref - 1.0) for s in starts for d in lengths], axis=0)
        out["cases"][name] = {"fs": fs, "lines_1s": ref.tolist(), "max_window_deviation": dev.tolist()}
        print(f"{name:36s} 1 s lines {np.array2string(ref, precision=4)}  largest window deviation "
              f"{np.array2string(dev, precision=2)}")
    # the sinc2 sensor: the same run at 50 kHz (it reads 5 samples before the record)
    rs = gj.simulate(gb, op, duration=total - 1e-4, settle=1e-4, sensor_filter="sinc2")
    xs, ts_ = np.asarray(rs.sensor), np.asarray(rs.t)

    def lines_s(start, length):
        keep = (ts_ >= start - 1e-9) & (ts_ < start + length - 1e-9)
        return np.asarray(gj.mesh_line_amplitudes(jnp.asarray(xs[keep]), 50e3, r.mesh_frequency, fr,
                                                  floor=False).harmonics).ravel()

    ref = lines_s(*ref_window)
    dev = np.max([np.abs(lines_s(s, d) / ref - 1.0) for s in starts for d in lengths], axis=0)
    out["cases"]["50 kHz, sensor_filter='sinc2'"] = {"fs": 50e3, "lines_1s": ref.tolist(),
                                                     "max_window_deviation": dev.tolist()}
    print(f"{'50 kHz, sensor_filter=sinc2':36s} 1 s lines {np.array2string(ref, precision=4)}  largest window "
          f"deviation {np.array2string(dev, precision=2)}")
    if not a.quick:  # against a converged run
        def harmonics(resp, x=None, fs=None):
            x = resp.sensor if x is None else x
            return np.asarray(gj.mesh_line_amplitudes(jnp.asarray(x), fs or resp.fs, resp.mesh_frequency, fr,
                                                      floor=False).harmonics).ravel()

        win = dict(duration=0.1, settle=0.05)
        conv = harmonics(gj.simulate(gb, op, dt=1.25e-6, fs=8e5, sensor_filter="none", **win))
        fast = gj.simulate(gb, op, fs=FS, sensor_filter="none", **win)
        rows = {"50 kHz, point samples": harmonics(gj.simulate(gb, op, sensor_filter="none", **win)),
                "200 kHz, point samples": harmonics(fast),
                "50 kHz, gj.decimate from 200 kHz": harmonics(fast, gj.decimate(fast.sensor, FS, 4)[0], 50e3),
                "50 kHz, sinc2": harmonics(gj.simulate(gb, op, sensor_filter="sinc2", **win)),
                "50 kHz, sinc2, dt = 1.25 us": harmonics(gj.simulate(gb, op, dt=1.25e-6, fs=5e4,
                                                                     sensor_filter="sinc2", **win))}
        out["against_converged"] = {"reference": "dt = 1.25 us, 800 kHz, point samples, 0.05 s + 0.1 s",
                                    "lines": conv.tolist(),
                                    "relative_error": {k: (v / conv - 1).tolist() for k, v in rows.items()}}
        print("against dt = 1.25 us at 800 kHz (0.05 s + 0.1 s), relative error of the six lines:")
        for k, v in rows.items():
            print(f"  {k:36s} {np.array2string(v / conv - 1, precision=2)}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
