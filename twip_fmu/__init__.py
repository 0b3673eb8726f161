"""twip-fmu: the two-wheeled inverted pendulum robot as FMI components (FMUs, SSP packages).

Importing the package loads nothing heavy. Its layers, bottom to top (docs/architecture.md):
``model`` (pure physics, variable tables, integrator; bundled in the Python FMUs), ``fmu``
(pythonfmu slaves; bundled), ``io`` (file formats), ``analysis`` (derivation, linearisation,
reference), ``control`` and ``paper``, ``build`` (FMUs, native FMU, SSP), ``simulate``
(scenarios, co-simulation, importers), ``sweep``, then ``cli``, ``docs`` and ``gym``.
"""

#: The one place the version is written; pyproject.toml reads it.
__version__ = "0.1.0"
