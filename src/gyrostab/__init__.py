"""gyrostab: pure models of a ship-roll + single-gimbal gyrostabilizer test rig.

The package implements every block of the thesis rig (wave source, ship roll, gyro, precession
motor, sensors, controller) as pure numpy/scipy/python-control functions, a monolithic
reference simulation and the analyses of the thesis. It never imports pythonfmu or fmpy.

SI units and radians inside; rpm and degrees only at the edges (:mod:`gyrostab.units`).
"""

__version__ = "0.1.0"
