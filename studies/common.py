"""What several study declarations share: screen-study checks, the system with its cached matrices, FFT hooks.

The physics is in :mod:`pipeline.system`; this module only ties it to the
engine (shared arrays through the disk cache, the FFT plan hook).
"""

from __future__ import annotations

from functools import partial

from omegaconf import OmegaConf

from pipeline.campaign.study import SharedArrays
from pipeline.optics.mask import MASKS
from pipeline.reconstruct.registry import SOLVER_NAMES, check_names, parse
from studies.fft_plan import study_hooks
from pipeline.system import (MATRIX_CHUNKS, build_system, combine_matrix_chunks, fft_lengths, linear_matrix_kind,
                             has_reconstructor, matrix_chunk, matrix_kinds, matrix_payload,
                             plain_config, validate_system)


#: The solvers beyond the paper's GS (:data:`pipeline.reconstruct.registry.SOLVER_NAMES`): every study with
#: ``study.reconstructors`` accepts them by name, run at the study's GS budget in iteration-equivalents; in no
#: default list (the paper's sets are unchanged).
SOLVER_RECONSTRUCTORS = SOLVER_NAMES


def check_positive(s, *keys) -> None:
    """Refuse, naming ``study.<key>``, any of ``keys`` that is not > 0 (a D/r0, an amplitude)."""
    for key in keys:
        if not s[key] > 0:
            raise ValueError(f"study.{key}: must be > 0, got {s[key]!r}")


def validate_screen_study(s) -> None:
    """Refuse impossible ``d_over_r0`` / ``n_screens`` / ``record_at`` of a screen study's config."""
    if not s.d_over_r0 or min(s.d_over_r0) <= 0 or len(set(s.d_over_r0)) != len(s.d_over_r0):
        raise ValueError("study.d_over_r0: needs distinct values > 0")
    if s.n_screens < 1:
        raise ValueError(f"study.n_screens: must be >= 1, got {s.n_screens}")
    if not s.record_at or min(s.record_at) < 1:
        raise ValueError("study.record_at: needs iterations >= 1")


def reconstructors(cfg, names) -> list:
    """The reconstructors a study runs: ``study.reconstructors``, or (null) each of ``names`` the mask has.

    ``names`` is the study's full list, in its order (its default on the
    4-sided pyramid is unchanged by the other masks' reconstructors).
    """
    kind = cfg.system.mask.kind
    chosen = cfg.study.get("reconstructors")
    if chosen is None:
        return [r for r in names if has_reconstructor(kind, r)]
    return list(chosen)


def uses_modulated(cfg, names) -> bool:
    """Whether the run's reconstructors (of the study's ``names``) include the modulated PWFS's."""
    return "modulated" in reconstructors(cfg, names)


def validate_reconstructors(cfg, names, with_budget: bool = False) -> None:
    """Refuse, naming ``study.reconstructors``, a repeated or unknown one (of the study's ``names`` and the
    solvers beyond GS) or one the mask has not; ``with_budget``: budgeted names carry their budget
    (``gs_unwrap_25``, ``raar_200``)."""
    chosen = cfg.study.get("reconstructors")
    if chosen is None:
        return
    bases = dict.fromkeys([parse(n)[0] for n in names] + list(SOLVER_RECONSTRUCTORS))
    check_names(chosen, cfg.system.mask.kind, "study.reconstructors", allowed=bases, with_budget=with_budget)


def _system_lengths(cfg) -> dict:
    return fft_lengths(cfg.system)


#: ``Study(..., **FFT_HOOKS)``: ``system.fft_backend=auto`` plans the system's FFT lengths.
FFT_HOOKS = study_hooks(_system_lengths)


def with_mask(system, mask: dict):
    """``system`` (a config node) with ``system.mask`` replaced by ``mask`` (a plain mapping)."""
    out = OmegaConf.create(OmegaConf.to_container(system, resolve=True))
    out.mask = OmegaConf.merge(out.mask, mask)
    return out


def validate_masks(cfg) -> None:
    """Refuse ``study.masks`` (a study of several masks) with no, repeated or unknown kinds, or an impossible
    system for one of them."""
    masks = cfg.study.masks
    if not masks or len(set(masks)) != len(masks):
        raise ValueError("study.masks: needs distinct mask kinds")
    for kind in masks:
        if kind not in MASKS:
            raise ValueError(f"study.masks: unknown mask {kind!r}; choose from {sorted(MASKS)}")
        validate_system(mask_system(cfg, kind))


def mask_system(cfg, kind: str):
    """``cfg.system`` with ``system.mask.kind = kind`` (the mask's parameters as configured)."""
    return with_mask(cfg.system, {"kind": kind})


