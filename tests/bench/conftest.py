"""Shared fixtures for the bench tests: small synthetic recordings, made once per session."""

import shutil

import pytest

from pipeline.bench.synthesize import BenchSpec, PupilSpec, synthesize

#: A fast bench: 20-px pupil, 2x simulator, a few frames per set.
TINY = dict(pupil_px=20, detector_px=50, oversample=2, n_modes=20, n_screens=2, focal_screens=2,
            d_over_r0=[4.0, 16.0], focal_camera_set=16.0, pupil=PupilSpec(segments_across=3), z_amplitudes=[-0.5, 0.0, 0.5])


@pytest.fixture(scope="session")
def tiny_recording(tmp_path_factory):
    """Path of a valid tiny recording (do not modify: copy it with ``copy_recording``)."""
    out = tmp_path_factory.mktemp("rec") / "tiny"
    synthesize(out, BenchSpec(**TINY), seed=3)
    return out


@pytest.fixture
def copy_recording(tiny_recording, tmp_path):
    """A fresh copy of the tiny recording to break."""
    def _copy(name="rec"):
        dst = tmp_path / name
        shutil.copytree(tiny_recording, dst)
        return dst
    return _copy


#: The same tiny bench as a 3-sided pyramid (a wider window holds its triangle) and as a Zernike WFS.
TINY3 = dict(TINY, sensor="pyramid3", detector_px=60)
TINYZ = dict(TINY, sensor="zernike", detector_px=40, z_amplitudes=[-0.1, 0.0, 0.1], screen_rms=[0.1])


@pytest.fixture(scope="session")
def tiny_recordings(tmp_path_factory):
    """Valid tiny version-2 recordings by sensor, from our simulator (do not modify: copy them)."""
    root = tmp_path_factory.mktemp("rec2")
    out = {}
    for kind, spec in (("pyramid3", TINY3), ("zernike", TINYZ)):
        out[kind] = root / kind
        synthesize(out[kind], BenchSpec(**spec), seed=5)
    return out
