"""A sensor kind on the bench is one strategy and one registry line: a toy kind nothing in the package knows.

The toy is a Zernike WFS whose dot is a quarter wave (pi/2) by construction: its manifest's ``sensor`` block gives the
dot's diameter alone, and refuses a ``dot_phase``. Registered in :data:`pipeline.bench.sensors.BENCH_SENSORS`,
it is synthesised, read, calibrated, fitted and replayed by the same reader, procedure and replay as every kind,
and GS through its fitted model recovers the synthesised screens (measured by the 2x finer simulator, not by the
model: no inverse crime).
"""

import math

import numpy as np
import pytest
import yaml

from pipeline.bench import sensors
from pipeline.bench.procedure import calibrate_and_fit, face_labels, kept_model, pupil_grid_size
from pipeline.bench.recording import RecordingError, read_recording
from pipeline.bench.replay import BenchReplay
from pipeline.bench.sensors.zernike import ZernikeSensor
from pipeline.bench.synthesize import BenchSpec, PupilSpec, synthesize
from pipeline.optics.pupil import erode
from pipeline.reconstruct.metrics import relative_error


class QuarterWaveSensor(ZernikeSensor):
    """A ZWFS whose dot delays by pi/2 exactly: ``sensor.dot_diameter`` only."""

    kind = "zernike_quarter"

    def read_sensor_block(self, reader, block):
        if "dot_phase" in block:
            reader.fail("sensor.dot_phase", "a zernike_quarter dot delays by pi/2: it takes no dot_phase")
        d = reader.number(reader.get(block, "dot_diameter", "sensor.dot_diameter"), "sensor.dot_diameter")
        return {"dot_diameter": d, "dot_phase": math.pi / 2}

    def sensor_manifest(self, spec):
        return {"kind": self.kind, "dot_diameter": float(spec.dot_diameter)}


@pytest.fixture
def toy_kind(monkeypatch):
    monkeypatch.setitem(sensors.BENCH_SENSORS, QuarterWaveSensor.kind, QuarterWaveSensor())     # the one registry line
    return QuarterWaveSensor.kind


@pytest.fixture
def toy_recording(toy_kind, tmp_path):
    out = tmp_path / "toy"
    synthesize(out, BenchSpec(pupil_px=24, oversample=2, n_modes=20, n_screens=2, d_over_r0=[4.0],
                              focal_camera_set=0, z_amplitudes=[0.0], detector_px=48, sensor=toy_kind,
                              dot_phase=math.pi / 2, screen_rms=[0.1], pupil=PupilSpec(segments_across=3)), seed=2)
    return out


def test_a_toy_kind_is_read_calibrated_fitted_and_replayed(toy_recording, toy_kind):
    manifest = yaml.safe_load((toy_recording / "recording.yaml").read_text())
    assert manifest["sensor"] == {"kind": toy_kind, "dot_diameter": manifest["sensor"]["dot_diameter"]}
    rec = read_recording(toy_recording)
    assert (rec.sensor, rec.dot_phase, rec.pupil_frames) == (toy_kind, math.pi / 2, None)
    assert face_labels(rec) == [] and pupil_grid_size(rec) >= rec.pupil_px
    arrays = calibrate_and_fit(rec, 96)
    assert arrays["residual_after"] <= arrays["residual_before"]
    assert abs(float(arrays["dot_phase"]) - math.pi / 2) < 0.5    # fitted near the pi/2 the kind fixes
    model = kept_model(arrays, rec, 96)
    ms = rec.set("turbulence_rms_0p1")
    rp = BenchReplay(model, rec.pupil_px, 20)
    _, unwrapped = rp.reconstruct(ms.frames, record_at=[50])
    interior = erode(rp.truth_pupil, 2).astype(float)
    eps = np.median(relative_error(rp.to_truth_grid(unwrapped[0]), ms.truth, interior))
    assert eps < 0.1, eps          # measured 0.032 (24 px, 2 screens at 0.1 rad rms, 50 iterations)


def test_a_toy_kind_refuses_what_it_has_not(toy_recording, toy_kind):
    path = toy_recording / "recording.yaml"
    m = yaml.safe_load(path.read_text())
    m["sensor"]["dot_phase"] = 3.0
    path.write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(RecordingError, match="sensor.dot_phase: a zernike_quarter dot delays by pi/2"):
        read_recording(toy_recording)


def test_an_unregistered_kind_is_refused_in_one_line(toy_recording, monkeypatch):
    monkeypatch.delitem(sensors.BENCH_SENSORS, QuarterWaveSensor.kind)
    with pytest.raises(RecordingError, match=r"sensor.kind: unknown sensor 'zernike_quarter' \(expected one of"):
        read_recording(toy_recording)
    with pytest.raises(ValueError, match="^sensor.kind: unknown sensor 'zernike_quarter'"):
        sensors.bench_sensor("zernike_quarter")
