"""twip-fmu: the two-wheeled inverted pendulum robot as an FMI 2.0 co-simulation FMU.

Importing the package loads nothing heavy: ``physics``, ``variables``, ``integrator`` and ``slave``
are bundled inside the FMU and use the standard library only.
"""

__version__ = "0.1.0"
