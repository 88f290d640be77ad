"""Typed configuration schemas, registered in Hydra's ConfigStore.

Each YAML option in ``conf/`` extends one of these schemas through its
defaults list, so a wrong type or an unknown key fails at composition,
before any work starts. Study schemas live beside their studies
(``studies/<name>.py``); the command line registers them through
:func:`register`, so this module knows no study.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class MaskConfig:
    """The focal-plane mask: which Fourier-filtering sensor (``kind``) and its parameters.

    ``kind`` names an entry of :data:`pipeline.optics.mask.MASKS`; a mask's
    parameters are fields here (unused by the other kinds).
    """

    kind: str = "pyramid"          # pyramid (the paper's 4-sided glass pyramid) | pyramid3 | zernike
    separation: float = 1.2        # pyramid: pupil-image centre distance, pupil diameters; pyramid3: the same
    #                                face slope (pupil images on the circle of radius separation / sqrt 2)
    theta: float = 1.5707963267948966   # zernike: phase delay of the dot at the reference wavelength, rad
    dot_diameter: float = 1.06     # zernike: dot diameter, lambda/D at the reference wavelength


@dataclass
class PupilConfig:
    """The telescope pupil the simulated system images: a disk of ``system.obstruction`` by default.

    Segments, their gaps, missing segments, spider vanes and an illumination gradient combine freely; ``file``
    (a FITS image of the transmission, the pupil filling it) replaces them. Lengths are fractions of the
    pupil's diameter D, angles degrees from +x towards +y.
    """

    segments_across: int = 0       # hexagonal segments across the pupil (0: monolithic)
    gap: float = 0.0               # segment gap width, pupil diameters
    missing_segments: int = 0      # segments removed (never the central one), drawn by missing_seed
    missing_seed: int = 0          # which segments are missing (the same on every grid and in every run)
    vanes: int = 0                 # spider vanes, evenly spaced, from the centre out (2: one bar across)
    vane_width: float = 0.0        # width of each vane, pupil diameters
    vane_angle_deg: float = 0.0    # direction of the first vane, degrees
    gradient: float = 0.0          # illumination: intensity 1 -+ gradient from one edge to the other
    gradient_angle_deg: float = 0.0   # direction in which the illumination grows, degrees
    file: Optional[str] = None     # a FITS image of the pupil's transmission (resampled to every grid)


@dataclass
class SystemConfig:
    """The sensor and its simulation (SEAL by default).

    Lengths are in pupil diameters, angles in lambda/D, phases in radians.
    """

    name: str = "seal"             # the system's label (system=<name> sets it; hashed with the other keys)
    pupil_px: int = 106            # pixels across the pupil on the detector
    q: float = 4.0                 # focal sampling, pixels per lambda/D (Shannon 2)
    oversample: int = 4            # measurement simulator: oversample x finer pupil grid, binned to pupil_px
    n_modes: int = 500             # Zernike modes of the modal basis (Noll 2 .. n_modes + 1)
    mask: MaskConfig = field(default_factory=MaskConfig)
    obstruction: float = 0.0       # central obstruction, fraction of the diameter
    pupil: PupilConfig = field(default_factory=PupilConfig)   # segments, gaps, vanes, ... (default: the disk)
    wavelength: float = 635e-9     # the reference wavelength, metres
    l0_over_d: float = 3.125       # von Karman outer scale, telescope diameters (25 m / 8 m)
    dtype: str = "complex64"       # complex64 | complex128
    fft_backend: str = "auto"      # auto (fastest measured per length) | scipy | ducc0 | mkl_fft | cupy (GS on a GPU)
    # auto's choice per FFT length ({432: ducc0, ...}): filled by the run from timings on this machine
    # (cached in cache_dir); an entry given here (+system.fft_plan={432:mkl_fft}) is kept. It changes no number
    # beyond rounding and is not hashed.
    fft_plan: Dict[int, str] = field(default_factory=dict)
    # fast: the next 2-3-5 length >= q * pupil_px (432 for SEAL, q = 4.075); exact: q * pupil_px
    fft_size: str = "fast"
    unwrap: str = "wls"            # wls | wls_fast | skimage | none
    # GS's pupil amplitude: grey (each pixel's area fraction inside the disk, as the oversample x finer
    # simulator's binning integrates the edge; fidelity experiment e) | binary (pixel centres inside the disk)
    pupil_edge: str = "grey"
    # interaction matrices of the simulation: derivative (the small-signal limit of a push-pull, one
    # propagation per mode) | push_pull (images at +-push_pull, as a bench measures them)
    im_method: str = "derivative"
    push_pull: float = 0.01        # interaction-matrix push-pull amplitude, rad rms (im_method=push_pull)
    linear_im_on: str = "simulator"  # simulator (as a bench measures its own) | model
    error_erosion_px: int = 4      # the 'interior' error is reported on the pupil eroded by this, px
    modulation_radius: float = 3.0  # modulated PWFS comparison point, lambda/D
    modulated_oversample: int = 1  # the modulated PWFS is simulated this much finer than the model


@dataclass
class ExecutorConfig:
    """Where the dask graph runs."""

    name: str = "local"             # local | distributed | slurm (executor=<name> sets it)
    address: Optional[str] = None   # tcp://HOST:PORT of an existing scheduler (distributed)
    n_workers: int = 2              # local cluster: worker processes (2: these machines' cores; set yours)
    threads_per_worker: int = 1     # threads of each local worker process
    memory_limit: str = "auto"      # per local worker: auto (RAM / n_workers) or a size, e.g. 4GiB
    start_method: str = "forkserver"  # local workers: forked from one process that imported the core once, or spawn
    connect_timeout: float = 10.0   # seconds to reach a scheduler and find a worker before giving up
    # slurm (dask-jobqueue's SLURMCluster, started by the run): `jobs` jobs of `processes` workers each
    jobs: int = 2                   # worker jobs kept running (a lost one is replaced)
    cores: int = 1                  # CPUs per job (--cpus-per-task); a worker has cores / processes threads
    processes: int = 1              # dask worker processes per job
    memory: str = "4GiB"            # memory per job (--mem), shared by its processes
    walltime: str = "01:00:00"      # per job (-t): HH:MM:SS or D-HH:MM:SS
    queue: Optional[str] = None     # partition (-p); null: the cluster's default
    account: Optional[str] = None   # -A; null: the user's default
    job_extra_directives: List[str] = field(default_factory=list)   # more #SBATCH lines, e.g. ["--qos=debug"]
    python: Optional[str] = None    # the workers' interpreter; null: this one (a shared file system)
    local_directory: Optional[str] = None   # workers' scratch (spill), e.g. $TMPDIR (expanded in the job)
    log_directory: Optional[str] = None     # the jobs' stdout/stderr; null: <results_dir>/slurm-logs
    interface: Optional[str] = None  # network interface of scheduler and workers, e.g. ib0; null: the default
    death_timeout: float = 60.0     # seconds a worker job that starts after its driver died waits for it


@dataclass
class ScaleConfig:
    """Campaign size: smoke (CI, seconds), quick (minutes), paper (the paper's statistics, hours)."""

    name: str = MISSING             # smoke | quick | paper (scale=<name> sets it)


@dataclass
class StudyConfig:
    """Fields every study has; studies extend it."""

    name: str = MISSING             # the study (study=<name> sets it)
    batch_size: int = 4             # cases per dask task


@dataclass
class Config:
    """The whole run."""

    study: Any = MISSING              # the study's keys: study=<name> picks its schema (studies/<name>.py)
    system: SystemConfig = field(default_factory=SystemConfig)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    # the run's folder: its store, figures and summary.json (-m: each job's under results_dir/multirun/)
    results_dir: str = "results/${study.name}/${scale.name}"
    seed: int = 0                     # root of every random draw (each case's and shared draw's SeedSequence)
    figures_only: bool = False        # redraw the figures and summary.json from the existing store only
    progress: bool = True             # a progress bar on a terminal, log records off one; false: neither
    progress_interval: float = 30.0   # s between progress log records off a terminal (0: every batch)
    repair: bool = False              # recompute the cases a damaged store lost, instead of refusing it
    # heavy objects reused across runs (interaction matrices, bench calibrations, FFT timings); null:
    # results_dir/.cache (study=all: one .cache beside its study folders)
    cache_dir: Optional[str] = None


_registered = False
_registered_studies: set = set()


def register(studies=()) -> None:
    """Register the base schemas and those of ``studies`` (:class:`~pipeline.campaign.study.Study` objects).

    Idempotent: a study's schema is stored once.
    """
    cs = ConfigStore.instance()
    for study in studies:
        if study.schema is not None and study.name not in _registered_studies:
            cs.store(group="study", name=f"{study.name}_schema", node=study.schema)
            _registered_studies.add(study.name)
    global _registered
    if _registered:
        return
    cs.store(name="base_config", node=Config)
    cs.store(group="system", name="system_schema", node=SystemConfig)
    cs.store(group="executor", name="executor_schema", node=ExecutorConfig)
    cs.store(group="scale", name="scale_schema", node=ScaleConfig)
    cs.store(group="study", name="study_schema", node=StudyConfig)
    _registered = True
