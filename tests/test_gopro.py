"""GoPro MP4 reading against GoPro's own sample files (../shared/fixtures/gopro), cross-checked with
a second, independent GPMF reader (Gyroflow's telemetry-parser)."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest

from umi2robot.gopro import GoProError, gpmf_items, order_matrix, probe_gopro, read_gopro_imu, timecode_seconds

FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "gopro"
MAX = FIXTURES / "max-heromode.mp4"
pytestmark = pytest.mark.skipif(not MAX.exists(), reason=f"GoPro fixtures not found at {FIXTURES}")


def test_the_video_facts_and_the_absolute_start():
    clip = probe_gopro(MAX)
    assert (clip.width, clip.height, len(clip.frame_times)) == (848, 480, 315)
    assert clip.fps == pytest.approx(30000 / 1001)
    np.testing.assert_allclose(np.diff(clip.frame_times), 1001 / 30000, atol=1e-9)
    assert clip.timecode == "15:44:35:10" and clip.serial == "C3353424500199" and clip.model == "GoPro Max"
    # UMI's rule: creation date + timecode (non-drop, rate rounded to 30)
    assert clip.start == datetime(2019, 11, 18, 15, 44, 35, 333333, tzinfo=timezone.utc)
    assert clip.start_uncertainty_s == pytest.approx(1001 / 30000)
    assert timecode_seconds("01:00:00;15", 59.94) == pytest.approx(3600.25)


def test_the_imu_is_gopros_own_samples_in_the_standard_frame():
    from py_gpmf_parser.gopro_telemetry_extractor import GoProTelemetryExtractor

    clip = probe_gopro(MAX)
    imu = read_gopro_imu(MAX, clip)
    extractor = GoProTelemetryExtractor(str(MAX))
    extractor.open_source()
    accel, t = extractor.extract_data("ACCL")
    gyro, _ = extractor.extract_data("GYRO")
    extractor.close_source()
    # this file stores its axes as ORIN "XzY"; its MTRX and the ORIN letters say the same
    mtrx = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    np.testing.assert_array_equal(order_matrix("XzY"), mtrx)
    assert imu.source_order == "XzY"
    np.testing.assert_allclose(imu.accel, accel @ mtrx.T, atol=1e-6)
    np.testing.assert_allclose(imu.gyro, gyro @ mtrx.T, atol=1e-6)
    np.testing.assert_array_equal(imu.t, t)
    assert len(imu.t) == 2082 and np.all(np.diff(imu.t) > 0)
    assert imu.t[0] <= 0 < clip.frame_times[-1] <= imu.t[-1] + 0.01  # the IMU covers the video
    assert 9.6 <= np.median(np.linalg.norm(imu.accel, axis=1)) <= 10.0  # SI units: m/s^2
    assert imu.rows().shape == (2082, 7)


def test_a_second_gpmf_reader_agrees():
    telemetry_parser = pytest.importorskip("telemetry_parser")
    imu = read_gopro_imu(MAX)
    rows = telemetry_parser.Parser(str(MAX)).normalized_imu()
    raw_accel = np.array([r["accl"] for r in rows])
    raw_gyro = np.deg2rad(np.array([r["gyro"] for r in rows]))  # telemetry-parser gives deg/s
    m = order_matrix("XzY")
    np.testing.assert_allclose(imu.accel, raw_accel @ m.T, atol=1e-9)
    np.testing.assert_allclose(imu.gyro, raw_gyro @ m.T, atol=1e-9)
    offset = imu.t - np.array([r["timestamp_ms"] for r in rows]) / 1000  # it starts its clock at 0
    assert np.ptp(offset) < 0.005


def test_raw_gpmf_payloads_parse():
    keys = {name: {k for k, _, _ in gpmf_items((FIXTURES / f"{name}.raw").read_bytes())}
            for name in ("hero5", "hero6", "hero6+ble", "Fusion")}
    assert len(keys["hero5"]) == 18 and {"ACCL", "GYRO", "SCAL", "SIUN", "TSMP", "GPS5"} <= keys["hero5"]
    assert {"ORIN", "MTRX"} <= keys["hero6+ble"]
    assert all({"ACCL", "GYRO"} <= k for k in keys.values())


def test_a_file_without_gpmf_is_one_sentence(tmp_path):
    from umi2robot.video import VideoWriter

    plain = tmp_path / "GX010001.MP4"
    with VideoWriter(plain, 30, codec="h264") as writer:
        for k in range(5):
            writer.write(np.full((64, 64, 3), 40 * k, np.uint8))
    clip = probe_gopro(plain)
    assert clip.serial is None and clip.timecode is None
    with pytest.raises(GoProError, match="GX010001.MP4: no GPMF metadata track"):
        read_gopro_imu(plain, clip)
