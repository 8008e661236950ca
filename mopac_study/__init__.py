"""mopac_study: sample-efficiency studies over the learning core (`python -m mopac_study`).

Every (task, arm, seed) run is an ordinary `mopac_core` Trainer run folder; the study adds the
tasks' success thresholds, the summary table with intervals, and the learning-curve plots.
"""
