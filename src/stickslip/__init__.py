"""stickslip: stick-slip in sheared 2D granular layers.

Simulate a sheared bidisperse frictional disk layer (DEM), store every contact force,
and measure what changes in the force network before a slip starts.
"""

__version__ = "0.1.0"
