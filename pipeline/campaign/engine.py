"""The campaign engine: one generic driver for every study.

A run: take the study (the command line resolves its name), validate the
config, lay out (or reopen) the zarr store, cut the case grid into batches
(hyper-rectangles, ``batch_size`` cases along the study's batch dimension),
submit the batches that are not ``done`` as a dask graph, write each result
into its region as it arrives, then write ``summary.json``, the figures and
``config.yaml`` from the stored data alone. It knows no study and no physics:
a study's hooks (``plan``, ``shared``, ``draws``, ...) say what it needs.

Determinism: every random draw comes from the engine's seeds: each case's
``SeedSequence([seed, study id, *case index])``, and each shared draw's
``SeedSequence([seed, study id, draw id, *index along its dims])``; batches
do not depend on the number of workers, so a rerun, a resume or another
cluster gives the same numbers.
"""

from __future__ import annotations

import itertools
import json
import logging
import shutil
import sys
import time
import zlib
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from pipeline.campaign import executor, store
from pipeline.campaign.stamps import config_differences
from pipeline.campaign.cache import DiskCache, worker_context
from pipeline.campaign.lock import ResultsLock
from pipeline.campaign.study import GROUP, Seeds

log = logging.getLogger(__name__)


class CampaignError(RuntimeError):
    """A run that cannot proceed (bad store, missing results); the message is one line."""


def study_id(name: str) -> int:
    """Stable integer id of a study name (its CRC-32)."""
    return zlib.crc32(name.encode())


def case_seeds(seed: int, name: str, region: dict, case_dims, coords, draw: str | None = None,
               dims=None) -> np.ndarray:
    """``SeedSequence([seed, study id, *case index])`` for every case of a region.

    With ``draw`` (a shared draw's name) and its ``dims``: ``SeedSequence([seed,
    study id, draw id, *index along dims])``, equal for cases that differ
    only along the other case dimensions.
    """
    ranges = [range(*region[d].indices(len(coords[d]))) for d in case_dims]
    shape = tuple(len(r) for r in ranges)
    out = np.empty(shape, dtype=object)
    pick = None if draw is None else [list(case_dims).index(d) for d in dims]
    head = [int(seed), study_id(name)] + ([] if draw is None else [study_id(draw)])
    for pos, idx in zip(np.ndindex(*shape), itertools.product(*ranges)):
        key = idx if pick is None else [idx[k] for k in pick]
        out[pos] = np.random.SeedSequence(head + [int(i) for i in key])
    return out


def batch_seeds(study, seed: int, name: str, region: dict, case_dims, coords) -> Seeds:
    """Every stream of one batch: its cases' and those of the study's shared draws."""
    shared = {draw: case_seeds(seed, name, region, case_dims, coords, draw=draw, dims=tuple(dims))
              for draw, dims in dict(study.draws).items()}
    return Seeds(case=case_seeds(seed, name, region, case_dims, coords), shared=shared)


def _check_draws(study, layout: dict) -> None:
    """A shared draw must be indexed by case dimensions of every group (a study's mistake: one line)."""
    for draw, dims in dict(study.draws).items():
        for g in layout.values():
            unknown = [d for d in dims if d not in g.case_dims]
            if unknown:
                raise CampaignError(f"study {study.name}: draw {draw!r} is shared along {unknown}, "
                                    f"not case dimensions {list(g.case_dims)}")


def batches(coords: dict, case_dims, batch_dim: str, batch_size: int) -> list[dict]:
    """Regions ``{dim: slice}``: one case along every case dim but ``batch_dim``."""
    if batch_size < 1:
        raise ValueError(f"study.batch_size: must be >= 1, got {batch_size}")
    axes = []
    for d in case_dims:
        n = len(coords[d])
        step = batch_size if d == batch_dim else 1
        axes.append([slice(i, min(i + step, n)) for i in range(0, n, step)])
    return [dict(zip(case_dims, combo)) for combo in itertools.product(*axes)]


def _plain(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)


