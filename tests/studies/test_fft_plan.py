"""``system.fft_backend=auto``: timed once per machine, cached, recorded, kept on resume."""

import json

import pytest

from pipeline.campaign import engine, store
from pipeline.fft import available_backends
from studies import fft_plan
from studies import run as run_study

SMOKE = ("study=convergence", "scale=smoke", "progress=false")


def test_a_pinned_backend_is_not_timed(make_cfg, tmp_path):
    cfg = make_cfg(*SMOKE, "system.fft_backend=scipy", f"cache_dir={tmp_path}")
    assert fft_plan.resolve(cfg, {"model": 432}) is None
    assert not cfg.system.fft_plan and not list(tmp_path.iterdir())


def test_short_lengths_keep_the_default_untimed(make_cfg, tmp_path):
    cfg = make_cfg(*SMOKE, f"cache_dir={tmp_path}")
    assert fft_plan.resolve(cfg, {"model": 96, "simulator": 192}) == {}
    assert not list(tmp_path.iterdir())


def test_timings_are_measured_once_and_read_back(make_cfg, tmp_path):
    cfg = make_cfg(*SMOKE, f"cache_dir={tmp_path}")
    n = fft_plan.MIN_TIMED_LENGTH
    plan = fft_plan.resolve(cfg, {"model": n})
    assert set(plan) == {n} and plan[n] in available_backends()
    (cached,) = tmp_path.glob("fft-timings-*.json")
    data = json.loads(cached.read_text())
    assert data["machine"]["backends"] == list(available_backends())
    assert set(data["timings_ms"][str(n)]) == set(available_backends())
    # The next run reads the file: a backend made fastest there is the one chosen.
    slowest = max(data["timings_ms"][str(n)], key=data["timings_ms"][str(n)].get)
    data["timings_ms"][str(n)][slowest] = 1e-6
    cached.write_text(json.dumps(data))
    again = make_cfg(*SMOKE, f"cache_dir={tmp_path}")
    assert fft_plan.resolve(again, {"model": n}) == {n: slowest}
    # An entry given in the config is kept, not timed; one naming a library not installed here is timed again.
    given = make_cfg(*SMOKE, f"cache_dir={tmp_path}", f"+system.fft_plan={{{n}:scipy,{n + 1}:pyfftw}}")
    plan = fft_plan.resolve(given, {"model": n, "other": n + 1})
    assert plan[n] == "scipy" and plan[n + 1] in available_backends() and set(plan) == {n, n + 1}


def test_the_plan_is_recorded_not_hashed_and_kept_on_resume(make_cfg, tmp_path):
    pinned = {96: "scipy", 192: "scipy"}
    cfg = make_cfg(*SMOKE, f"results_dir={tmp_path / 'run'}", f"cache_dir={tmp_path / 'cache'}",
                   "executor.n_workers=1", "+system.fft_plan={96:scipy,192:scipy}")
    plain = make_cfg(*SMOKE)
    study = __import__("studies").REGISTRY["convergence"]
    assert engine.computation_payload(cfg, study) == engine.computation_payload(plain, study)
    run_study(cfg)
    attrs = store.read_attrs(tmp_path / "run" / "data.zarr")
    assert json.loads(attrs["fft_plan"]) == {str(n): b for n, b in pinned.items()} and attrs["fft_backend"] == "auto"
    assert json.loads(attrs["fft_lengths"]) == {"model": 96, "simulator": 192, "modulated": 96}
    # A resume without the entries takes the store's plan, so one store is made by one set of libraries.
    resume = make_cfg(*SMOKE, f"results_dir={tmp_path / 'run'}", f"cache_dir={tmp_path / 'cache'}",
                      "executor.n_workers=1")
    engine._plan(study, resume, tmp_path / "run" / "data.zarr")
    assert dict(resume.system.fft_plan) == pinned


@pytest.mark.parametrize("backend", ["fftw", "mkl"])
def test_an_unknown_backend_is_refused_in_one_line(backend, tmp_path):
    from tests.cli_fork import run_cli_forked

    res = run_cli_forked(*SMOKE, f"results_dir={tmp_path / 'r'}", f"system.fft_backend={backend}")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "system.fft_backend" in res.stderr, res.stderr
    assert not (tmp_path / "r").exists()
