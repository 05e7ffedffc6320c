"""gmapd-bench simulator: scenario -> render -> Gm-APD detector -> reconstruction -> store."""
from .scenario import Scenario, ScenarioError, load_scenario, with_overrides

__all__ = ["Scenario", "ScenarioError", "load_scenario", "with_overrides"]
