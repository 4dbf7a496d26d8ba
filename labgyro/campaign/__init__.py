"""Campaigns: virtual wafers characterized die by die, and batch analysis, on Dask distributed.

A campaign draws the dies of a design from its fabrication tolerances
(:func:`sim_backend.draw_die`), runs the protocol's steps on each die's own simulated bench as
one Dask task per die (:func:`run_campaign`), writes a Parquet table and an HTML report.
:func:`map_files` runs a per-file function (analysis, report) over many run files on the same
engine. This package sits just below the CLI: it drives procedures on the simulated bench.
"""

from labgyro.campaign._batch import FileResult, expand_paths, map_files
from labgyro.campaign._die import RECORD_FILE, DieTask, check_steps, read_record, run_die
from labgyro.campaign._engine import (
    CAMPAIGN_FILE,
    CampaignConfig,
    CampaignOutcome,
    ProgressLine,
    load_campaign,
    run_campaign,
)
from labgyro.campaign._report import YieldSpec, campaign_report, fit_sensitivities
from labgyro.campaign._table import flatten_record, read_table, records_frame, write_table

__all__ = [
    "CAMPAIGN_FILE",
    "RECORD_FILE",
    "CampaignConfig",
    "CampaignOutcome",
    "DieTask",
    "FileResult",
    "ProgressLine",
    "YieldSpec",
    "campaign_report",
    "check_steps",
    "expand_paths",
    "fit_sensitivities",
    "flatten_record",
    "load_campaign",
    "map_files",
    "read_record",
    "read_table",
    "records_frame",
    "run_campaign",
    "run_die",
    "write_table",
]
