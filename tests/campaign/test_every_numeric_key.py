"""Every numeric key of every schema, given values out of its range, is refused before any work, naming it.

A property test over the schemas (study, system, executor) of every study: each int key gets -1 and -1e9, each
float key those and NaN, and :func:`pipeline.campaign.engine.preflight` (the checks :func:`~pipeline.campaign.
engine.run` makes first, before anything is built or written) must refuse the config with a message naming the
key. A key that any value fits (an angle) is listed, with why; a key read only in a context (a Zernike dot's
keys, SLURM's) is tried in that context. The command line's one-line refusal and its empty results folder are
``test_bad_input.py``'s.
"""

import math

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf, open_dict

from pipeline.campaign.engine import preflight
from pipeline.config import register
from studies import REGISTRY

#: Keys every value of which is valid: directions (degrees or radians: any turn is one).
ANY_VALUE = {"system.pupil.vane_angle_deg", "system.pupil.gradient_angle_deg", "study.dm.rotation",
             "study.registration.error_rotation", "study.loop.wind_direction",
             "study.synthetic.pupil.vane_angle_deg", "study.synthetic.pupil.gradient_angle_deg"}
#: Keys whose range does not start at 0: the values tried instead (a bright rim's -1 is a dark one).
TRIALS = {"study.synthetic.pupil.rim": (-1.5, -1e9, math.nan)}
#: Keys read only where another key makes them count: the overrides that do.
CONTEXT = {"system.mask.theta": ("system.mask.kind=zernike",), "system.mask.dot_diameter": ("system.mask.kind=zernike",),
           **{f"executor.{k}": ("executor=slurm",) for k in ("jobs", "cores", "processes", "death_timeout")}}


def _leaves(node, prefix):
    for k, v in node.items():
        if OmegaConf.is_dict(v):
            yield from _leaves(v, f"{prefix}{k}.")
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            yield f"{prefix}{k}", v


def _cases():
    register(REGISTRY.values())
    GlobalHydra.instance().clear()
    out, seen = [], set()
    with initialize_config_module(config_module="conf", version_base="1.3"):
        for name in REGISTRY:
            base = compose(config_name="config", overrides=[f"study={name}", "scale=smoke"])
            for section in ("study", "system", "executor"):
                for key, value in _leaves(base[section], f"{section}."):
                    if key in ANY_VALUE or (section != "study" and key in seen):
                        continue
                    seen.add(key)
                    trials = TRIALS.get(key) or ((-1, -1e9) if isinstance(value, int) else (-1.0, -1e9, math.nan))
                    for trial in trials:
                        out.append((name, key, trial, type(value)))
    GlobalHydra.instance().clear()
    return out


CASES = _cases()


def _config(study, key, trial, kind):
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"study={study}", "scale=smoke", *CONTEXT.get(key, ())])
    GlobalHydra.instance().clear()
    with open_dict(cfg):
        OmegaConf.update(cfg, key, kind(trial) if kind is int else float(trial), merge=False)
    return cfg


def test_the_property_covers_every_schema():
    keys = {key for _, key, _, _ in CASES}
    assert len(keys) > 90 and {"seed", "system.wavelength", "study.d_over_r0", "executor.n_workers"} - keys == {"seed"}
    assert len(CASES) > 250


@pytest.mark.parametrize("study, key, trial, kind", CASES, ids=[f"{s}:{k}={t}" for s, k, t, _ in CASES])
def test_an_out_of_range_value_is_refused_naming_its_key(study, key, trial, kind):
    cfg = _config(study, key, trial, kind)
    with pytest.raises(ValueError) as exc:
        preflight(cfg, REGISTRY[study])
    line = str(exc.value)
    assert key in line and "\n" not in line.strip(), line


@pytest.mark.parametrize("seed", [-1, -(2**40)])
def test_a_negative_seed_is_refused(seed):
    cfg = _config("convergence", "study.n_screens", 2, int)
    cfg.seed = seed
    with pytest.raises(ValueError, match="^seed: must be an integer >= 0"):
        preflight(cfg, REGISTRY["convergence"])
