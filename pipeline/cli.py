"""Command line: ``python -m pipeline study=<name> scale=<smoke|quick|paper> ...`` (Hydra).

``--help`` (``-h``) prints :func:`help_text`: the studies, scales, systems, executors and the commands
(:data:`COMMANDS`: ``report``, ``collect``, ``keys``), read from the code and ``conf/``; ``--hydra-help`` is
Hydra's own.

Bad input ends the run with one line on stderr naming the key or file and
exit status 2 (the full traceback with ``HYDRA_FULL_ERROR=1``): unknown
keys, options and wrong types at composition, before any work starts, then
impossible values, executors and stores before anything is written. Ctrl-C
(SIGINT) or SIGTERM stops a run within seconds with exit status 130 and a
resumable store: rerun the same command to continue it.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import warnings
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, open_dict

from pipeline.config import register
from studies import REGISTRY

log = logging.getLogger("pipeline")
register(REGISTRY.values())


def _fail(message: str, status: int = 2) -> None:
    sys.stderr.write(f"error: {message}\n")
    sys.stderr.flush()
    sys.exit(status)


class SweepJobError(RuntimeError):
    """A job of a sweep on SLURM (Hydra's submitit launcher) that failed: its one-line reason.

    Raised, not an exit status, so that submitit hands it back to the sweep's
    driver (a job's exit leaves the driver nothing to read where Slurm keeps
    no accounting).
    """


def _stop(message: str, status: int = 2) -> None:
    """End the run with ``message``: one line and ``status``, or, inside a submitit job, :class:`SweepJobError`."""
    if os.environ.get("SUBMITIT_FOLDER"):
        raise SweepJobError(f"{message} (exit status {status})") from None
    _fail(message, status)


def _run_all(cfg: DictConfig, root: Path) -> None:
    """``study=all``: compose and run every study with the same overrides, one folder each."""
    from hydra import compose

    from pipeline.campaign import executor
    from pipeline.campaign.engine import fresh_dirs, remove_if_empty, run

    overrides = [o for o in HydraConfig.get().overrides.task
                 if not o.split("=", 1)[0].lstrip("+~") in ("study", "results_dir", "cache_dir")]
    cache = cfg.cache_dir or str(root / ".cache")
    subs = [compose(config_name="config", overrides=overrides + [f"study={name}", f"results_dir={root / name}",
                                                                 f"cache_dir={cache}"]) for name in REGISTRY]
    client = cluster = None
    if not cfg.figures_only:
        # One cluster for every study: its workers keep the models, bases and matrices they built
        # (per-process caches keyed by config), and nine cluster start-ups become one.
        executor.check(cfg.executor)
        fresh = fresh_dirs(root)
        root.mkdir(parents=True, exist_ok=True)   # executor=slurm keeps its job list and logs there
        try:
            client, cluster = executor.connect(cfg.executor, root)
        except BaseException:
            remove_if_empty(fresh)   # a refused executor leaves no folder, as a single run's does
            raise
    try:
        for name, sub in zip(REGISTRY, subs):
            log.info("study %s -> %s", name, root / name)
            run(sub, REGISTRY[name], client=client, cluster=cluster)
    finally:
        if client is not None:
            executor.close(client, cluster)
    from pipeline.report.render import build

    html_path, _ = build(root)
    log.info("report: %s (one self-contained file: open it in a browser) and report.md", html_path)


def _terminate(signum, frame):
    raise KeyboardInterrupt


@hydra.main(config_path="pkg://conf", config_name="config", version_base="1.3")
def _main(cfg: DictConfig) -> None:
    from pipeline.campaign.engine import CampaignError, run
    from pipeline.campaign.executor import ExecutorError
    from pipeline.campaign.lock import LockedError
    from studies import resolve

    # A multirun job writes under its own sweep folder; a single run where results_dir says.
    hc = HydraConfig.get()
    root = Path(hc.runtime.output_dir) if hc.mode == RunMode.MULTIRUN else Path(cfg.results_dir)
    with open_dict(cfg):
        cfg.results_dir = str(root)
        if cfg.cache_dir is None:
            cfg.cache_dir = str(root / ".cache")
    signal.signal(signal.SIGTERM, _terminate)   # a batch system's stop is a Ctrl-C
    try:
        if cfg.study.name == "all":
            _run_all(cfg, root)
        else:
            out = run(cfg, resolve(cfg.study.name))
            log.info("results in %s", out)
    except KeyboardInterrupt:
        # A zarr read cut short leaves an un-awaited coroutine that Python reports when it collects it at
        # exit (two more lines on stderr, seen under load): the interruption is the one thing to say.
        warnings.filterwarnings("ignore", message="coroutine .* was never awaited", category=RuntimeWarning)
        _stop(f"interrupted; what was computed is stored in {root}: rerun the same command to resume", 130)
    except (ValueError, CampaignError, ExecutorError, LockedError, OSError) as exc:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        _stop(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)


def _one_line(exc: BaseException, overrides: list[str]) -> str:
    """Hydra's composition error as one line naming the key (or the group, or the override)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import MissingConfigException, OverrideParseException
    from omegaconf.errors import OmegaConfBaseException

    chain, e = [], exc
    while e is not None and len(chain) < 10:
        chain.append(e)
        e = e.__cause__ or e.__context__
    for e in chain:
        if isinstance(e, MissingConfigException) and "/" in str(e.missing_cfg_file or ""):
            group, name = e.missing_cfg_file.rsplit("/", 1)
            options = [o for o in (e.options or []) if not o.endswith("_schema")]
            return f"{group}: unknown option {name!r}" + (f"; choose from {', '.join(options)}" if options else "")
    for e in chain:
        if isinstance(e, OmegaConfBaseException) and getattr(e, "full_key", None):
            return f"{e.full_key}: {str(getattr(e, 'msg', None) or e).splitlines()[0]}"
    if any(isinstance(e, OverrideParseException) for e in chain):
        for o in overrides:
            try:
                OverridesParser.create().parse_overrides([o])
            except OverrideParseException as bad:
                return f"{o.split('=', 1)[0]}: cannot parse the override {o!r} ({str(bad).splitlines()[0]})"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _precheck(argv: list[str]) -> tuple[str | None, DictConfig | None]:
    """Compose the config as Hydra will: the one-line reason it cannot be (or None), and the config.

    Hydra's own report of a composition error spans several lines; this one
    names the key. Hydra's flags (``-m``, ``--cfg``, ...) and ``hydra.*``
    overrides are left to Hydra (then no config either).
    """
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    if any(a.startswith("-") for a in argv) or os.environ.get("HYDRA_FULL_ERROR") == "1":
        return None, None
    overrides = [a for a in argv if not a.split("=", 1)[0].lstrip("+~").startswith("hydra.")]
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(config_module="conf", version_base="1.3"):
            cfg = compose(config_name="config", overrides=overrides)
    except Exception as exc:   # noqa: BLE001 -- whatever Hydra or OmegaConf raise is the user's input
        return _one_line(exc, overrides), None
    finally:
        GlobalHydra.instance().clear()
    return None, cfg


def _start_workers_early(cfg: DictConfig | None) -> None:
    """Start the local workers' forkserver now if the run will fork its workers from one.

    Its imports then overlap the driver's (:func:`pipeline.campaign.workers.start_forkserver`).
    """
    if cfg is None or cfg.figures_only:
        return
    ex = cfg.executor
    if ex.get("name") == "local" and ex.get("start_method") == "forkserver":
        from pipeline.campaign.executor import check
        from pipeline.campaign.workers import start_forkserver

        try:
            check(ex)
        except ValueError:
            return   # refused with its one line by the run itself
        start_forkserver()


#: ``python -m pipeline <command> key=value ...``: stages that read results (or the schemas), not Hydra runs.
COMMANDS = {"report": ("results_dir", "readme", "docs", "publish", "compare"), "collect": ("results_dir",),
            "keys": ("out",),
            "reconstruct": ("frames", "recording", "system", "dark", "reference", "solver", "budget", "read_noise",
                            "out", "cache_dir")}
#: The key a command cannot do without.
REQUIRED = {"report": ("results_dir",), "collect": ("results_dir",), "reconstruct": ("frames", "out")}
#: What ``--help`` shows as each command key's value, and what each command does.
_VALUES = {"results_dir": "PATH", "readme": "README.md", "docs": "PAGE.md", "publish": "DIR", "compare": "PATH2",
           "out": "PATH", "frames": "CUBE.fits", "recording": "DIR", "system": "NAME|PATH.yaml", "dark": "DARK.fits",
           "reference": "REF.fits", "solver": "gs", "budget": "200", "read_noise": "0", "cache_dir": "DIR"}
_WHAT = {
    "report": "report.html (one self-contained file) and report.md from what is stored under PATH (any depth); "
              "readme= also rewrites the README's claims table, docs= the generated tables of a page "
              "(docs/solvers.md's 'which solver when'), publish= copies report.md and its figures into DIR, "
              "compare= shows each claim's verdict beside its verdict in PATH2 (e.g. paper scale beside quick)",
    "collect": "a multirun's jobs (PATH: its multirun folder) combined into PATH/sweep.zarr, one dimension per "
               "swept key",
    "keys": "the key reference (docs/keys.md: every key with its type, default, unit and per-scale values) on "
            "stdout, or written to PATH",
    "reconstruct": "a FITS cube of detector frames reconstructed by a solver (GS by default) through a bench "
                   "recording's calibrated model (recording=) or a system's (system=, with an optional dark and "
                   "flat-wavefront reference frame): each frame's phase and certificate in out=PATH (phases.fits, "
                   "reconstruction.zarr, reconstruction.png, summary.json); docs/command-line.md",
}


def _usage(name: str) -> str:
    """``report results_dir=PATH [readme=README.md] [publish=DIR]``: a command and its keys, from :data:`COMMANDS`."""
    args = [f"{k}={_VALUES.get(k, 'VALUE')}" if k in REQUIRED.get(name, ()) else f"[{k}={_VALUES.get(k, 'VALUE')}]"
            for k in COMMANDS[name]]
    return " ".join([name] + args)


def help_text() -> str:
    """What ``--help`` (``-h``) prints: the usage, then the studies, scales, systems, executors, experiments,
    run-wide keys and commands, read from :data:`studies.REGISTRY`, the schemas and the options in ``conf/``."""
    import textwrap

    from pipeline.config import Config, ScaleConfig
    from pipeline.report.keys import default_options, descriptions, options, study_summary

    picked = default_options()

    def entries(items: dict, width: int = 24) -> list[str]:
        out = []
        for name, text in items.items():
            lines = textwrap.wrap(text, 116 - width, break_long_words=False, break_on_hyphens=False) or [""]
            out.append(f"  {name:<{width - 2}}{lines[0]}".rstrip())
            out += [" " * width + line for line in lines[1:]]
        return out

    def section(title: str, group: str) -> list[str]:
        default = f"; default {picked[group]}" if group in picked else ""
        return ["", f"{title} ({group}=NAME{default}):"]

    def first(items: dict, name) -> dict:   # the default option first
        return {k: items[k] for k in sorted(items, key=lambda k: k != name)}

    prog = "python -m pipeline"
    lines = [f"usage: {prog} study=NAME [scale=NAME] [system=NAME] [executor=NAME] [key=value ...]",
             f"       {prog} -m study=NAME key=A,B [key=value ...]    (a sweep: one job per combination)"]
    lines += [f"       {prog} {_usage(name)}" for name in COMMANDS]
    lines += ["", "Gerchberg-Saxton reconstruction of non-modulated pyramid wavefront sensor signals: each study a",
              "campaign run as a dask graph into a resumable zarr store, with its figures and summary."]
    lines += section("studies", "study")
    lines += entries({**{name: study_summary(study) for name, study in REGISTRY.items()},
                      "all": "every study in turn, one folder each under results_dir, on one cluster"})
    lines += section("scales", "scale")
    lines[-1] += " " + ", ".join(options("scale"))
    lines += textwrap.wrap(ScaleConfig.__doc__.strip() + " Per-study sizes: conf/study_scale/<study>_<scale>.yaml "
                           "(docs/keys.md shows them).", 114, initial_indent="  ", subsequent_indent="  ")
    lines += section("systems", "system") + entries(first(options("system"), picked.get("system")))
    lines += section("executors", "executor") + entries(first(options("executor"), picked.get("executor")))
    lines += ["", "experiments (+experiment=NAME, with -m; docs/fidelity-experiments.md):"]
    lines += textwrap.wrap(", ".join(options("experiment")), 114, initial_indent="  ", subsequent_indent="  ")
    lines += ["", "run-wide keys (key=value):"]
    desc = descriptions(Config)
    lines += entries({k: v for k, v in desc.items() if k not in ("study", "system", "executor", "scale")})
    lines += ["", "commands:"]
    for name in COMMANDS:
        lines += [f"  {prog} {_usage(name)}"]
        lines += textwrap.wrap(_WHAT.get(name, ""), 110, initial_indent="      ", subsequent_indent="      ")
    lines += ["", "Hydra: --cfg job prints the composed config; --hydra-help is Hydra's own help; "
              "HYDRA_FULL_ERROR=1 shows tracebacks.",
              f"Every key, with its type, default, unit and per-scale values: docs/keys.md ({prog} keys).",
              "The command line in full: docs/command-line.md."]
    return "\n".join(lines) + "\n"


def _command(name: str, argv: list[str]) -> None:
    """``report`` (report.html + report.md from a results folder), ``collect`` (a multirun into sweep.zarr)
    or ``keys`` (the key reference)."""
    allowed = COMMANDS[name]
    args = {}
    for a in argv:
        key, eq, value = a.partition("=")
        if not eq or key not in allowed:
            _fail(f"{key or a}: {name} takes {' '.join(k + '=...' for k in allowed)} only, got {a!r}")
        args[key] = value
    if name == "keys":
        from pipeline.report.keys import write

        try:
            write(Path(args["out"]) if args.get("out") else None)
        except OSError as exc:
            _fail(f"out: {exc}")
        return
    for key in REQUIRED.get(name, ()):
        if not args.get(key):
            _fail(f"{key}: {name} needs {key}={_VALUES.get(key, 'VALUE')}")
    if name == "reconstruct":
        _reconstruct(args)
        return
    # Imported before logging is configured: a library's INFO line at import (numexpr's thread count, through
    # pandas) is then not printed beside the command's own lines, whatever environment the command inherits.
    if name == "collect":
        from pipeline.report.sweep import collect
    else:
        from pipeline.report.render import build, publish
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    root = Path(args["results_dir"])
    try:
        if name == "collect":
            out = collect(root)
            log.info("collected %s", out)
        else:
            html_path, md_path = build(root, Path(args["readme"]) if args.get("readme") else None,
                                       Path(args["compare"]) if args.get("compare") else None,
                                       Path(args["docs"]) if args.get("docs") else None)
            log.info("report: %s (open it in a browser: it is one self-contained file) and %s", html_path, md_path)
            if args.get("publish"):
                log.info("published: %s (report.md and its PNG figures)", publish(root, Path(args["publish"])))
    except (ValueError, OSError) as exc:
        _fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)


