"""Where a campaign's time goes: py-spy samples of every process, summed by activity and study.

Record a run (every process: the driver and the dask workers), then classify::

    py-spy record --subprocesses --nonblocking --rate 25 --format raw -o run.raw -- \\
        python -m pipeline study=all scale=quick results_dir=/tmp/prof
        > run.log 2>&1
    python benchmarks/profile_campaign.py run.raw --log run.log [--markdown]

Each sample is one process found busy in Python or native code (idle
threads are not sampled), so the totals are CPU-seconds; a sample is
attributed to the first activity whose marker its stack holds (the list
below, most specific first) and to the study whose module or figure code
it runs; samples of a process waiting (in epoll, on a lock) are dropped.
The interaction matrices built once for several studies are
attributed to the study that built them first in ``study=all`` order.
"""

from __future__ import annotations

import argparse
import re
from collections import defaultdict

#: (activity, markers): a marker is a substring of the stack ("Class.function (path/file.py" as py-spy
#: writes a frame); "a&b" needs both.
ACTIVITIES = (
    ("imports and start-up", ("_find_and_load",)),    # first: module-level code of any file runs inside it
    ("bench calibration and fit", ("_calibration_chunk", "pipeline/bench/calibration.py", "pipeline/bench/fit.py")),
    ("interaction matrices (modulated)", ("push_pull_columns (pipeline/reconstruct/linear.py&ModulatedPyramid.image",)),
    ("interaction matrices", ("push_pull_columns", "interaction_chunk", "matrix_chunk", "combine_matrix_chunks",
                              "tall_pinv")),
    ("DM registration", ("pipeline/control/registration.py",)),
    ("GS / f-GS", ("pipeline/reconstruct/gs.py",)),
    ("unwrapping", ("pipeline/reconstruct/unwrap.py",)),
    ("modulated-PWFS measurements", ("ModulatedPyramid.image",)),
    ("polychromatic measurements", ("pipeline/optics/polychromatic.py",)),
    ("high-resolution measurements", ("BinnedSensor", "pipeline/optics/pwfs.py", "pipeline/optics/sensor.py")),
    ("linear reconstructor", ("LinearReconstructor.reconstruct",)),
    ("PSF camera", ("pipeline/optics/focal_camera.py",)),
    ("DM and loop control", ("pipeline/optics/dm.py", "pipeline/control/")),
    ("photon noise", ("pipeline/noise.py",)),
    ("disk cache (matrices) loads", ("pipeline/campaign/cache.py",)),
    ("phase screens and Zernike bases", ("pipeline/atmosphere.py", "pipeline/basis/zernike.py")),
    ("bench recording (synthesis, reading)", ("pipeline/bench/synthesize.py", "pipeline/bench/recording.py")),
    ("timing measurements", ("pipeline/timers.py", "throughput_worker")),
    ("store writes and reads", ("pipeline/campaign/store.py", "zarr/")),
    ("summary and figures", ("finish (pipeline/campaign/engine.py", "pipeline/figures/", "matplotlib")),
    ("other study code", ("(studies/", "(pipeline/")),
    ("dask scheduler and workers", ("distributed/", "tornado/", "asyncio/", "dask/")),
)

#: A stack whose innermost frame is one of these is a process waiting (py-spy cannot always tell).
IDLE_LEAVES = ("EpollSelector.select", "select (selectors.py", "Condition.wait", "Event.wait", "_wait_for_tstate_lock",
               "poll (selectors.py", "sleep")

STUDIES = ("convergence", "linearity", "dynamic_range", "photon_noise", "broadband", "fgs", "closed_loop",
           "closed_loop_dynamic", "timing", "bench_replay", "sensors")
_STUDY_FRAME = re.compile(r"\((?:studies|pipeline/figures)/(\w+)\.py")


def _matches(stack: str, marker: str) -> bool:
    return all(part in stack for part in marker.split("&"))


