"""Loaders for the public recorded datasets the estimators are evaluated on.

Each loader is pure (files in, typed arrays out, integer-nanosecond times) and does no
estimation: ``mrclam`` (UTIAS multi-robot, raw and resampled layouts), ``victoria_park``
(ACFR truck: odometry, GPS, tree observations), ``matfile`` (the MAT-file reader they need).
"""