def preflight(cfg: DictConfig, study) -> None:
    """Every check of ``cfg`` that needs no input and writes nothing: the seed, the batch size, the executor and
    the study's own (``validate``, or ``validate_keys`` where a ``prepare`` makes the inputs first).

    Raises ``ValueError`` (or the executor's error) naming the key; :func:`run` makes these checks first.
    """
    check_seed(cfg.seed)
    if int(cfg.study.batch_size) < 1:
        raise ValueError(f"study.batch_size: must be >= 1, got {cfg.study.batch_size}")
    executor.check(cfg.executor)
    check = study.validate_keys if study.prepare is not None else study.validate
    if check is not None:
        check(cfg)


def check_seed(seed) -> None:
    """Refuse a ``seed`` NumPy's ``SeedSequence`` cannot take (before anything is built or written)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0 (the root of every random draw), got {seed!r}")


def differing_keys(stored: dict, current: dict) -> list[str]:
    """``key: value there, value here`` for each dotted key whose value differs between two plain configs (a key
    only one of them has included)."""
    return [f"{k}: {a!r} there, {b!r} here" for k, a, b in config_differences(stored, current, missing="<absent>")]


def computation_payload(cfg: DictConfig, study=None) -> dict:
    """The part of the config that determines the numbers (not where or how they run).

    Study keys that name input files are replaced by the study's fingerprint of
    their content, so a store follows its data, not the data's path; the keys
    the study declares :attr:`~pipeline.campaign.study.Study.unhashed` are left out.
    """
    c = _plain(cfg)
    payload = {"study": c["study"], "system": c["system"], "seed": c["seed"]}
    for key in () if study is None else study.unhashed:
        *parents, leaf = key.split(".")
        node = payload
        for p in parents:
            node = node.get(p) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(leaf, None)
    if study is not None and study.fingerprint is not None:
        payload["study"].update(study.fingerprint(cfg))
    return payload


def _todo(layout: dict, batch_size: int) -> list[dict]:
    """Every batch's region; those of a tree's groups name their group under ``GROUP``."""
    out = []
    for gname, g in layout.items():
        for r in batches(g.coords, g.case_dims, g.batch_dim, batch_size):
            out.append({**r, GROUP: gname} if gname else r)
    return out


def run_batch(study, cfg_dict: dict, region: dict) -> dict:
    """Worker task: compute one batch (the study's context is cached per worker).

    ``study`` travels to the worker as pickled by dask: its functions by their
    import path, so any importable study runs, registered or not.
    """
    cfg = OmegaConf.create(cfg_dict)
    ctx = worker_context(study, cfg)
    gname = region.get(GROUP, "")
    g = study.layout(cfg)[gname]
    seeds = batch_seeds(study, cfg.seed, f"{study.name}/{gname}" if gname else study.name, region, g.case_dims,
                        g.coords)
    return study.compute(ctx, cfg, region, seeds)


def run_chunk(study, cfg_dict: dict, spec: int, i: int) -> dict:
    """Worker task: chunk ``i`` of the study's shared array set ``spec`` (earlier sets are in the cache)."""
    cfg = OmegaConf.create(cfg_dict)
    return study.shared(cfg)[spec].chunk(cfg, i, DiskCache(cfg.get("cache_dir")))


def _prepare_shared(study, cfg, cfg_dict, client) -> None:
    """Build the study's shared arrays missing from the disk cache, chunks in parallel."""
    if study.shared is None or not cfg.get("cache_dir"):
        return
    cache = DiskCache(cfg.cache_dir)
    for k, spec in enumerate(study.shared(cfg)):
        if cache.load(spec.name, spec.payload) is not None:
            continue
        t0 = time.perf_counter()
        futures = [client.submit(run_chunk, study, cfg_dict, k, i, pure=False,
                                 key=f"{study.name}-{spec.name}-{k}-{i}") for i in range(spec.n_chunks)]
        cache.put(spec.name, spec.payload, spec.combine(client.gather(futures)))
        log.info("%s: built %s in %.0f s (%d parallel chunks)", study.name, spec.name,
                 time.perf_counter() - t0, spec.n_chunks)


class _Progress:
    """One bar per study over its batches, with an ETA (tqdm) on a terminal; log lines elsewhere.

    Off a terminal (a batch job, CI, a pipe) a record is logged at most every
    ``interval`` seconds, and at the last batch, so that a log stays short.
    """

    def __init__(self, total: int, enabled: bool, label: str, interval: float = 30.0):
        self.total, self.n, self.enabled, self.label, self.interval = total, 0, enabled, label, interval
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=label, unit="batch", file=sys.stderr, dynamic_ncols=True)

    def step(self):
        self.n += 1
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(1)
            if self.n == self.total:
                self.bar.close()
            return
        t = time.perf_counter()
        if t - self.last < self.interval and self.n < self.total:
            return
        self.last, el = t, t - self.t0
        eta = el / self.n * (self.total - self.n)
        log.info("%s: %d/%d batches (%.0f%%), %.0f s elapsed, ETA %.0f s", self.label, self.n, self.total,
                 100.0 * self.n / max(self.total, 1), el, eta)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def fresh_dirs(out: Path) -> list[Path]:
    """The folders ``out.mkdir(parents=True)`` would create, deepest first."""
    made, p = [], out.resolve()
    while not p.exists():
        made.append(p)
        p = p.parent
    return made


