"""Property test for version-2 recordings: a 3-sided pyramid's or a Zernike WFS's, mutated at random, each
replays or is refused in one line.

As ``test_mutations.py`` does for the 4-sided pyramid: one thing a bench can get wrong at a time (a ZWFS's
clear frame dark, noisy, shifted off the detector, flat or scaled, its reference dark, its nominal dot; a
3-sided pyramid's pushed frame dark, two faces lit, off the detector, scaled, its directions' order or its push;
either's diameter), then the checks the study runs before it writes anything; what passes must go through the
fit, the replay model, GS, the unwrapping, the projections and (ZWFS) the analytic formula with finite numbers.
"""

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from astropy.io import fits
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.bench.recording import MANIFEST
from tests.bench.test_mutations import replay_or_refuse

OUTCOMES = {kind: {"replayed": 0, "refused": 0} for kind in ("zernike", "pyramid3")}


def _mutate_zernike(path: Path, data) -> None:
    m = yaml.safe_load((path / MANIFEST).read_text())
    kind = data.draw(st.sampled_from(["dot", "diameter", "clear", "reference"]))
    dark = fits.getdata(path / m["detector"]["dark"]).astype(np.float64)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**16)))
    if kind == "dot":
        key = data.draw(st.sampled_from(["dot_diameter", "dot_phase"]))
        values = [0.3, 0.8, 1.5, 3.0, 25.0] if key == "dot_diameter" else [0.2, 1.0, 2.5, 3.1416, 5.0]
        m["sensor"][key] = data.draw(st.sampled_from(values))
    elif kind == "diameter":
        m["pupil"]["diameter_px"] = data.draw(st.sampled_from([12, 18, 19, 21, 24, 30]))
        for s in m["sets"]:
            s.pop("truth", None)                # its P x P grid follows diameter_px
    else:
        name = path / m["calibration"]["clear_pupil" if kind == "clear" else "reference"]
        frame = fits.getdata(name).astype(np.float64)
        edit = data.draw(st.sampled_from(["dark", "noise_only", "off_edge", "gain", "flat", "shift"]))
        if edit == "dark":
            frame = dark + rng.normal(0, 2, dark.shape)
        elif edit == "noise_only":
            frame = dark + np.abs(rng.normal(0, 30, dark.shape))
        elif edit == "off_edge":
            frame = np.roll(frame, data.draw(st.integers(8, 20)), axis=data.draw(st.integers(0, 1)))
        elif edit == "gain":
            frame = dark + (frame - dark) * data.draw(st.sampled_from([0.01, 3.0, 100.0]))
        elif edit == "flat":
            frame = dark + np.median(frame - dark) + 50
        else:
            frame = np.roll(frame, data.draw(st.integers(1, 3)), axis=1)
        fits.PrimaryHDU(frame.astype(np.float32)).writeto(name, overwrite=True)
    (path / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


def _mutate_pyramid3(path: Path, data) -> None:
    m = yaml.safe_load((path / MANIFEST).read_text())
    kind = data.draw(st.sampled_from(["directions", "manifest", "frames"]))
    if kind == "directions":
        d = m["calibration"]["pupil_directions"]
        m["calibration"]["pupil_directions"] = data.draw(st.sampled_from(
            [[d[1], d[0], d[2]], [d[2], d[0], d[1]], [(v + 180) % 360 for v in d], [(v + 20) % 360 for v in d]]))
    elif kind == "manifest":
        key = data.draw(st.sampled_from(["diameter_px", "offset_lambda_over_d"]))
        if key == "diameter_px":
            m["pupil"]["diameter_px"] = data.draw(st.sampled_from([14, 18, 21, 23, 30]))
            for s in m["sets"]:
                s.pop("truth", None)
        else:
            m["calibration"]["offset_lambda_over_d"] = data.draw(st.sampled_from([0.5, 2, 10, 50]))
    else:
        name = path / m["calibration"]["pupil_frames"]
        cube = fits.getdata(name).astype(np.float64)
        dark = fits.getdata(path / m["detector"]["dark"]).astype(np.float64)
        k = data.draw(st.integers(0, 2))
        edit = data.draw(st.sampled_from(["dark", "two_faces", "off_edge", "gain", "shift"]))
        if edit == "dark":
            cube[k] = dark + np.random.default_rng(k).normal(0, 2, dark.shape)
        elif edit == "two_faces":
            cube[k] = cube[k] + cube[(k + 1) % 3] - dark
        elif edit == "off_edge":
            cube[k] = np.roll(cube[k], data.draw(st.integers(10, 30)), axis=data.draw(st.integers(0, 1)))
        elif edit == "gain":
            cube[k] = dark + (cube[k] - dark) * data.draw(st.sampled_from([0.01, 3.0, 100.0]))
        else:
            cube[k] = np.roll(cube[k], data.draw(st.integers(1, 4)), axis=1)
        fits.PrimaryHDU(cube.astype(np.float32)).writeto(name, overwrite=True)
    (path / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


MUTATORS = {"zernike": _mutate_zernike, "pyramid3": _mutate_pyramid3}


@pytest.mark.parametrize("kind", sorted(MUTATORS))
@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_every_mutation_replays_or_is_refused_in_one_line(tiny_recordings, kind, data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rec"
        shutil.copytree(tiny_recordings[kind], path)
        MUTATORS[kind](path, data)
        OUTCOMES[kind][replay_or_refuse(path, n_modes=10)] += 1


@pytest.mark.parametrize("kind", sorted(MUTATORS))
def test_the_mutations_ran_both_ways(kind):
    """Runs after the property test (file order): both outcomes occurred (the count is in -rA output)."""
    if sum(OUTCOMES[kind].values()) == 0:
        pytest.skip("the property test did not run in this session")
    print(f"{kind} mutations: {OUTCOMES[kind]['replayed']} replayed, {OUTCOMES[kind]['refused']} refused")
    assert OUTCOMES[kind]["replayed"] > 0 and OUTCOMES[kind]["refused"] > 0, OUTCOMES[kind]