def _reconstruct(args: dict) -> None:
    """``reconstruct``: a FITS cube of frames through a recording's or a system's model (:mod:`pipeline.commands.reconstruct`)."""
    import xarray as xr   # before logging is configured: pandas' import logs a line at INFO

    from pipeline.commands.reconstruct import reconstruct, summary

    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    try:
        out = reconstruct(args)
    except (ValueError, OSError) as exc:
        _fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    s = summary(xr.open_zarr(out / "reconstruction.zarr", consolidated=True))
    log.info("reconstructed %d frames (%s, %d iteration-equivalents): %d flagged by the certificate (median %.3g, "
             "worst %.3g) -> %s", s["frames"], s["solver"], s["budget"], s["flagged"], s["certificate_median"],
             s["certificate_worst"], out)


def main() -> None:
    """Console-script entry point (``gs-npwfs``)."""
    if any(a in ("-h", "--help") for a in sys.argv[1:]):   # Hydra's own help lists its schemas as options
        sys.stdout.write(help_text())
        return
    if len(sys.argv) > 1 and sys.argv[1] in COMMANDS:
        _command(sys.argv[1], sys.argv[2:])
        return
    problem, cfg = _precheck(sys.argv[1:])
    if problem:
        _fail(problem)
    _start_workers_early(cfg)
    _main()