def remove_if_empty(dirs: list[Path]) -> None:
    for d in dirs:
        try:
            d.rmdir()
        except OSError:
            return


def _expected(layout: dict) -> dict:
    return {g: list(grp.variables) + [store.DONE] for g, grp in layout.items()}


def _unreadable(path: Path, exc: BaseException) -> CampaignError:
    return CampaignError(f"results_dir: {path} is not a readable results store ({store.why(exc)}); "
                         "delete it and rerun")


def _checked_store(path: Path, layout: dict | None, batch_size: int, repair: bool) -> None:
    """Refuse a damaged store in one line (or, with ``repair``, reset the cases it lost)."""
    expected = None if layout is None else _expected(layout)
    try:
        damage = store.inspect(path, expected)
    except Exception as exc:   # noqa: BLE001 -- unreadable root metadata: nothing to repair from
        raise _unreadable(path, exc) from None
    if not damage:
        return
    more = f" (and {len(damage) - 1} more)" if len(damage) > 1 else ""
    if not repair or layout is None:
        how = ("rerun the campaign (without figures_only) with repair=true to recompute what it lost"
               if layout is None else "rerun with repair=true to recompute what it lost")
        raise CampaignError(f"results_dir: {path} is damaged: {damage[0]}{more}; {how}, or delete it")
    n = store.repair(path, damage, layout, batch_size)
    left = store.inspect(path, expected)
    if left:
        raise CampaignError(f"results_dir: {path} could not be repaired: {left[0]}; delete it and rerun")
    log.warning("repair: %s: %d damaged piece(s) (%s%s); %d computed case(s) will be recomputed",
                path, len(damage), damage[0], more, n)


class _RunLog:
    """``results_dir/run.log``: the run's log records, appended (a resumed run continues it)."""

    def __init__(self, out: Path):
        self.handler = logging.FileHandler(out / "run.log")
        self.handler.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))

    def __enter__(self):
        logging.getLogger().addHandler(self.handler)
        return self

    def __exit__(self, *exc):
        logging.getLogger().removeHandler(self.handler)
        self.handler.close()
        return False


