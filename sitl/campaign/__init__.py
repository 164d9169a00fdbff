"""Robustness campaigns: many SITL flights with uncertain parameters, run on Dask.

========== ==============================================================
module     what it holds
========== ==============================================================
spec       the TOML campaign spec, validated (:func:`load_spec`)
sampling   reproducible Latin-hypercube or random samples; the job list
runner     one closed-loop run: its metrics and sampled inputs, or why it failed
store      the campaign's CSV table, written row by row, de-duplicated by run id
engine     the Dask shell: local cluster or ``--scheduler``, progress, resume
report     Markdown and figures, with the paired LQI against H-infinity test
cli        ``fcd campaign`` and ``fcd campaign report``
========== ==============================================================
"""
