"""Imaging through the loop: a grating of known step, cancel, loss of contact, files."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from tube_modal_ros.devices.bench import Bench
from tube_modal_ros.errors import ConfigError, DeviceError
from tube_modal_ros.zloop.design import Design, design_controller
from tube_modal_ros.zloop.loop import ZLoop
from tube_modal_ros.zloop.scan import (
    Grating,
    HeightMap,
    ScanSettings,
    raster_scan,
    sample_from_spec,
    save_gwy,
    save_png,
)
from tube_modal_ros.zloop.study import Measurement, identify

STEP_TOLERANCE = 0.02  # the imaged step height, fraction of the true step, at 2 lines/s


@pytest.fixture(scope="module")
def notch_design(measurement: Measurement) -> Design:
    return design_controller(measurement.fit, np.ones(5), measurement.band_hz, "I+notch")


def _static(measurement: Measurement) -> float:
    m = measurement
    return float((np.ones(5) @ m.fit.frequency_response([m.band_hz[0]])[0]).real[0])


def test_grating_step_height_at_a_slow_rate(
    bench: Bench, measurement: Measurement, notch_design: Design
) -> None:
    bench.reset()
    loop = ZLoop(bench, np.ones(5), notch_design.controller, contact=True)
    sample = Grating(pitch_m=3e-6, step_m=20e-9)
    result = raster_scan(
        loop, sample, ScanSettings(pixels=64, lines=4, line_rate_hz=2.0), _static(measurement)
    )
    assert result.lines_done == 4 and not result.cancelled
    assert result.step_height_m() == pytest.approx(20e-9, rel=STEP_TOLERANCE)
    assert result.height_error_rms_m < 0.1 * 20e-9
    assert not result.counters["command_limited"]
    # trace and retrace agree where the loop tracks
    assert np.nanmedian(np.abs(result.height_trace - result.height_retrace)) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("seed", [5, 6, 7])
def test_grating_step_over_seeds(make_bench: Callable[..., Bench], seed: int) -> None:
    """Each seed's bench, identified and designed on its own, images the step within the
    tolerance."""
    bench = make_bench(spread_seed=seed, sensor_seed=200 + seed)
    measurement = identify(bench)
    design = design_controller(measurement.fit, np.ones(5), measurement.band_hz, "I+notch")
    loop = ZLoop(bench, np.ones(5), design.controller, contact=True)
    result = raster_scan(
        loop, Grating(), ScanSettings(pixels=64, lines=3, line_rate_hz=2.0), _static(measurement)
    )
    assert result.step_height_m() == pytest.approx(20e-9, rel=STEP_TOLERANCE)


def test_faster_lines_track_worse(
    bench: Bench, measurement: Measurement, notch_design: Design
) -> None:
    errors = []
    for rate in (2.0, 50.0):
        bench.reset()
        loop = ZLoop(bench, np.ones(5), notch_design.controller, contact=True)
        r = raster_scan(
            loop,
            Grating(),
            ScanSettings(pixels=64, lines=2, line_rate_hz=rate),
            _static(measurement),
        )
        errors.append(r.tracking_rms_m)
    assert errors[1] > 2 * errors[0]


def test_cancel_leaves_the_tube_retracted(
    bench: Bench, measurement: Measurement, notch_design: Design
) -> None:
    bench.reset()
    loop = ZLoop(bench, np.ones(5), notch_design.controller, contact=True)
    done: list[int] = []
    result = raster_scan(
        loop,
        Grating(),
        ScanSettings(pixels=32, lines=20, line_rate_hz=50.0),
        _static(measurement),
        on_line=lambda line: done.append(line.index),
        should_stop=lambda: len(done) >= 3,
    )
    assert result.cancelled and result.lines_done == 3 and done == [0, 1, 2]
    assert np.isnan(result.height_trace[3:]).all()
    low, _ = loop.command_range_v
    expected = _static(measurement) * low  # the retracted end of the stroke
    assert result.retracted_z_m == pytest.approx(expected, rel=0.05)
    out = loop.run(reference=np.full(2000, 10e-9), topography=np.zeros(2000))
    assert np.abs(out[:, 2] - low).max() < 1e-6, "the retracted tube moved again"


def test_a_hole_beyond_the_stroke_is_reported_as_lost_contact(
    bench: Bench, measurement: Measurement, notch_design: Design
) -> None:
    data = np.zeros((4, 64))
    data[:, 28:40] = -3e-6  # 3 um deep: past the ~1.7 um of stroke
    sample = HeightMap(data, 10e-6, 10e-6, "hole")
    bench.reset()
    loop = ZLoop(bench, np.ones(5), notch_design.controller, contact=True)
    result = raster_scan(
        loop, sample, ScanSettings(pixels=64, lines=4, line_rate_hz=5.0), _static(measurement)
    )
    assert result.counters["contact_lost"] > 0 and result.counters["command_limited"] > 0
    assert any("beyond the z range" in e for e in result.events)
    assert result.lines_done == 4  # the scan goes on


def test_images_are_written_and_read_back(
    bench: Bench, measurement: Measurement, notch_design: Design, tmp_path
) -> None:  # type: ignore[no-untyped-def]
    bench.reset()
    loop = ZLoop(bench, np.ones(5), notch_design.controller, contact=True)
    result = raster_scan(
        loop, Grating(), ScanSettings(pixels=32, lines=3, line_rate_hz=50.0), _static(measurement)
    )
    png = save_png(result, tmp_path / "scan.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    gwy = save_gwy(result, tmp_path / "scan.gwy")
    back = HeightMap.from_file(gwy)
    assert back.name.endswith("Height (trace)")
    assert np.allclose(back.data, result.height_trace)
    assert back.width_m == pytest.approx(10e-6)
    np.save(tmp_path / "map.npy", result.topography)
    assert np.array_equal(HeightMap.from_file(tmp_path / "map.npy").data, result.topography)
    assert HeightMap.from_file(png).data.shape[0] > 10


def test_bad_samples_and_settings_are_refused_with_the_value(tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert sample_from_spec("grating:pitch_m=2e-6,step_m=5e-9") == Grating(2e-6, 5e-9)
    with pytest.raises(ConfigError, match="grating has no setting 'depth'; allowed: pitch_m"):
        sample_from_spec("grating:depth=3")
    with pytest.raises(ConfigError, match="terraces setting step_m='x' is not a number"):
        sample_from_spec("terraces:step_m=x")
    with pytest.raises(ConfigError, match="does not exist"):
        sample_from_spec(str(tmp_path / "none.gwy"))
    (tmp_path / "a.txt").write_text("1")
    with pytest.raises(ConfigError, match="the suffix must be .npy, .png or .gwy"):
        sample_from_spec(str(tmp_path / "a.txt"))
    with pytest.raises(ConfigError, match="line_rate_hz must be in \\(0, 1000\\], got 0"):
        ScanSettings(line_rate_hz=0)
    with pytest.raises(ConfigError, match="pixels must be an integer in \\[2, 4096\\], got 1"):
        ScanSettings(pixels=1)


def test_scan_needs_contact_mode(bench: Bench, notch_design: Design) -> None:
    loop = ZLoop(bench, np.ones(5), notch_design.controller)
    with pytest.raises(DeviceError, match="contact mode"):
        raster_scan(loop, Grating(), ScanSettings(), 1e-8)


def test_a_height_map_file_is_bounded_before_it_is_decoded(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Headers that promise more pixels than allowed are refused from the header alone (a
    78 KB PNG of 9000 x 9000 px decodes to gigabytes); a .gwy is bounded by its size."""
    import struct
    import zlib

    from tube_modal_ros.zloop.samples import MAX_MAP_PIXELS

    npy = tmp_path / "huge.npy"
    with npy.open("wb") as handle:  # a header for 3000 x 3000 doubles, and no data at all
        np.lib.format.write_array_header_1_0(
            handle, {"descr": "<f8", "fortran_order": False, "shape": (3000, 3000)}
        )
    with pytest.raises(ConfigError, match=f"has 9000000 pixels, more than the {MAX_MAP_PIXELS}"):
        sample_from_spec(str(npy))
    png = tmp_path / "huge.png"
    ihdr = struct.pack(">IIBBBBB", 9000, 9000, 8, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr)))
    with pytest.raises(ConfigError, match="has 81000000 pixels"):
        sample_from_spec(str(png))
    gwy = tmp_path / "huge.gwy"
    with gwy.open("wb") as handle:
        handle.truncate(8 * MAX_MAP_PIXELS + 8 * 4096)  # sparse: no disk, no time
    with pytest.raises(ConfigError, match=r"pixels \(from its size\), more than"):
        sample_from_spec(str(gwy))
    (tmp_path / "fake.png").write_bytes(b"not a png at all, longer than 24 bytes")
    with pytest.raises(ConfigError, match="is not a PNG file"):
        sample_from_spec(str(tmp_path / "fake.png"))
