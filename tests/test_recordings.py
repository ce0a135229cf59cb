"""Reading recordings: formats, units, column mapping, segments, resampling, and one-line errors for bad files."""

import math

import numpy as np
import pytest

from leakgym.recordings import (
    Recording,
    RecordingError,
    read_csv,
    read_hdf5,
    read_mat,
    read_npz,
    read_recordings,
    resample,
    write_csv,
    write_mat,
    write_npz,
)


def _recording(n=400, rate=1000.0, speed=0.3, source="test", leaks=True):
    t = np.arange(n) / rate
    return Recording(
        time=t,
        force_a=0.1 * np.sin(2 * np.pi * 20 * t),
        force_b=0.05 * np.cos(2 * np.pi * 7 * t),
        speed=np.full(n, speed),
        leak_position=[1.5, 4.0] if leaks else [],
        leak_phi_deg=[30.0, -120.0] if leaks else [],
        source=source,
    )


def _csv(tmp_path, header, rows, name="rec.csv", unit_row=None):
    lines = [",".join(header)]
    if unit_row is not None:
        lines.append(",".join(unit_row))
    lines += [",".join(str(v) for v in row) for row in rows]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _rows(n=50, rate=1000.0):
    return [[i / rate, 0.01 * i, -0.01 * i, 0.2] for i in range(n)]


def _one_line_error(call, *needles):
    with pytest.raises(RecordingError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message
    return message


@pytest.mark.parametrize("writer,reader", [(write_csv, read_csv), (write_npz, read_npz), (write_mat, read_mat)])
def test_round_trip_every_format(tmp_path, writer, reader):
    rec = _recording()
    path = tmp_path / {"write_csv": "r.csv", "write_npz": "r.npz", "write_mat": "r.mat"}[writer.__name__]
    writer(rec, path)
    (back,) = reader(path)
    for name in ("time", "force_a", "force_b", "speed", "leak_position", "leak_phi_deg"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name))
    assert back.sample_rate_hz == pytest.approx(1000.0)
    assert back.source == str(path)


def test_read_recordings_picks_the_reader_and_splits_segments(tmp_path):
    a, b = _recording(source="a", leaks=False), _recording(n=300, speed=0.0, source="b", leaks=False)
    write_csv([a, b], tmp_path / "two.csv", comment="SIMULATED\nsecond line")
    assert (tmp_path / "two.csv").read_text().startswith("# SIMULATED\n# second line\n")
    recs = read_recordings(tmp_path / "two.csv")
    assert [r.time.size for r in recs] == [400, 300]
    assert recs[1].at_rest and not recs[0].at_rest
    assert recs[0].source.endswith("[segment 0]")
    _one_line_error(lambda: read_recordings(tmp_path / "x.parquet"), "x.parquet", "unknown recording format")


def test_hdf5_when_h5py_is_installed(tmp_path):
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "r.h5"
    rec = _recording()
    with h5py.File(path, "w") as f:
        f["time"] = rec.time
        f["time"].attrs["unit"] = "s"
        f["force_a_N"] = rec.force_a
        f["force_b"] = rec.force_b * 1e3
        f["force_b"].attrs["unit"] = "mN"
        f["speed_m_s"] = rec.speed
    _one_line_error(lambda: read_hdf5(path), "force_b", "mN")
    (back,) = read_hdf5(path, convert_units=True)
    np.testing.assert_allclose(back.force_b, rec.force_b)


def test_units_from_suffix_and_unit_row_refused_or_converted(tmp_path):
    rows = [[i, 1e-3 * i, 2e-3 * i, 200.0] for i in range(50)]  # ms, kN, kN, mm/s
    wrong = _csv(tmp_path, ["time_s", "force_a_kN", "force_b_N", "speed_m_s"], _rows(), name="kn.csv")
    _one_line_error(lambda: read_csv(wrong), "kn.csv", "force_a_kN", "'kN'", "convert_units")
    path = _csv(tmp_path, ["time_ms", "force_a_kN", "force_b_kN", "speed_mm_s"], rows)
    _one_line_error(lambda: read_csv(path), "rec.csv", "time_ms", "'ms'", "convert_units")
    (rec,) = read_csv(path, convert_units=True)
    np.testing.assert_allclose(rec.time, np.arange(50) * 1e-3)
    np.testing.assert_allclose(rec.force_a, np.arange(50) * 1.0)
    np.testing.assert_allclose(rec.speed, 0.2)
    unit_row = _csv(tmp_path, ["t", "fa", "fb", "v"], rows, name="units.csv", unit_row=["ms", "kN", "kN", "mm/s"])
    mapping = {"time": "t", "force_a": "fa", "force_b": "fb", "speed": "v"}
    _one_line_error(lambda: read_csv(unit_row, columns=mapping), "units.csv", "column 't'", "'ms'")
    (same,) = read_csv(unit_row, columns=mapping, convert_units=True)
    np.testing.assert_allclose(same.force_b, rec.force_b)


