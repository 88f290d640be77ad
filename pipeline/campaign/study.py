"""What a study declares to the campaign engine."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np


@dataclass(frozen=True)
class Variable:
    """One stored variable.

    Parameters
    ----------
    dims : tuple of str
        Its dimensions: case dimensions (these locate a batch's region), then
        any others, written whole. A variable with no case dimension (e.g. a
        calibration computed once) is written whole by whichever batch
        returns it; return it from one batch only.
    dtype : numpy dtype
    units, description : str
        Stored in the variable's attrs.
    reproducible : bool
        False for a wall-clock measurement (a timing): the one kind of value
        a rerun, a resume or another cluster does not give bit for bit.
        Everything else is a function of the config alone.
    """

    dims: tuple
    dtype: Any = np.float32
    units: str = ""
    description: str = ""
    reproducible: bool = True


@dataclass(frozen=True)
class Group:
    """One group of a study whose store is a tree (:attr:`Study.groups`).

    Attributes
    ----------
    coords : dict
        Every coordinate of the group, case dimensions first.
    case_dims : tuple of str
        The dimensions that enumerate its cases; none for a group computed
        once (one batch, whose ``done`` mark is a scalar).
    batch_dim : str or None
        The case dimension batches are cut along.
    variables : dict[str, Variable]
    coord_attrs : dict[str, dict]
        Coordinates whose meaning here is not :data:`pipeline.campaign.coordinates.COORDINATES`' (e.g. ``x`` in
        pixels): ``{name: {"units": ..., "description": ...}}``.
    """

    coords: dict
    case_dims: tuple
    batch_dim: str | None
    variables: dict
    coord_attrs: Mapping = field(default_factory=dict)


#: Key of a batch's region naming its group, for studies with :attr:`Study.groups`.
GROUP = "group"


@dataclass(frozen=True)
class Seeds:
    """The random streams of one batch's cases, all made by the engine.

    Attributes
    ----------
    case : ndarray of numpy.random.SeedSequence
        One per case of the region (shape: the region's case dimensions):
        ``SeedSequence([seed, study id, *case index])``.
    shared : dict[str, ndarray of SeedSequence]
        Per draw the study declares (:attr:`Study.draws`), the same shape,
        equal along the dimensions the draw is shared by: e.g. a screen
        drawn per ``screen`` and seen by every controller of it.

    Indexing (``seeds[0]``, ``seeds.flat``) reads :attr:`case`. A case that
    needs several independent streams spawns them (``SeedSequence.spawn``).
    """

    case: np.ndarray
    shared: Mapping = field(default_factory=dict)

    def __getitem__(self, key):
        return self.case[key]

    @property
    def flat(self):
        return self.case.flat


def _only(parts: list) -> dict:
    return parts[0]


@dataclass(frozen=True)
class SharedArrays:
    """Arrays every batch needs, worth building once, in parallel, before the batches.

    The engine runs ``chunk(cfg, i, cache)`` for ``i < n_chunks`` as dask
    tasks, ``combine`` on the results (in chunk order) in the driver, and
    stores the arrays in the disk cache under ``(name, payload)``, where the
    study's ``setup`` finds them with ``cache.shared(spec, cfg)`` (which builds
    them there, chunk by chunk, when no engine did). A chunk may read the
    sets listed before its own through ``cache.shared``. Interaction matrices
    are the case in point.
    """

    name: str
    payload: Mapping
    n_chunks: int
    chunk: Callable
    combine: Callable

    @classmethod
    def whole(cls, name: str, payload: Mapping, build: Callable) -> "SharedArrays":
        """Arrays built in one task: ``build(cfg, 0, cache)`` returns them (e.g. a calibration)."""
        return cls(name=name, payload=payload, n_chunks=1, chunk=build, combine=_only)


@dataclass(frozen=True)
class Study:
    """A study: its cases, its per-batch computation, its dataset, summary and figures.

    Attributes
    ----------
    name : str
        ``study=<name>`` on the command line.
    schema : type
        Dataclass of its config group (registered in Hydra's ConfigStore).
    coords : callable(cfg) -> dict
        Every coordinate of the dataset, in dimension order; the case
        dimensions come first, in :attr:`case_dims` order.
    case_dims : tuple of str
        The dimensions that enumerate cases.
    batch_dim : str
        The case dimension along which cases are grouped into one task
        (``batch_size`` cases each), e.g. screens of one D/r0, so that the
        core reconstructs them in one batched call.
    variables : callable(cfg) -> dict[str, Variable]
    setup : callable(cfg, cache) -> context
        Heavy objects (models, bases, matrices), built once per worker.
    compute : callable(ctx, cfg, region, seeds) -> dict[str, ndarray]
        Values of every variable over the region ``{dim: slice}`` (each
        variable's shape is its dims restricted to the region); a variable
        may be left out of a batch (e.g. phase maps, kept for the first screen
        only). ``seeds`` (:class:`Seeds`) holds every random stream the
        batch may use; a study never makes seeds of its own.
    summary : callable(xarray.Dataset) -> dict
        ``summary.json``, from the stored data alone.
    figures : callable(xarray.Dataset, pathlib.Path) -> list of paths
        Figures from the stored data alone.
    validate : callable(cfg) -> None, optional
        Raise ``ValueError`` naming the key on an impossible config, before work starts.
    shared : callable(cfg) -> list of SharedArrays, optional
        Heavy arrays to build in parallel before the batches.
    groups : callable(cfg) -> dict[str, Group], optional
        A store that is an xarray DataTree: one :class:`Group` per child
        group (by name), each batched on its own, with its own ``done``.
        Then ``coords``, ``case_dims``, ``batch_dim`` and ``variables`` are
        unused, every region passed to ``compute`` names its group under
        :data:`GROUP`, and ``summary`` and ``figures`` receive the tree.
    prepare : callable(cfg) -> cfg, optional
        Run in the driver before anything else (not with ``figures_only``):
        resolve the study's inputs (e.g. an input file, or one made for the run).
    validate_keys : callable(cfg) -> None, optional
        With ``prepare``: the checks that need no input, run before it (``validate`` then runs after it,
        on the inputs); a study without ``prepare`` has all its checks in ``validate``.
    plan : callable(cfg, stored_attrs) -> dict, optional
        Run in the driver once the executor is connected, before any batch:
        settle what may differ between machines but must not differ within a
        store (e.g. which FFT library runs each length), writing it into
        ``cfg`` that every task receives. Returns string attrs that the store
        records; on a resume ``stored_attrs`` are the store's, so the plan it
        was started with is kept. ``{}`` on a new store.
    draws : dict[str, tuple of str]
        Named random draws shared by cases: ``{name: the case dimensions that
        index it}`` (e.g. ``{"screen": ("screen",)}``: one screen per screen
        index, the same for every controller; ``()``: one draw for all
        cases). Their streams are ``seeds.shared[name]``.
    paper : dict
        What the paper reports for the study (numbers and statements): the
        one copy that the summary's ``paper`` block, the claims' targets and
        the report's experiments read.
    claims : tuple
        The paper's claims the report judges on the study's ``summary.json``
        (:class:`pipeline.claims.Claim`).
    report : callable(summary) -> dict, optional
        What the report shows of a study that has numbers but no paper claim
        to judge (a study beyond the paper): ``{"title", "note", "header",
        "rows"}``, a table built from ``summary.json``, shown without verdicts.
    unhashed : tuple of str
        Dotted config keys (e.g. ``system.fft_plan``) that change no number
        beyond rounding: left out of the store's config hash.
    coord_attrs : dict[str, dict]
        As :attr:`Group.coord_attrs`, for a plain Dataset store.
    fingerprint : callable(cfg) -> dict, optional
        ``{study key: digest}`` for the keys that name input files (e.g. a
        recording): the store's config hash takes the digest of their
        content in place of their path, so a store is never resumed on other
        data and still is when the same data moves.
    """

    name: str
    schema: type
    coords: Callable
    case_dims: tuple
    batch_dim: str
    variables: Callable
    setup: Callable
    compute: Callable
    summary: Callable
    figures: Callable
    validate: Callable | None = None
    shared: Callable | None = None
    groups: Callable | None = None
    prepare: Callable | None = None
    validate_keys: Callable | None = None
    fingerprint: Callable | None = None
    plan: Callable | None = None
    unhashed: tuple = ()
    draws: Mapping = field(default_factory=dict)
    paper: Mapping = field(default_factory=dict)
    claims: tuple = ()
    report: Callable | None = None
    attrs: Mapping = field(default_factory=dict)
    coord_attrs: Mapping = field(default_factory=dict)

    def layout(self, cfg) -> dict:
        """``{group name: Group}``; the root group ``""`` alone for a plain Dataset store."""
        if self.groups is not None:
            return dict(self.groups(cfg))
        return {"": Group(coords=self.coords(cfg), case_dims=tuple(self.case_dims), batch_dim=self.batch_dim,
                          variables=self.variables(cfg), coord_attrs=dict(self.coord_attrs))}
