"""How worker processes start: the dask configuration they get from us.

dask's nanny starts each worker with ``MALLOC_TRIM_THRESHOLD_=65536``
(``distributed.nanny.pre-spawn-environ``), so that freed memory goes back to
the operating system. Setting any such variable fixes glibc's mmap threshold
at 128 KiB: every array above it (our images and fields are MBs) is then a
fresh mapping, zero-filled page by page when first touched and unmapped when
freed, on every temporary of every propagation. Measured on the bench fit
(the same inputs, one process, 2-core AMD EPYC): 28.0 s with the variable,
15.6 s without. Our workers leave glibc's adaptive threshold alone, as a
plain Python process has it.
"""

from __future__ import annotations

import shlex

#: ``dask.config.set`` mapping of our workers (``None`` unsets a variable the nanny would set).
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


def config_export() -> str:
    """A shell line that hands :data:`WORKER_CONFIG` to a worker started in a batch job.

    dask reads ``DASK_INTERNAL_INHERIT_CONFIG`` (its serialised configuration)
    when it is imported; a plain ``DASK_...`` variable could not unset the key
    (it is lower-cased, and the nanny's key is upper-case).
    """
    import dask.config

    nested: dict = {}
    for key, value in WORKER_CONFIG.items():
        node = nested
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return f"export DASK_INTERNAL_INHERIT_CONFIG={shlex.quote(dask.config.serialize(nested))}"


__all__ = ["WORKER_CONFIG", "config_export"]
