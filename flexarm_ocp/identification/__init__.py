"""Identification: fit an arm's parameters to measured data (docs/architecture.md §A10).

:func:`~flexarm_ocp.identification.identify.identify` fits time series (output-error least
squares over the nonlinear model, docs/formulation.md §F13); :func:`identify_modes` fits
measured natural frequencies and damping ratios.
"""