def classify(stack: str) -> tuple[str, str]:
    """(activity, study) of one sampled stack (frames joined by ';'); activity None: waiting."""
    leaf = stack.rsplit(";", 1)[-1]
    if any(leaf.startswith(w) for w in IDLE_LEAVES):
        return None, ""
    activity = next((name for name, markers in ACTIVITIES if any(_matches(stack, m) for m in markers)), "other")
    studies = [s for s in _STUDY_FRAME.findall(stack) if s in STUDIES] if "_find_and_load" not in stack else []
    study = studies[-1] if studies else ""
    if not study and activity.startswith("interaction matrices"):
        # pipeline/system.py's matrices: the modulated one is linearity's, the nPWFS one convergence's (first built).
        study = "linearity" if "modulated" in activity else "convergence"
    if not study and "throughput_worker" in stack:
        study = "timing"
    return activity, study or "(driver, scheduler: shared)"


def load(path: str, rate: float) -> dict:
    """``{(activity, study): CPU-seconds}`` from a py-spy raw file sampled at ``rate`` Hz."""
    out: dict = defaultdict(float)
    with open(path) as f:
        for line in f:
            line = line.rstrip("\n")
            if not line:
                continue
            stack, _, count = line.rpartition(" ")
            activity, study = classify(stack)
            if activity is not None:
                out[(activity, study)] += int(count) / rate
    return out


def wall_times(log_path: str | None) -> dict:
    """``{study: seconds}`` from the console log of ``study=all``: from each "study X ->" record to the next."""
    from datetime import datetime

    if not log_path:
        return {}
    marks, first, last = [], None, None
    for line in open(log_path):
        m = re.match(r"\[([^\]]+)\]\[([\w.]+)\]\[\w+\] - (?:study (\w+) ->)?", line)
        if m:
            last = datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S,%f")
            first = first or last
            if m.group(3) and m.group(2) == "pipeline":
                marks.append((last, m.group(3)))
    if not marks and first:   # one study's run: its first to last record
        return {"(the run)": (last - first).total_seconds()}
    marks.append((last, None))   # the last record ends the last study
    return {s: (t1 - t0).total_seconds() for (t0, s), (t1, _) in zip(marks, marks[1:]) if s}


def table(samples: dict, walls: dict, markdown: bool) -> str:
    activities = [a for a, _ in ACTIVITIES] + ["other"]
    studies = [s for s in STUDIES if any(k[1] == s for k in samples)] + ["(driver, scheduler: shared)"]
    cols = [a for a in activities if any(k[0] == a for k in samples)]
    rows = []
    for s in studies:
        per = {a: samples.get((a, s), 0.0) for a in cols}
        total = sum(per.values())
        if total == 0:
            continue
        top = sorted(((v, a) for a, v in per.items() if v > 0), reverse=True)
        share = ", ".join(f"{a} {100 * v / total:.0f} %" for v, a in top[:4] if v / total >= 0.03)
        wall = walls.get(s)
        rows.append((s, f"{wall:.0f}" if wall else "", f"{total:.0f}", share))
    grand = sum(samples.values())
    by_act = defaultdict(float)
    for (a, _), v in samples.items():
        by_act[a] += v
    rows.append(("all", f"{sum(walls.values()):.0f}" if walls else "", f"{grand:.0f}",
                 ", ".join(f"{a} {100 * v / grand:.0f} %" for a, v in sorted(by_act.items(), key=lambda t: -t[1])
                           if v / grand >= 0.02)))
    head = ("study", "wall s", "CPU s", "where the CPU time goes")
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|---|---:|---:|---|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
    else:
        lines = ["  ".join(head)] + ["  ".join(r) for r in rows]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("raw", help="py-spy --format raw output")
    ap.add_argument("--rate", type=float, default=25.0, help="the sampling rate given to py-spy (Hz)")
    ap.add_argument("--log", help="the console log of study=all, for each study's wall time")
    ap.add_argument("--markdown", action="store_true")
    a = ap.parse_args()
    print(table(load(a.raw, a.rate), wall_times(a.log), a.markdown))


if __name__ == "__main__":
    main()