def mask_cfg(cfg, kind: str):
    """``cfg`` with its system's mask kind ``kind``."""
    c = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    c.system = mask_system(cfg, kind)
    return c


class MaskSystems:
    """A study's systems, one per mask kind (``systems[kind]``), built on first use in the worker."""

    def __init__(self, cfg, cache):
        self.cfg, self.cache, self._built = cfg, cache, {}

    def __getitem__(self, kind: str):
        if kind not in self._built:
            self._built[kind] = system_of(mask_cfg(self.cfg, kind), self.cache)
        return self._built[kind]


def mask_matrices(cfg) -> list:
    """The interaction matrices of every mask of ``study.masks`` (``Study.shared``)."""
    return [spec for kind in cfg.study.masks for spec in interaction_matrices(mask_cfg(cfg, kind))]


def _chunk(cfg, i, cache, kind, n_chunks, modulated, mask):
    # The engine hands every chunk the study's config: a study of several masks (sensors) names the
    # chunk's own mask, which then replaces the config's.
    system = cfg.system if plain_config(cfg.system.mask) == mask else with_mask(cfg.system, mask)
    return matrix_chunk(system, kind, i, n_chunks, modulated)


def matrix_spec(cfg, kind: str, modulated: bool = False) -> SharedArrays:
    """Interaction matrix ``kind`` of ``cfg.system`` (its mask included) as a shared array (parallel chunks)."""
    # The model's own matrix is cheap: one chunk, built where it is needed.
    n = 1 if kind == "npwfs-zernike-on-model" else min(MATRIX_CHUNKS, int(cfg.system.n_modes))
    return SharedArrays(name="interaction-matrix", payload=matrix_payload(cfg.system, kind), n_chunks=n,
                        chunk=partial(_chunk, kind=kind, n_chunks=n, modulated=modulated,
                                      mask=plain_config(cfg.system.mask)),
                        combine=combine_matrix_chunks)


def interaction_matrices(cfg, modulated: bool = False) -> list[SharedArrays]:
    """The interaction matrices a study needs (``Study.shared``), built before the batches."""
    return [matrix_spec(cfg, k, modulated) for k in matrix_kinds(cfg.system, modulated)]


def system_of(cfg, cache, with_linear: bool = True, with_modulated: bool = False):
    """:func:`pipeline.system.build_system` of ``cfg.system``, its matrices from the engine's shared arrays."""
    def matrices(kind):
        return cache.shared(matrix_spec(cfg, kind, with_modulated), cfg)

    return build_system(cfg.system, matrices, with_linear=with_linear, with_modulated=with_modulated)


# -- a mask's own values of a study key (study.mask_<key>: {kind: value}) -----------------------------

def per_mask(s, key: str) -> dict:
    """``study.<key>`` ({mask kind: value}), each kind a known mask (refused naming ``study.<key>.<kind>``)."""
    out = dict(s.get(key) or {})
    for kind in out:
        if kind not in MASKS:
            raise ValueError(f"study.{key}.{kind}: unknown mask; choose from {sorted(MASKS)}")
    return out


def check_amplitudes(values, key: str) -> None:
    """Refuse, naming ``key``, amplitudes (rad rms) that are not distinct, increasing and > 0."""
    a = [float(v) for v in values] if values is not None else []
    if not a or min(a) <= 0 or len(set(a)) != len(a) or a != sorted(a):
        raise ValueError(f"{key}: needs distinct increasing amplitudes > 0 (rad rms)")


def amplitudes_of(cfg, kind: str) -> list:
    """The amplitudes (rad rms) mask ``kind`` is measured at: ``study.mask_amplitudes.<kind>``, else
    ``study.amplitudes``."""
    own = (cfg.study.get("mask_amplitudes") or {}).get(kind)
    return [round(float(a), 6) for a in (cfg.study.amplitudes if own is None else own)]


def noise_rms_of(cfg, kind: str) -> float:
    """The noise part's screen rms (rad) for mask ``kind``: ``study.mask_noise_rms.<kind>``, else
    ``study.noise_rms``."""
    return float((cfg.study.get("mask_noise_rms") or {}).get(kind, cfg.study.noise_rms))


__all__ = ["FFT_HOOKS", "interaction_matrices", "matrix_spec", "system_of", "validate_screen_study",
           "linear_matrix_kind", "reconstructors", "uses_modulated", "validate_reconstructors", "with_mask",
           "SOLVER_RECONSTRUCTORS", "validate_masks", "mask_system", "mask_cfg", "MaskSystems",
           "mask_matrices", "check_positive", "per_mask", "check_amplitudes", "amplitudes_of", "noise_rms_of"]
