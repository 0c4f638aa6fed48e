"""The synthetic world: MER-like rigs and a lab bench, a renderer, missions and hidden effects.

:func:`simulate` writes a dataset folder in format v1 plus ``truth.json``; the analysis never
reads the truth. Modules: :mod:`~kvres_core.sim.effects` (the injected causes and their
parsing), :mod:`~kvres_core.sim.world` (rigs, true world at a sol),
:mod:`~kvres_core.sim.poses` (commanded joint configurations), :mod:`~kvres_core.sim.scene`
(ray-cast primitives), :mod:`~kvres_core.sim.pose_scene` (the arm and plates at a pose, and
what each camera sees of them), :mod:`~kvres_core.sim.background`,
:mod:`~kvres_core.sim.windows`, :mod:`~kvres_core.sim.supersample`,
:mod:`~kvres_core.sim.render` and :mod:`~kvres_core.sim.imaging` (the renderer and sensor),
:mod:`~kvres_core.sim.scenario` (missions, lab sessions, nuisances).
"""

from kvres_core.sim.effects import CAUSES, Effect, effect_value, parse_effect, parse_effects
from kvres_core.sim.generate import SimulationResult, landing_shift, simulate
from kvres_core.sim.scenario import NUISANCES, NuisanceRates
from kvres_core.sim.world import Rig, TrueWorld, lab_rig, mer_rig, true_world

__all__ = [
    "CAUSES",
    "NUISANCES",
    "Effect",
    "NuisanceRates",
    "Rig",
    "SimulationResult",
    "TrueWorld",
    "effect_value",
    "lab_rig",
    "landing_shift",
    "mer_rig",
    "parse_effect",
    "parse_effects",
    "simulate",
    "true_world",
]
