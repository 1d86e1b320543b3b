"""Evaluation of the estimators on recorded datasets against their ground truth.

``eval.mrclam`` runs a mode (dead reckoning, EKF-SLAM, ...) on an MRCLAM directory and
scores every robot; ``eval.victoria_park`` does the same for the Victoria Park truck
against GPS. The ``cslam-hil eval`` command prints their reports as JSON.
"""
