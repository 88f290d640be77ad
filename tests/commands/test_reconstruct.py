"""``python -m pipeline reconstruct``: a FITS cube of frames through a recording's or a system's model.

Checked against independent answers: the frames of the bench replay's own recording reconstruct to the very
phases and certificates the ``bench_replay`` study stored for them (the same calibration, rebuilt from the
recording alone); frames of the 2x finer simulator (never the model) reconstruct to their screens; a
flat-wavefront reference of the right system scores about 1 and frames of another sensor are flagged.
"""

import json

import numpy as np
import pytest
import xarray as xr
from astropy.io import fits
from omegaconf import OmegaConf

from pipeline.campaign import store
from pipeline.commands.reconstruct import reconstruct, system_config
from pipeline.reconstruct.metrics import relative_error
from pipeline.system import build_system
from tests.campaign.conftest import run_cli


def _fits(path, array):
    fits.PrimaryHDU(np.asarray(array, np.float32)).writeto(path)
    return str(path)


def test_a_recordings_frames_give_the_phases_the_bench_replay_stored(smoke_campaign, tmp_path):
    run = smoke_campaign.root / "bench_replay"
    rec = run / "recording"
    out = tmp_path / "out"
    res = run_cli("reconstruct", f"frames={rec / 'turbulence_dr0_4.fits'}", f"recording={rec}", "system=tiny",
                  "solver=raar", "budget=20", f"out={out}", f"cache_dir={tmp_path / 'cache'}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "reconstructed 2 frames (raar, 20 iteration-equivalents)" in res.stderr + res.stdout
    got = xr.open_zarr(out / "reconstruction.zarr", consolidated=True).load()
    want = xr.open_zarr(str(run / "data.zarr"), group="turbulence_dr0_4", consolidated=store.CONSOLIDATED).load()
    lit = np.isfinite(got["phase"].values)
    assert lit.any() and not lit.all()                                    # NaN off the pupil
    scale = np.abs(want["phase_raar"].values[lit]).max()
    assert np.abs(got["phase"].values[lit] - want["phase_raar"].values[lit]).max() <= 1e-5 * scale
    np.testing.assert_allclose(got["certificate"].values, want["certificate_raar"].values, rtol=1e-5)
    assert np.array_equal(got["stagnated"].values, want["stagnated_raar"].values)
    with fits.open(out / "phases.fits") as h:
        assert h[0].data.shape == got["phase"].shape
    s = json.loads((out / "summary.json").read_text())
    assert s["frames"] == 2 and s["solver"] == "raar" and (out / "reconstruction.png").stat().st_size > 0


@pytest.fixture(scope="module")
def tiny():
    return build_system(system_config("tiny"), with_linear=False)


def _frames(sys, rms, photons, seed, n=3):
    fine, truth = sys.screens(4.0, [np.random.SeedSequence([seed, k]) for k in range(n)], True, rms=rms)
    images = sys.simulator.image(fine)
    images = images / images.sum(axis=(-2, -1), keepdims=True) * photons
    return np.random.default_rng(seed).poisson(images).astype(float), truth


def test_a_systems_simulated_frames_reconstruct_to_their_screens(tiny, tmp_path):
    """The simulator's noisy frames (1e7 photons, a dark of 100 e- added and given) through system=tiny: the
    screens come back (interior eps < 0.1), no frame is flagged, and the dark's flat reference scores ~1."""
    frames, truth = _frames(tiny, 0.5, 1e7, seed=3)
    dark = np.full(frames.shape[1:], 100.0)
    flat, _ = _frames(tiny, 1e-9, 1e7, seed=4, n=1)
    out = reconstruct({"frames": _fits(tmp_path / "f.fits", frames + dark), "system": "tiny",
                       "dark": _fits(tmp_path / "d.fits", dark), "reference": _fits(tmp_path / "r.fits", flat[0] + dark),
                       "budget": "50", "out": str(tmp_path / "out")})
    ds = xr.open_zarr(out / "reconstruction.zarr", consolidated=True).load()
    phase = np.nan_to_num(ds["phase"].values)
    eps = relative_error(phase, truth, tiny.interior)
    assert np.all(eps < 0.1), eps
    assert not ds["stagnated"].values.any() and np.all(ds["certificate"].values < 1.6)
    assert 0.5 < ds.attrs["reference_certificate"] < 1.6
    assert ds["phase"].attrs["units"] == "rad" and ds["x"].attrs["units"] == "pupil diameters"


def test_frames_of_another_sensor_are_flagged(tiny, tmp_path):
    """A Zernike WFS's frames handed to the pyramid's model: nothing explains them, every frame is flagged."""
    cfg = system_config("tiny")
    cfg.mask.kind = "zernike"
    zwfs = build_system(cfg, with_linear=False)
    frames, _ = _frames(zwfs, 0.3, 1e7, seed=5)
    out = reconstruct({"frames": _fits(tmp_path / "z.fits", frames), "system": "tiny", "out": str(tmp_path / "o")})
    ds = xr.open_zarr(out / "reconstruction.zarr", consolidated=True)
    assert ds["stagnated"].values.all()


def test_a_users_system_file(tiny, tmp_path):
    own = tmp_path / "mine.yaml"
    OmegaConf.save(OmegaConf.create({"defaults": ["system_schema", "_self_"], "name": "mine", "pupil_px": 24,
                                     "oversample": 2, "n_modes": 30}), own)
    frames, truth = _frames(tiny, 0.3, 1e8, seed=6, n=1)
    out = reconstruct({"frames": _fits(tmp_path / "f.fits", frames[0]), "system": str(own), "budget": "30",
                       "out": str(tmp_path / "o")})
    ds = xr.open_zarr(out / "reconstruction.zarr", consolidated=True).load()
    assert ds.sizes["frame"] == 1 and ds.attrs["model"] == "system mine"
    assert relative_error(np.nan_to_num(ds["phase"].values), truth, tiny.interior)[0] < 0.1


@pytest.mark.parametrize("args, needle", [
    ({"frames": "F", "system": "tiny"}, "out: reconstruct needs out=PATH"),
    ({"frames": "F", "out": "O"}, "recording: reconstruct needs a model"),
    ({"frames": "/nonexistent.fits", "system": "tiny", "out": "O"}, "frames: /nonexistent.fits: no such file"),
    ({"frames": "TEXT", "system": "tiny", "out": "O"}, "not a FITS file"),
    ({"frames": "CUBE", "system": "nonesuch", "out": "O"}, "system: nonesuch: no such system"),
    ({"frames": "CUBE", "system": "tiny", "out": "O"}, "frames: "),          # 10 x 10 px, the detector is 96 x 96
    ({"frames": "CUBE", "system": "tiny", "solver": "hio", "out": "O"}, "solver: unknown 'hio'"),
    ({"frames": "CUBE", "system": "tiny", "budget": "0", "out": "O"}, "budget: expected an integer >= 1"),
    ({"frames": "CUBE", "system": "tiny", "read_noise": "x", "out": "O"}, "read_noise: expected a number"),
    ({"frames": "CUBE", "recording": "/nonexistent", "dark": "D", "out": "O"}, "dark: with recording="),
    ({"frames": "CUBE", "system": "tiny", "out": "EXISTS"}, "out: "),
])
def test_bad_input_is_refused_naming_it_and_nothing_is_written(tmp_path, args, needle):
    names = {"TEXT": tmp_path / "t.fits", "CUBE": tmp_path / "c.fits", "O": tmp_path / "o", "EXISTS": tmp_path}
    (tmp_path / "t.fits").write_text("not FITS")
    _fits(tmp_path / "c.fits", np.ones((2, 10, 10)))
    args = {k: str(names.get(v, v)) for k, v in args.items()}
    with pytest.raises(ValueError, match=needle.replace("(", r"\(")):
        reconstruct(args)
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.tmp").exists()


def test_the_command_refuses_in_one_line(tmp_path):
    res = run_cli("reconstruct", f"frames={tmp_path / 'none.fits'}", "system=tiny", f"out={tmp_path / 'o'}")
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "frames:" in lines[0] and "no such file" in lines[0]
    res = run_cli("reconstruct", "frames=x.fits", "nonsense=1")
    assert res.returncode == 2 and "nonsense" in res.stderr
