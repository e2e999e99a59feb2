import numpy as np
import pytest

from sideslip.signals import Recording, RecordingMeta, align_channels, resample_recording
from sideslip.signals.resample import to_uniform_grid


def _tone(rate, f, n_s=20.0):
    t = np.arange(int(n_s * rate)) / rate
    return t, np.sin(2 * np.pi * f * t)


def _amplitude(x, t, f):
    # least-squares amplitude of a sinusoid at f
    A = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
    c, *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(np.hypot(*c))


def test_downsampling_keeps_low_frequency_and_removes_alias():
    # 100 Hz -> 50 Hz: a 2 Hz tone must survive; a 45 Hz tone would alias to 5 Hz by slicing.
    t, low = _tone(100.0, 2.0)
    _, high = _tone(100.0, 45.0)
    rec = Recording(t, {"ay_mps2": low + high}, RecordingMeta(rate_hz=100.0))
    out = resample_recording(rec, 50.0)
    assert out.meta.rate_hz == 50.0 and len(out) == len(rec) // 2
    core = slice(50, -50)
    y, tt = out["ay_mps2"][core], out.t_s[core]
    assert _amplitude(y, tt, 2.0) == pytest.approx(1.0, abs=0.01)
    assert _amplitude(y, tt, 5.0) < 0.01  # the alias of 45 Hz
    sliced = (low + high)[::2][core]
    assert _amplitude(sliced, tt, 5.0) > 0.9  # naive decimation does alias
    assert "anti-aliased" in out.meta.notes[-1]


def test_no_delay_introduced():
    t, low = _tone(200.0, 1.0)
    rec = Recording(t, {"ay_mps2": low}, RecordingMeta(rate_hz=200.0))
    out = resample_recording(rec, 50.0)
    core = slice(50, -50)
    np.testing.assert_allclose(out["ay_mps2"][core], np.sin(2 * np.pi * out.t_s[core]), atol=2e-3)


def test_align_channels_different_rates():
    t1, x1 = _tone(1000.0, 1.0, 10)
    _, n1 = _tone(1000.0, 240.0, 10)
    t2, x2 = _tone(100.0, 1.0, 10)
    grid, cols, notes = align_channels({"ay_mps2": (t1, x1 + n1), "ax_mps2": (t2 + 0.005, x2)},
                                       50.0)
    assert np.allclose(np.diff(grid), 0.02)
    assert grid[0] == pytest.approx(0.005)
    core = slice(10, -10)
    np.testing.assert_allclose(cols["ay_mps2"][core], np.sin(2 * np.pi * grid[core]), atol=0.01)
    assert any("low-pass" in n for n in notes)


def test_uniform_grid_fills_short_gaps_and_reports():
    t = np.arange(0, 2, 0.01)
    keep = np.ones(t.size, bool)
    keep[50:53] = False  # 40 ms gap
    grid, cols, notes, long_gaps = to_uniform_grid(t[keep], {"ax_mps2": t[keep] * 2}, 100.0)
    assert grid.size == t.size and not long_gaps
    np.testing.assert_allclose(cols["ax_mps2"], 2 * grid, atol=1e-12)
    assert "filled 3 missing sample(s) in 1 short gap(s)" in notes[0]
