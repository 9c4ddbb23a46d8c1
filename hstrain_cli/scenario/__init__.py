"""Scenario files: TOML -> one frozen, validated Scenario (model.md §11); ``--params`` merging.

`schema` holds the Scenario and the check of every table, `loading` reads the files and merges
``--params`` and ``--set`` over them, `document` writes the resolved scenario out again.
"""

from hstrain_cli.scenario.document import scenario_document, scenario_to_dict
from hstrain_cli.scenario.loading import load_scenario, merge_tables, overrides_from, unused_params
from hstrain_cli.scenario.schema import Scenario, SimulationSpec, TuneSpec

__all__ = [
    "Scenario",
    "SimulationSpec",
    "TuneSpec",
    "load_scenario",
    "merge_tables",
    "overrides_from",
    "scenario_document",
    "scenario_to_dict",
    "unused_params",
]
