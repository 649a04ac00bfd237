"""The physics of the bearing: geometry and catalogue, kinematics, and the virtual test rig.

Bottom of the import direction (DESIGN.md): imports numpy/scipy/numba only, nothing else of ours.
"""
from simulator.errors import BearingMonitorError, InputError, UnknownBearingError
from simulator.geometry import BearingGeometry, catalogue, lookup_bearing, parse_geometry
from simulator.kinematics import DefectFrequencies, defect_frequencies
from simulator.defects import Defect, parse_defects
from simulator.params import RigParameters, SensorPath
from simulator.rig import Rig, RigBlock, Simulation, simulate
from simulator.trials import TRIALS, Trial, run_trial, run_trials, trial

__all__ = [
    "BearingMonitorError",
    "InputError",
    "UnknownBearingError",
    "BearingGeometry",
    "catalogue",
    "lookup_bearing",
    "parse_geometry",
    "DefectFrequencies",
    "defect_frequencies",
    "Defect",
    "parse_defects",
    "RigParameters",
    "SensorPath",
    "Rig",
    "RigBlock",
    "Simulation",
    "simulate",
    "TRIALS",
    "Trial",
    "run_trial",
    "run_trials",
    "trial",
]