def test_a_wrong_unit_for_the_quantity_is_named(tmp_path):
    path = _csv(tmp_path, ["time_s", "force_a_deg", "force_b_N", "speed_m_s"], _rows())
    _one_line_error(lambda: read_csv(path, convert_units=True), "force_a_deg", "not a unit of force_a")


def test_missing_column_is_named(tmp_path):
    path = _csv(tmp_path, ["time_s", "force_a_N", "speed_m_s"], [r[:2] + r[3:] for r in _rows()])
    _one_line_error(lambda: read_csv(path), "rec.csv", "missing column 'force_b'", "columns=")
    _one_line_error(lambda: read_csv(path, columns={"force_b": "nope"}), "'nope'")


def test_time_gap_is_named_with_its_row(tmp_path):
    rows = _rows()
    for r in rows[20:]:
        r[0] += 0.05
    path = _csv(tmp_path, ["time_s", "force_a_N", "force_b_N", "speed_m_s"], rows)
    _one_line_error(lambda: read_csv(path), "rec.csv", "column 'time'", "row 21", "gap")


def test_non_monotonic_time_is_named(tmp_path):
    rows = _rows()
    rows[10][0] = rows[8][0]
    path = _csv(tmp_path, ["time_s", "force_a_N", "force_b_N", "speed_m_s"], rows)
    _one_line_error(lambda: read_csv(path), "column 'time'", "row 11", "increase")


@pytest.mark.parametrize("cell", ["nan", "NaN", "", "abc", "inf"])
def test_nan_or_bad_cell_is_named(tmp_path, cell):
    rows = _rows()
    rows[7][1] = cell
    path = _csv(tmp_path, ["time_s", "force_a_N", "force_b_N", "speed_m_s"], rows)
    _one_line_error(lambda: read_csv(path), "rec.csv", "column 'force_a_N'", "row 8", "line 9")


def test_nan_in_arrays_is_named(tmp_path):
    rec = _recording()
    columns = dict(rec.columns())
    columns["force_b_N"] = columns["force_b_N"].copy()
    columns["force_b_N"][33] = np.nan
    np.savez(tmp_path / "r.npz", **columns)
    _one_line_error(lambda: read_npz(tmp_path / "r.npz"), "r.npz", "force_b_N", "row 34")


def test_implausible_rate_and_speed(tmp_path):
    rows = [[i, 0.0, 0.0, 0.2] for i in range(50)]  # time in ms read as s: 1 Hz
    path = _csv(tmp_path, ["time", "force_a", "force_b", "speed"], rows)
    _one_line_error(lambda: read_csv(path), "sampling rate", "seconds")
    rows = [[i / 1000, 0.0, 0.0, 300.0] for i in range(50)]
    path = _csv(tmp_path, ["time", "force_a", "force_b", "speed"], rows, name="fast.csv")
    _one_line_error(lambda: read_csv(path), "column 'speed'", "row 1", "mm/s")


def test_odometry_gives_the_speed(tmp_path):
    rows = [[i / 1000, 0.0, 0.0, 0.4 * i / 1000] for i in range(100)]
    path = _csv(tmp_path, ["time_s", "force_a_N", "force_b_N", "position_mm"], rows)
    (rec,) = read_csv(path, convert_units=True)
    np.testing.assert_allclose(rec.speed, 0.4e-3)


def test_leak_annotations_need_both_cells(tmp_path):
    rows = [r + ["", ""] for r in _rows()]
    rows[0][4:] = [2.0, 45.0]
    rows[1][4:] = [3.0, ""]
    path = _csv(tmp_path, ["time_s", "force_a_N", "force_b_N", "speed_m_s", "leak_position_m", "leak_phi_deg"], rows)
    _one_line_error(lambda: read_csv(path), "row 2", "both")
    rows[1][4:] = ["", ""]
    path = _csv(tmp_path, ["time_s", "force_a_N", "force_b_N", "speed_m_s", "leak_position_m", "leak_phi_deg"], rows)
    (rec,) = read_csv(path)
    assert rec.leak_position.tolist() == [2.0] and rec.leak_phi_deg.tolist() == [45.0]


def test_resample_keeps_a_band_limited_signal():
    rec = _recording(n=2000, rate=2000.0)
    out = resample(rec, 1000.0)
    assert out.sample_rate_hz == pytest.approx(1000.0)
    assert out.time.size == 1000
    inner = slice(50, -50)  # away from the filter's edge
    expected = 0.1 * np.sin(2 * np.pi * 20 * out.time)
    np.testing.assert_allclose(out.force_a[inner], expected[inner], atol=2e-3)
    assert resample(out, 1000.0) is out
    with pytest.raises(ValueError, match="rate_hz"):
        resample(rec, -1.0)


def test_recording_arrays_are_read_only():
    rec = _recording()
    with pytest.raises(ValueError):
        rec.force_a[0] = 1.0
    assert math.isclose(rec.duration_s, 0.399)
