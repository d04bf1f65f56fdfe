"""Plant library: built-in plants by name."""

from counterfault.plants.dc_motor import EDITIONS, dc_motor

PLANTS = {"dc_motor": dc_motor}

__all__ = ["EDITIONS", "PLANTS", "dc_motor"]