def run(cfg: DictConfig, study, client=None, cluster=None) -> Path:
    """Run (or resume) ``study``'s campaign as ``cfg`` configures it; returns its results folder.

    ``study`` is a :class:`~pipeline.campaign.study.Study`; the command line
    resolves ``study=<name>`` to one (:func:`studies.resolve`).

    Everything that can be checked from the config, the executor and an
    existing store is checked before anything is written, so a run that fails
    that early leaves ``results_dir`` as it found it. Once the store exists, a
    failure or an interrupt leaves it resumable: rerun the same command.

    ``client``: a connected dask client to run on (``study=all`` shares one
    cluster between its studies, so that workers keep what they built);
    by default the run connects to ``cfg.executor`` and closes it at the end.
    ``cluster``: the client's cluster, when there is one (its SLURM job ids go
    into the store's provenance).
    """
    if cfg.study.name != study.name:
        raise ValueError(f"study: the config is study {cfg.study.name!r}'s, the study {study.name!r}")
    out = Path(cfg.results_dir)
    path = out / "data.zarr"
    if cfg.figures_only:
        if not path.exists():
            raise CampaignError(f"figures_only: no store at {path}")
        with ResultsLock(out):
            _checked_store(path, None, 1, repair=False)
            finish(study, path, out, cfg, write_config=False)
        return out

    executor.reset_own_peak_rss()   # the store records this run's peak, not that of earlier studies in this process
    preflight(cfg, study)
    if study.prepare is not None:
        cfg = study.prepare(cfg)
        if study.validate is not None:
            study.validate(cfg)
    batch_size = int(cfg.study.batch_size)
    layout = study.layout(cfg)
    _check_draws(study, layout)
    payload = computation_payload(cfg, study)
    digest = store.config_hash(payload)
    todo = _todo(layout, batch_size)

    fresh = fresh_dirs(out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        with ResultsLock(out):
            if path.exists():
                todo = _resumable(path, digest, layout, todo, batch_size, bool(cfg.get("repair", False)), payload)
            started = store.now()
            own = None
            if todo and client is None:
                own, cluster = executor.connect(cfg.executor, out)   # before the store: a bad executor makes none
                client = own
            elif todo:
                executor.reset_peak_rss(client)
            try:
                planned = _plan(study, cfg, path) if todo else {}
                if not path.exists():
                    _create(study, cfg, out, path, layout, digest, batch_size, planned, payload)
                fresh = []                                          # from here on the folder is the store's
                with _RunLog(out):
                    if todo:
                        # Each run that computes is one entry of ``runs``, its end added when it finishes: the
                        # report sums their times (an interrupted run's, never ended, is counted as such), and
                        # a resume with nothing left to do leaves every time as it was.
                        runs = store.runs(path)
                        run = {"start": started, "batches": len(todo), "git_describe": store.git_describe()}
                        store.update_attrs(path, runs=json.dumps(runs + [run]))
                        _compute(study, cfg, path, todo, layout, client)
                        run["end"] = store.now()
                        store.update_attrs(path, peak_rss_mib=json.dumps(executor.peak_rss(client)),
                                           runs=json.dumps(runs + [run]), end_time=run["end"],
                                           **executor.provenance(cluster))
                    complete = finish(study, path, out, cfg)
                    if complete:
                        store.consolidate(path)                     # the last write: plain readers open it
            finally:
                if own is not None:
                    executor.close(own, cluster)
    finally:
        remove_if_empty(fresh)
    return out


def _plan(study, cfg, path: Path) -> dict:
    """The study's plan (:attr:`~pipeline.campaign.study.Study.plan`): attrs to store, kept on resume.

    A resumed store hands the plan it was started with back to the study, and
    records the plan the run goes on with.
    """
    if study.plan is None:
        return {}
    stored = store.read_attrs(path) if path.exists() else {}
    attrs = dict(study.plan(cfg, stored))
    if path.exists() and attrs:
        store.update_attrs(path, **attrs)
    return attrs


def _resumable(path: Path, digest: str, layout: dict, todo: list, batch_size: int, repair: bool,
               payload: dict) -> list:
    """The batches of ``todo`` an existing store still lacks, once it is known to be this run's and sound."""
    try:
        attrs = store.read_attrs(path)
    except Exception as exc:  # noqa: BLE001 -- an unreadable store is refused, not overwritten
        raise _unreadable(path, exc) from None
    if attrs.get("config_hash") != digest:
        why = _what_differs(attrs, payload, digest)
        raise CampaignError(f"results_dir: {path} holds a different configuration ({why}); "
                            "use another results_dir or delete it")
    _checked_store(path, layout, batch_size, repair)
    store.unconsolidate(path)   # sound and ours: it is about to change (a refused store is left as it was)
    n = store.remove_partial_writes(path)
    if n:
        log.info("%s: removed %d partial chunk write(s) of an interrupted run", path, n)
    done = {g: store.done_mask(path, g) for g in layout}
    todo = [r for r in todo
            if not done[r.get(GROUP, "")][tuple(r[d] for d in layout[r.get(GROUP, "")].case_dims)].all()]
    log.info("resuming %s: %d batches left", path, len(todo))
    return todo


def _what_differs(attrs: dict, payload: dict, digest: str) -> str:
    """The keys that make a store another configuration's, as far as its recorded payload tells."""
    try:
        keys = differing_keys(json.loads(attrs["computation"]), json.loads(json.dumps(payload, default=str)))
    except (KeyError, TypeError, ValueError):   # a store written before the payload was recorded
        keys = []
    if not keys:
        return f"hash {attrs.get('config_hash')} != {digest}"
    more = f"; and {len(keys) - 3} more" if len(keys) > 3 else ""
    return "; ".join(keys[:3]) + more


def _create(study, cfg, out: Path, path: Path, layout: dict, digest: str, batch_size: int,
            planned: dict, payload: dict) -> None:
    """Write the empty store under a temporary name, then rename it: a store exists whole or not at all."""
    attrs = store.provenance(OmegaConf.to_yaml(cfg, resolve=True))
    # the payload itself too: a rerun of another configuration is told which keys differ
    attrs.update(study=study.name, config_hash=digest, scale=cfg.scale.name, **dict(study.attrs),
                 computation=json.dumps(payload, sort_keys=True, default=str))
    attrs.update(planned)
    tmp = out / "data.zarr.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    if study.groups is None:
        g = layout[""]
        store.create(tmp, g.coords, g.variables, g.case_dims, g.batch_dim, batch_size, attrs, g.coord_attrs)
    else:
        store.create_tree(tmp, layout, batch_size, attrs)
    tmp.rename(path)


def _compute(study, cfg, path, todo, layout, client):
    from dask import delayed
    from dask.distributed import as_completed

    dims_of = {g: {k: v.dims for k, v in grp.variables.items()} for g, grp in layout.items()}
    cfg_dict = _plain(cfg)
    with executor.one_line_failures(cfg.executor, path):
        _prepare_shared(study, cfg, cfg_dict, client)
        tasks = [delayed(run_batch, pure=False)(study, cfg_dict, region,
                                                dask_key_name=f"{study.name}-batch-{i}")
                 for i, region in enumerate(todo)]
        futures = client.compute(tasks)
        region_of = {f.key: r for f, r in zip(futures, todo)}
        bar = _Progress(len(todo), bool(cfg.progress), study.name, float(cfg.get("progress_interval", 30.0)))
        opened = {}   # the store's arrays, opened once for every batch of this run
        try:
            for fut in as_completed(futures):
                values = fut.result()
                region = region_of[fut.key]
                gname = region.get(GROUP, "")
                unknown = set(values) - set(dims_of[gname])
                if unknown:
                    raise CampaignError(f"study {study.name}: compute returned undeclared variables "
                                        f"{sorted(unknown)}")
                store.write_region(path, region, values, dims_of[gname], layout[gname].case_dims, gname, opened)
                fut.release()   # stored: the worker may drop the batch's result
                bar.step()
        finally:
            bar.close()


def finish(study, path: Path, out: Path, cfg: DictConfig, write_config: bool = True) -> bool:
    """Summary, figures and config.yaml from the stored data alone; True when every case is computed."""
    # Summaries and figures need the data whole; it is small: read here, not in tasks sent to the workers
    # (dask's default scheduler while a client is open), which cost seconds for a store of kilobytes.
    ds = (store.open_dataset(path) if study.groups is None else store.open_tree(path)).load(scheduler="synchronous")
    nodes = [ds] if study.groups is None else [n.dataset for n in ds.subtree if store.DONE in n.dataset]
    done = np.concatenate([np.ravel(n[store.DONE].values) for n in nodes])
    if not done.all():
        log.warning("%s: %d of %d cases not computed yet", path, int((done == 0).sum()), done.size)
    summary = study.summary(ds)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n")
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    study.figures(ds, figdir)
    if write_config:
        (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return bool(done.all())
