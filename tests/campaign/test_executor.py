"""Executor checks made from the config alone, and the peak-memory measurement."""

import sys

import numpy as np
import pytest
from omegaconf import OmegaConf

from pipeline.campaign.executor import _own_peak_rss_mib, check, reset_own_peak_rss
from pipeline.config import ExecutorConfig


def _ex(**kw):
    return OmegaConf.merge(OmegaConf.structured(ExecutorConfig), kw)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "tls://node-3.cluster:8786", "tcp://[::1]:8786"])
def test_scheduler_addresses_are_accepted(address):
    check(_ex(name="distributed", address=address))


@pytest.mark.parametrize("kw, key", [(dict(name="distributed", address="node-3:8786"), "executor.address"),
                                     (dict(name="distributed", address="tcp://node-3"), "executor.address"),
                                     (dict(n_workers=0), "executor.n_workers"),
                                     (dict(memory_limit="4 gigs"), "executor.memory_limit"),
                                     (dict(connect_timeout=0), "executor.connect_timeout")])
def test_impossible_executors_name_their_key(kw, key):
    with pytest.raises(ValueError, match=rf"^{key}:"):
        check(_ex(**kw))


def test_memory_limits_dask_understands_pass():
    for limit in ("auto", "4GiB", "3.5 GB", "0"):
        check(_ex(memory_limit=limit))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM and clear_refs are Linux's")
def test_peak_rss_counts_this_process_since_its_reset():
    big = np.ones(64 * 2**20 // 8)          # 64 MiB, touched
    grown = _own_peak_rss_mib()
    del big
    reset_own_peak_rss()
    assert _own_peak_rss_mib() < grown - 32, "the reset did not restart the peak"
