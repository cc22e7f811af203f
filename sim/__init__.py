"""The simulated world: leg dynamics, pilots, SimPlant and the paper's scenarios."""
