"""afep-sumo: the Adaptive Field Effect Planner as a SUMO co-simulation controller."""

__version__ = "0.1.0"
