"""gmapd-bench simulator: scenario -> render -> Gm-APD detector -> reconstruction -> store.

>>> scn = sim.load_scenario("scenes/elf4_hover_100m.toml")
>>> seq = sim.simulate(scn, out="runs/hover", frames=200, seed=0)
>>> seq = sim.open_sequence("runs/hover"); f = seq[0]
"""
from . import catalog
from .frame import Frame, Truth
from .scenario import Scenario, ScenarioError, load_scenario, with_overrides
from .sequence import Sequence, open_sequence
from .simulate import simulate
from .store import StoreError

__all__ = ["Frame", "Truth", "Scenario", "ScenarioError", "Sequence", "StoreError", "catalog",
           "load_scenario", "open_sequence", "simulate", "with_overrides"]
