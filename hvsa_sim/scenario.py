"""Re-export of :mod:`hvsa_control.scenario` for callers that still import it from here.

The scenario schema lives in hvsa_control; the simulator's half is built by
:func:`hvsa_sim.build.build_simulator`.
"""

from hvsa_control.scenario import (  # noqa: F401
    apply_overrides, event_time, load_scenario, resolve_scenario_path, Scenario,
    scenario_from_mapping, ScenarioNotFound, shipped_scenario_dirs, shipped_scenarios,
    TimelineEvent)
