"""Scenarios: the validated description of one run, its TOML files, its presets and its plan.

Modules, leaf first (each imports only the ones above it):

``paths``    field paths (``formation.offsets[3]``), ``--set`` overrides, :class:`FieldError`,
             one-line :class:`~flatform.errors.ScenarioError` messages, the validators' check helpers
``build``    :class:`BuiltScenario` (the plan) and :func:`build_scenario`: graph, offsets,
             reference, vehicles, gains, initial states
``models``   the pydantic schema: one model per section and :class:`Scenario`
``presets``  the named scenarios and the reproduction presets of the paper (sec. 5.1, 5.3)
``toml``     :func:`load_scenario` (file or preset name), TOML reading and writing, the
             ``flatform init`` example
"""

from .build import (
    BuiltScenario,
    build_scenario,
    formation_offsets,
    initial_states,
    reference_and_start,
    topology,
)
from .models import (
    MAX_RECORD_GB,
    PD_FORMATION_GAINS,
    REFERENCE_KINDS,
    CascadedModel,
    ControllerModel,
    FeedforwardModel,
    FormationModel,
    GainsModel,
    GraphModel,
    InitialModel,
    ObserverModel,
    ReferenceModel,
    Scenario,
    SensorModel,
    SimModel,
    TeamModel,
    VehicleModel,
    WindModel,
)
from .paths import (
    MISSING,
    FieldError,
    did_you_mean,
    field_of,
    format_path,
    model_at,
    parse_path,
    scenario_error,
    set_path,
    show_value,
)
from .presets import (
    ReproductionPreset,
    get_reproduction,
    get_scenario,
    reproduction_presets,
    scenario_presets,
)
from .toml import (
    example_scenario_toml,
    format_validation_error,
    load_scenario,
    preset_file_name,
    save_scenario,
    scenario_from_dict,
    scenario_from_toml,
    scenario_to_toml,
    validation_error_to_scenario_error,
    validation_issues,
)

__all__ = [
    # models
    "Scenario",
    "VehicleModel",
    "InitialModel",
    "TeamModel",
    "GraphModel",
    "FormationModel",
    "ReferenceModel",
    "GainsModel",
    "CascadedModel",
    "ControllerModel",
    "ObserverModel",
    "FeedforwardModel",
    "SensorModel",
    "SimModel",
    "WindModel",
    "REFERENCE_KINDS",
    "PD_FORMATION_GAINS",
    "MAX_RECORD_GB",
    # build (the plan)
    "BuiltScenario",
    "build_scenario",
    "reference_and_start",
    "formation_offsets",
    "topology",
    "initial_states",
    # paths and errors
    "MISSING",
    "FieldError",
    "show_value",
    "did_you_mean",
    "scenario_error",
    "parse_path",
    "format_path",
    "model_at",
    "set_path",
    "field_of",
    # presets
    "ReproductionPreset",
    "reproduction_presets",
    "get_reproduction",
    "scenario_presets",
    "get_scenario",
    # toml
    "load_scenario",
    "scenario_from_toml",
    "scenario_from_dict",
    "scenario_to_toml",
    "save_scenario",
    "format_validation_error",
    "validation_issues",
    "validation_error_to_scenario_error",
    "example_scenario_toml",
    "preset_file_name",
]
