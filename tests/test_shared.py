"""The suite's own fixtures (:mod:`tests.shared`, ``tests/conftest.py``)."""

from __future__ import annotations

import pytest

from tests.shared import dask_config_restored


def test_two_default_clients_closed_in_order_leave_the_scheduler_set_and_it_is_restored() -> None:
    """The library path that left ``scheduler="dask.distributed"`` in a test worker (the
    campaign test's killer thread and the campaign each opened a default client, the first
    one made was closed first), reproduced on an in-process scheduler: the block's end
    restores the setting and names the block."""
    dask = pytest.importorskip("dask")
    distributed = pytest.importorskip("distributed")

    before = dask.config.get("scheduler", None)
    cluster = distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None)
    try:
        leak = pytest.raises(AssertionError, match=r"the block left dask's config changed")
        with leak, dask_config_restored("the block"):
            first = distributed.Client(cluster.scheduler_address)
            second = distributed.Client(cluster.scheduler_address)
            first.close()
            second.close()
            assert dask.config.get("scheduler", None) == "dask.distributed"
    finally:
        cluster.close()
    assert dask.config.get("scheduler", None) == before


def test_a_block_that_restores_the_setting_itself_passes_and_keeps_it() -> None:
    dask = pytest.importorskip("dask")

    before = dask.config.get("scheduler", None)
    with dask_config_restored("the block"), dask.config.set(scheduler="synchronous"):
        assert dask.config.get("scheduler") == "synchronous"
    assert dask.config.get("scheduler", None) == before


def test_a_setting_left_without_a_client_is_restored_too() -> None:
    dask = pytest.importorskip("dask")

    before = dask.config.get("scheduler", None)
    leak = pytest.raises(AssertionError, match="'scheduler': 'threads'")
    with leak, dask_config_restored("the block"):
        dask.config.set(scheduler="threads")  # not used as a context: left set
    assert dask.config.get("scheduler", None) == before
